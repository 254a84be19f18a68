//! What rths asks of the machines it runs on and of the network between
//! its sites, apart from the node graph itself:
//! - [`sched`]: SCHED_FIFO priorities and CPU pinning for the realtime loop;
//! - [`steal`]: the hypervisor's steal time per CPU, reported beside a
//!   realtime run's deadline misses;
//! - [`relay`]: a relay that delays, jitters and loses the traffic between
//!   two sites, for kernels without `netem`.
//!
//! The two modules that call the OS directly are the only ones of the
//! workspace allowed `unsafe` code; each call says why it is sound.

#[allow(unsafe_code)]
pub mod sched;
#[allow(unsafe_code)]
pub mod steal;

pub mod relay;
