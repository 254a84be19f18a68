//! The `udp` plant backend's registration: its `[target]` table (the
//! plant node's own `[nodes.target]`, or the launch file's), checked when
//! the graph is built and opened (the socket bound) at the node's prepare.

use anyhow::Result;
use rths_app::bad_input;
use rths_graph::{Backend, BackendConfig};
use rths_messages::Mode;
use rths_models::plant::PlantBackend;

use crate::{
    client::{Answering, UdpTarget, address},
    layout::{Layouts, TargetSection},
};

/// A lab's real-time target over UDP (docs/hardware.md).
pub static UDP: Backend = Backend {
    name: "udp",
    section: Some("target"),
    check,
    open,
};

/// The `[target]` table of a plant node with `backend = "udp"`.
pub fn section(config: &BackendConfig) -> Result<TargetSection> {
    let table = config.section.clone().ok_or_else(|| {
        bad_input(format!(
            "{}: the udp backend needs its [target] table (the target's address and the datagrams' layouts)",
            config.field
        ))
    })?;
    table
        .try_into()
        .map_err(|e: toml::de::Error| bad_input(format!("{}: {}", config.field, e.message())))
}

fn check(config: &BackendConfig) -> Result<()> {
    let s = section(config)?;
    let named = |e: String| bad_input(format!("{}: {e}", config.field));
    Layouts::new(&s).map_err(|e| named(e.to_string()))?;
    for (field, a) in [("target.address", &s.address), ("target.listen", &s.listen)] {
        address(field, a).map_err(named)?;
    }
    Ok(())
}

fn open(
    config: &BackendConfig,
    _sim: rths_models::plant::SimPlant,
) -> Result<Box<dyn PlantBackend>> {
    let s = section(config)?;
    let answering = match config.mode {
        Mode::Lockstep => Answering::Stepped,
        Mode::Realtime => Answering::FreeRunning,
    };
    let udp = UdpTarget::new(&s, answering, config.dt, config.max_age_steps)
        .map_err(|e| bad_input(format!("{}: {e}", config.field)))?;
    Ok(Box::new(udp))
}
