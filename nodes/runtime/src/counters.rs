//! The counters and latency histograms a node's inputs and outputs update
//! and its status reports.

use std::{
    collections::BTreeMap,
    sync::{Arc, Mutex, MutexGuard},
};

use rths_messages::Counters;
use rths_recording::latency::Latency;

/// Counters and latency, updated by inputs and outputs, reported in status.
#[derive(Debug, Default)]
pub(crate) struct Shared {
    pub(crate) counters: Counters,
    pub(crate) latency: BTreeMap<String, Latency>,
    pub(crate) detail: String,
    pub(crate) backend: BTreeMap<String, u64>,
}

/// One node's [`Shared`], behind its lock.
pub(crate) type SharedRef = Arc<Mutex<Shared>>;

/// Locks `shared`; a panicked holder leaves plain counters, still usable.
pub(crate) fn lock(shared: &SharedRef) -> MutexGuard<'_, Shared> {
    shared.lock().unwrap_or_else(|p| p.into_inner())
}
