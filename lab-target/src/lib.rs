//! A lab's real-time target, reached over UDP: the physical substructure as
//! a lab runs it, behind a Simulink Real-Time (Speedgoat, xPC), dSPACE or
//! servo-controller target that closes the actuator's loop and samples the
//! LVDT and load cell at its own clock.
//!
//! - [`layout`]: the two datagrams, as ordered typed field lists from the
//!   launch file's `[target]` table;
//! - [`client`]: the plant backend that talks to the target
//!   ([`client::UdpTarget`], `backend = "udp"`), registered by [`backend`];
//! - [`emulator`]: `rths target`, an emulator of the target to try the
//!   coupling before any oil flows.
//!
//! The protocol, the timing and a worked Simulink layout: `docs/hardware.md`.

pub mod backend;
pub mod client;
pub mod emulator;
pub mod layout;
