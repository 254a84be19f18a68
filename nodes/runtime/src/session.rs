//! Zenoh sessions from explicit endpoints, as zenoh's own examples build them
//! (`mode`, `listen/endpoints`, `connect/endpoints`, `scouting/multicast`).

use anyhow::{Result, anyhow};
use zenoh::{Config, Session, Wait};

/// Peer-mode configuration: listen on `listen`, connect to every endpoint of
/// `connect` (retrying until each answers), multicast scouting off so that
/// parallel runs on one network never discover each other.
pub fn config(listen: &[String], connect: &[String]) -> Result<Config> {
    let mut c = Config::default();
    let json = |v: &[String]| serde_json_array(v);
    let set = |c: &mut Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| anyhow!("zenoh config {k} = {v}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "listen/endpoints", &json(listen))?;
    set(&mut c, "connect/endpoints", &json(connect))?;
    // Block in open() until every endpoint is connected: a node is ready only
    // when it reaches every other process of the run.
    set(&mut c, "connect/timeout_ms", "-1")?;
    set(
        &mut c,
        "connect/retry",
        "{period_init_ms: 50, period_max_ms: 500, period_increase_factor: 2}",
    )?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    // Low-latency transport: a put writes to the socket from the calling
    // thread instead of waking a batching task (samples are < 1 kB). It
    // cannot carry QoS priorities, so those are off.
    set(&mut c, "transport/unicast/lowlatency", "true")?;
    set(&mut c, "transport/unicast/qos/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    Ok(c)
}

fn serde_json_array(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", items.join(","))
}

/// Opens a peer session (blocks until all `connect` endpoints answer).
pub fn open(listen: &[String], connect: &[String]) -> Result<Session> {
    zenoh::open(config(listen, connect)?)
        .wait()
        .map_err(|e| anyhow!("zenoh open (listen {listen:?}): {e}"))
}
