//! Exit codes (SPEC §6): 0 success, 2 bad input, 3 run aborted by a fault.

use std::fmt;

/// Marks an error as the user's input being wrong (exit 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

pub use crate::RunFault as Fault;

/// Wraps any displayable error as bad input.
pub fn bad_input(e: impl fmt::Display) -> anyhow::Error {
    anyhow::Error::new(BadInput(e.to_string()))
}

pub fn code(e: &anyhow::Error) -> i32 {
    if e.chain().any(|c| c.is::<BadInput>()) {
        2
    } else if e.chain().any(|c| c.is::<Fault>()) {
        3
    } else {
        1
    }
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
