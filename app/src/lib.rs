//! The application layer of rths, shared by the `rths` command and the node
//! processes, with no Zenoh in it: the model, record and launch files,
//! loaded and checked so that a mistake names the file and the field and
//! what was expected, and the failures that decide a process's exit code
//! (0 success, 2 bad input, 3 a run stopped by a fault).

pub mod error;
pub mod launch;
pub mod load;

pub use error::{bad_input, fault};
pub use launch::Launch;
