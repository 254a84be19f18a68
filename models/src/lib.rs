//! Physics, control and ground-motion library for real-time hybrid simulation
//! (RTHS): the seed's three-story frame with an MR damper, and any frame of
//! up to eight floors with a linear specimen behind an actuator with
//! control–structure interaction (the RTHS benchmark problem).
//!
//! Everything here is pure: no I/O, no async, no clocks, no wire types. The
//! node kinds (`nodes/`) step these types, in the distributed graph and in
//! the in-process simulation alike, so both execute the same arithmetic.
//!
//! Units are SI throughout (m, s, N, kg, V) unless a field name says otherwise.
//! Equation numbers refer to the seed report, "Verification of Real-time
//! Hybrid Simulation with Shake Table Tests for a Three Story Structure
//! Equipped with MR Damper" (docs/design.md lists the facts used).
//!
//! ```
//! use rths_models::structure::Structure;
//! let s = Structure::mck_eq_3_41();
//! let modes = s.modes().unwrap();
//! assert!((modes[0].frequency_hz - 2.858).abs() < 0.005);
//! ```

pub mod actuator;
pub mod assembly;
pub mod config;
pub mod control;
pub mod coupling;
pub mod damper;
pub mod effects;
pub mod error;
pub mod floors;
pub mod ground_motion;
pub mod guard;
pub mod inverse;
pub mod linalg;
pub mod numerical;
pub mod pi_lead;
pub mod plant;
pub mod riac;
pub mod sample;
pub mod shear_frame;
pub mod state_space;
pub mod structure;
pub mod tracking;

pub use error::{Error, Result};
