//! Zenoh sessions from explicit endpoints, as zenoh's own examples build them
//! (`mode`, `listen/endpoints`, `connect/endpoints`, `scouting/multicast`).

use std::path::PathBuf;

use anyhow::{Result, anyhow};
use rths_graph::Graph;
use rths_messages::{Mode, keys};
use zenoh::{Config, Session, Wait, qos::CongestionControl};

use rths_app::{
    Launch, bad_input,
    launch::{NodeEntry, process_label},
};

/// Zenoh's runtimes for each node: all of its tasks on one worker thread
/// instead of six threads in five runtimes. A step's samples then cross
/// fewer threads; on the 2-core CI machine the lockstep graph ran 1.03–1.28×
/// (median 1.22×) as fast in five interleaved pairs (docs/benchmarks-history.md). A
/// `ZENOH_RUNTIME` of the user's own wins.
pub const NODE_ZENOH_RUNTIME: &str = "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app), app: (worker_threads: 1))";

/// A process's TLS identity and the run's access-control policy
/// (`[security]` in the launch file, [`identity`]).
#[derive(Debug, Clone)]
pub struct Identity {
    /// Process name (`numerical`, `actuator+plant`), or `launcher-<site>`:
    /// the certificate's common name.
    pub name: String,
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
    pub acl: bool,
    /// Every node process of the run: its name, its nodes and the topics
    /// they publish.
    pub processes: Vec<(String, Vec<String>, Vec<String>)>,
    /// Every site launcher's name (`launcher-<site>`).
    pub launchers: Vec<String>,
}

impl Identity {
    /// Every file of the identity exists; the message names the missing one.
    pub fn check(&self) -> Result<(), String> {
        for (what, p) in [
            ("ca", &self.ca),
            ("certs", &self.cert),
            ("certs", &self.key),
        ] {
            if !p.is_file() {
                return Err(format!(
                    "security.{what}: {} of {} not found",
                    p.display(),
                    self.name
                ));
            }
        }
        Ok(())
    }

    /// Mutual TLS on every link: this process's certificate for listening
    /// and connecting, and only peers signed by the run's CA.
    fn tls(&self) -> Result<String> {
        self.check().map_err(bad_input)?;
        let s = |p: &PathBuf| format!("{:?}", p.display().to_string());
        Ok(format!(
            "{{root_ca_certificate: {ca}, listen_private_key: {key}, listen_certificate: {cert}, \
             enable_mtls: true, connect_private_key: {key}, connect_certificate: {cert}, \
             verify_name_on_connect: true}}",
            ca = s(&self.ca),
            key = s(&self.key),
            cert = s(&self.cert)
        ))
    }

    /// Deny by default; every process (by certificate common name) may
    /// subscribe to the run and send to the others, but each may put only
    /// on its own nodes' keys: their topics, log batches and status, the
    /// control topic for the launchers. So only the actuator's process
    /// commands the plant and only the plant's publishes measurements, and a
    /// peer outside the run gets nothing.
    fn acl(&self, run: &str) -> String {
        let q = |v: &[String]| {
            let items: Vec<String> = v.iter().map(|s| format!("{s:?}")).collect();
            format!("[{}]", items.join(","))
        };
        let everything = q(&[keys::everything(run)]);
        let mut rules = vec![
            format!(
                "{{id: \"subscribe\", messages: [\"declare_subscriber\"], flows: [\"ingress\", \"egress\"], permission: \"allow\", key_exprs: {everything}}}"
            ),
            format!(
                "{{id: \"send\", messages: [\"put\"], flows: [\"egress\"], permission: \"allow\", key_exprs: {everything}}}"
            ),
        ];
        let mut subjects = Vec::new();
        let mut policies = Vec::new();
        let mut all = Vec::new();
        for (process, nodes, topics) in &self.processes {
            let own: Vec<String> = topics
                .iter()
                .flat_map(|t| [keys::topic(run, t), keys::log(run, t)])
                .chain(nodes.iter().map(|node| keys::status(run, node)))
                .collect();
            rules.push(format!(
                "{{id: \"put-{process}\", messages: [\"put\"], flows: [\"ingress\"], permission: \"allow\", key_exprs: {}}}",
                q(&own)
            ));
            subjects.push(format!(
                "{{id: \"{process}\", cert_common_names: [\"{process}\"]}}"
            ));
            policies.push(format!(
                "{{rules: [\"put-{process}\"], subjects: [\"{process}\"]}}"
            ));
            all.push(process.clone());
        }
        rules.push(format!(
            "{{id: \"put-control\", messages: [\"put\"], flows: [\"ingress\"], permission: \"allow\", key_exprs: {}}}",
            q(&[keys::control(run)])
        ));
        subjects.push(format!(
            "{{id: \"launchers\", cert_common_names: {}}}",
            q(&self.launchers)
        ));
        policies.push("{rules: [\"put-control\"], subjects: [\"launchers\"]}".to_string());
        all.push("launchers".to_string());
        policies.push(format!(
            "{{rules: [\"subscribe\", \"send\"], subjects: {}}}",
            q(&all)
        ));
        format!(
            "{{enabled: true, default_permission: \"deny\", rules: [{}], subjects: [{}], policies: [{}]}}",
            rules.join(","),
            subjects.join(","),
            policies.join(",")
        )
    }
}

