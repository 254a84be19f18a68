//! Comparing a response with a reference the way the seed does (Ch. 3.5,
//! Sec. 5.2): the evaluation criteria of Table 3.1 and the post-processing
//! (strong-motion window, 5th-order Butterworth low-pass applied forward and
//! backward), Welch spectra and delay estimates, and the time axis of a
//! sampled record. Pure functions on slices; no I/O.

pub mod benchmark;
pub mod criteria;
pub mod filter;
pub mod frf;
pub mod sampling;
pub mod spectral;
