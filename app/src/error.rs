//! The application's failures and their exit codes: 0 success, 2 bad input
//! (a file, field or flag that is wrong, named with what was expected), 3 a
//! run stopped by a fault or an interlock, 1 anything else (the OS, a bug).
//!
//! A [`Failure`] marks an error with its [`Kind`] and shows as the error it
//! wraps, whose own source chain it keeps, so that the message a user reads
//! names every cause, outermost first ([`describe`]):
//!
//! ```
//! use rths_app::error::{bad_input, describe, exit_code};
//! let e = bad_input("model.toml: run.rate_hz: must be a positive rate in Hz, got -1")
//!     .context("loading the launch file's model");
//! assert_eq!(exit_code(&e), 2);
//! assert_eq!(
//!     describe(&e),
//!     "loading the launch file's model: model.toml: run.rate_hz: must be a positive rate in Hz, got -1"
//! );
//! ```

use std::{error::Error as StdError, fmt};

/// Any error, boxed: what a [`Failure`] wraps.
pub type BoxError = Box<dyn StdError + Send + Sync + 'static>;

/// What went wrong, as the exit code tells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The user's input is wrong: exit 2.
    BadInput,
    /// A run stopped by a fault (a node died, samples stopped, a limit
    /// tripped): exit 3.
    RunFault,
}

impl Kind {
    /// The process exit code of this kind.
    pub const fn exit_code(self) -> i32 {
        match self {
            Kind::BadInput => 2,
            Kind::RunFault => 3,
        }
    }
}

/// An error with its [`Kind`]. It displays as its cause and reports the
/// cause's own source as its source, so the chain under it is intact.
#[derive(Debug)]
pub struct Failure {
    pub kind: Kind,
    cause: BoxError,
}

impl Failure {
    /// `cause` marked as `kind`. A cause that is itself a [`Failure`] is
    /// unwrapped, keeping bad input over a fault: the user's mistake is
    /// what they can mend.
    pub fn new(kind: Kind, cause: impl Into<BoxError>) -> Self {
        match cause.into().downcast::<Failure>() {
            Ok(inner) => Self {
                kind: if inner.kind == Kind::BadInput {
                    Kind::BadInput
                } else {
                    kind
                },
                cause: inner.cause,
            },
            Err(cause) => Self { kind, cause },
        }
    }

    /// The error it wraps.
    pub fn cause(&self) -> &(dyn StdError + Send + Sync + 'static) {
        &*self.cause
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&self.cause, f)
    }
}

impl StdError for Failure {
    fn source(&self) -> Option<&(dyn StdError + 'static)> {
        self.cause.source()
    }
}

/// The user's input is wrong (exit 2): `cause` is a message naming the
/// file and field and what was expected, or the library error that does.
pub fn bad_input(cause: impl Into<BoxError>) -> anyhow::Error {
    anyhow::Error::new(Failure::new(Kind::BadInput, cause))
}

/// A run stopped by a fault or an interlock (exit 3).
pub fn fault(cause: impl Into<BoxError>) -> anyhow::Error {
    anyhow::Error::new(Failure::new(Kind::RunFault, cause))
}

/// The kind of the first [`Failure`] in `e`'s chain, bad input first.
pub fn kind(e: &anyhow::Error) -> Option<Kind> {
    let kinds = || {
        e.chain()
            .filter_map(|c| c.downcast_ref::<Failure>())
            .map(|f| f.kind)
    };
    kinds()
        .find(|k| *k == Kind::BadInput)
        .or_else(|| kinds().next())
}

/// The exit code of `e`: 2 for bad input, 3 for a fault, 1 otherwise.
pub fn exit_code(e: &anyhow::Error) -> i32 {
    kind(e).map_or(1, Kind::exit_code)
}

/// The message with its context chain, outermost first.
pub fn describe(e: &anyhow::Error) -> String {
    let parts: Vec<String> = e.chain().map(|c| c.to_string()).collect();
    parts.join(": ")
}

/// Prints to stdout; a closed pipe (`rths … | head`) is not an error.
pub fn print_stdout(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|_| out.flush());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("outer")]
    struct Outer(#[source] Inner);

    #[derive(Debug, thiserror::Error)]
    #[error("inner")]
    struct Inner;

    #[test]
    fn a_failure_keeps_the_chain_of_the_error_it_wraps() {
        let e = bad_input(Outer(Inner)).context("reading model.toml");
        assert_eq!(describe(&e), "reading model.toml: outer: inner");
        assert_eq!(exit_code(&e), 2);
        let f = e.chain().find_map(|c| c.downcast_ref::<Failure>()).unwrap();
        assert!(f.cause().downcast_ref::<Outer>().is_some());
    }

    #[test]
    fn exit_codes_by_kind_bad_input_first() {
        assert_eq!(exit_code(&fault("plant: interlock")), 3);
        assert_eq!(exit_code(&anyhow::anyhow!("disk full")), 1);
        let both = fault(Failure::new(Kind::BadInput, "cpu = 7: not a CPU"));
        assert_eq!(exit_code(&both), 2);
        assert_eq!(describe(&both), "cpu = 7: not a CPU");
    }
}