/// How long a realtime sample waits for room in a link's queue before it is
/// dropped [µs]: a tenth of a 5 kHz tick.
const REALTIME_WAIT_BEFORE_DROP_US: u64 = 20;

/// What a publisher does when a peer's link cannot take a sample: lockstep
/// waits (no sample may be lost, and a vanished peer stops the run
/// anyway); realtime drops it and goes on, so that a cut link or a stalled
/// host never holds up a site's loop, and its own plant reaches its safe
/// state on time ([`crate::input`]'s watchdog). The logger counts what a
/// drop cost as sequence gaps.
pub fn congestion(mode: Mode) -> CongestionControl {
    match mode {
        Mode::Lockstep => CongestionControl::Block,
        Mode::Realtime => CongestionControl::Drop,
    }
}

/// Peer-mode configuration: listen on `listen`, connect to every endpoint of
/// `connect` (retrying until each answers), multicast scouting off so that
/// parallel runs on one network never discover each other.
///
/// Lockstep uses Zenoh's low-latency transport: a put writes to the socket
/// from the calling thread instead of waking a batching task (samples are
/// < 1 kB); it has no queue, so no congestion control either. Realtime
/// uses the queued transport, whose congestion control drops a sample
/// after [`REALTIME_WAIT_BEFORE_DROP_US`]: with the low-latency one, a put
/// to a peer behind a cut link blocks in the socket's write once its
/// buffer is full, until the link's lease expires.
pub fn config(
    listen: &[String],
    connect: &[String],
    secure: Option<(&Identity, &str)>,
    mode: Mode,
) -> Result<Config> {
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
    match mode {
        Mode::Lockstep => {
            // The low-latency transport carries no QoS priorities.
            set(&mut c, "transport/unicast/lowlatency", "true")?;
            set(&mut c, "transport/unicast/qos/enabled", "false")?;
        }
        Mode::Realtime => {
            set(&mut c, "transport/unicast/lowlatency", "false")?;
            set(&mut c, "transport/unicast/qos/enabled", "true")?;
            set(
                &mut c,
                "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
                &REALTIME_WAIT_BEFORE_DROP_US.to_string(),
            )?;
            // The samples' and the log batches' queues as deep as Zenoh
            // allows (16 batches of 64 KiB), for bursts on a slow link.
            for q in ["real_time", "data_high", "data_low"] {
                set(&mut c, &format!("transport/link/tx/queue/size/{q}"), "16")?;
            }
        }
    }
    set(&mut c, "scouting/gossip/enabled", "false")?;
    if let Some((id, run)) = secure {
        set(&mut c, "transport/link/tls", &id.tls()?)?;
        if id.acl {
            set(&mut c, "access_control", &id.acl(run))?;
        }
    }
    Ok(c)
}

fn serde_json_array(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", items.join(","))
}

/// Opens a peer session (blocks until all `connect` endpoints answer);
/// `secure`: this process's identity and the run id, for TLS and the ACL;
/// `mode`: the run's, for how its links treat congestion ([`config`]).
pub fn open(
    listen: &[String],
    connect: &[String],
    secure: Option<(&Identity, &str)>,
    mode: Mode,
) -> Result<Session> {
    zenoh::open(config(listen, connect, secure, mode)?)
        .wait()
        .map_err(|e| anyhow!("zenoh open (listen {listen:?}): {e}"))
}

/// Opens the session of the process that `node` runs in, as the launch
/// file describes it: its listen endpoint, the connections it opens
/// ([`Launch::connect_endpoints`]) and, with `[security]`, its identity
/// (the access policy from the `graph`'s outputs).
pub fn open_for(launch: &Launch, node: &NodeEntry, run: &str, graph: &Graph) -> Result<Session> {
    let connect = launch.connect_endpoints(&node.site, &node.listen);
    let identity = identity(launch, &launch.process_name(node), graph);
    open(
        std::slice::from_ref(&node.listen),
        &connect,
        identity.as_ref().map(|i| (i, run)),
        launch.file.mode.into(),
    )
}

/// The TLS identity of process `name` (a [`Launch::process_name`] or
/// `launcher-<site>`), when the launch file has `[security]`; each process
/// may publish the topics of its nodes in `graph`.
pub fn identity(launch: &Launch, name: &str, graph: &Graph) -> Option<Identity> {
    let s = launch.file.security.as_ref()?;
    let dir = launch.relative(&s.certs);
    Some(Identity {
        name: name.to_string(),
        ca: launch.relative(&s.ca),
        cert: dir.join(format!("{name}.pem")),
        key: dir.join(format!("{name}.key")),
        acl: s.acl,
        processes: launch
            .all_processes()
            .into_iter()
            .map(|p| {
                let nodes: Vec<String> = p.iter().map(|n| n.name.clone()).collect();
                let topics = nodes
                    .iter()
                    .filter_map(|n| graph.index_of(n))
                    .flat_map(|i| graph.nodes[i].outputs().map(String::from))
                    .collect();
                (process_label(&p), nodes, topics)
            })
            .collect(),
        launchers: launch
            .file
            .sites
            .keys()
            .map(|s| format!("launcher-{s}"))
            .collect(),
    })
}
