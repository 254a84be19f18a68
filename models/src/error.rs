//! The one error type of the physics library.

/// What can go wrong when building or running a model.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter or input is outside what the model accepts. `field` names
    /// the parameter (as it is spelled in a model file where it comes from one).
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// A numerical procedure failed (singular matrix, no stabilizing solution).
    #[error("numerical failure in {what}: {message}")]
    Numerical { what: &'static str, message: String },
    /// A model file or record could not be parsed.
    #[error("{source_name}: {message}")]
    Parse {
        source_name: String,
        message: String,
    },
}

impl Error {
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }
    pub fn numerical(what: &'static str, message: impl Into<String>) -> Self {
        Error::Numerical {
            what,
            message: message.into(),
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
