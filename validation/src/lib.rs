//! The model validation loop (docs/validation.md) as pure functions: the virtual lab
//! ([`lab`]) that turns a model plus effects into a measurement table, and
//! the diagnosis ([`diagnose`]) that runs a model under a record's measured
//! excitation, localizes its error, fits each candidate effect and ranks
//! them. The seed does this by hand (Ch. 3.5, 5.3, 6.3); here it is a tool.
//! No I/O: the `rths` binary reads and writes the files.

pub mod damper_fit;
pub mod diagnose;
pub mod excitation;
pub mod fit;
pub mod frf;
pub mod identify;
pub mod lab;
pub mod measured;
pub mod modal;

/// What can stop a diagnosis or a virtual-lab run.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Model(#[from] rths_models::Error),
    /// The model's graph could not be built (its message names the field).
    #[error("{0}")]
    Build(String),
    /// The model could not be run (an interlock, divergence).
    #[error("{0}")]
    Run(String),
    /// The data does not support what was asked.
    #[error("{0}")]
    Data(String),
}

impl Error {
    /// A graph-building error (bad model input), in words.
    pub fn from_build(e: anyhow::Error) -> Self {
        Error::Build(rths_app::error::describe(&e))
    }
}
