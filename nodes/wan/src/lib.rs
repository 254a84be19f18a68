//! The WAN coupling: a numerical site and a physical site across a long
//! link (150–250 ms round trip), after the geographically distributed RTHS
//! of Ozdagli et al. (2017, 2020). Two node kinds per physical
//! substructure, one at each end ([`NUMERICAL`], [`PHYSICAL`]); the
//! physics is `rths_models::coupling`, docs/wan.md derives it.
//!
//! At the numerical site `wan-numerical` sends each step's desired motion
//! and damper command across, and publishes the force the structure steps
//! on as the substructure's measurement: the specimen model's force now
//! plus the model's error one round trip ago. At the physical site
//! `wan-physical` plays the motion and the command out of a buffer at a
//! constant delay to the actuator and the plant, which run their tight
//! loop locally, and sends each measurement back with the step it answers.
//! With no delay (lockstep) the answer of a step is in before the
//! structure steps, and the coupling passes it through: the graph equals
//! the local one.
//!
//! [`DELAY`] stands for the link in an in-process run: a fixed delay each
//! way, for the benchmarks and tests.

mod delay;
mod numerical;
mod options;
mod physical;

pub use delay::{DELAY, Delay, delayed};
pub use numerical::{NUMERICAL, WanNumerical};
pub use options::{Options, Scheme};
pub use physical::{PHYSICAL, WanPhysical};

use rths_graph::{Fault, Input, Io};
use rths_messages::Payload;

/// A stream payload: numbered on its link from 1 (0: none yet).
pub(crate) trait Numbered: Payload {
    fn n(&self) -> u64;
}

macro_rules! numbered {
    ($($ty:ident),*) => {
        $(impl Numbered for rths_messages::$ty {
            fn n(&self) -> u64 {
                self.n
            }
        })*
    };
}
numbered!(WanMotion, WanCommand, WanMeasurement);

/// A stream input's new samples since `last` (the number of the newest
/// taken), each once, in order; counts the numbers skipped in `missing`.
pub(crate) fn take_new<T: Numbered, I: Io + ?Sized>(
    io: &mut I,
    input: &mut Input<T>,
    last: &mut u64,
    missing: &mut u64,
    mut each: impl FnMut(T),
) -> Result<(), Fault> {
    loop {
        let s = *io.read(input)?;
        if s.n() <= *last {
            return Ok(());
        }
        *missing += s.n() - *last - 1;
        *last = s.n();
        each(s);
    }
}
