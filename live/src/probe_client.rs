//! A client of the Foxglove WebSocket protocol (`foxglove.sdk.v1`) that subscribes to
//! every channel a server advertises and reports what arrived: each
//! topic's messages, rate and losses, and what the server answered to a
//! publish and a parameter change. It can also be the slow client: a small
//! receive buffer and a stall in which it reads nothing.

use std::{
    collections::{BTreeMap, HashMap},
    path::PathBuf,
    sync::Arc,
    time::{Duration, Instant, SystemTime, UNIX_EPOCH},
};

use foxglove::ws_protocol::server::ServerMessage;
use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::{
    Connector,
    tungstenite::{Message, client::IntoClientRequest, http::HeaderValue},
};

use crate::Error;

/// What to probe and how.
#[derive(Debug, Clone)]
pub struct ProbeOptions {
    /// `ws://host:port` or `wss://host:port`.
    pub url: String,
    /// PEM certificate(s) to trust for `wss://`.
    pub ca: Option<PathBuf>,
    /// How long to listen at most [s] (less if the server closes first).
    pub seconds: f64,
    /// How long to keep trying to connect [s] (the run may not be up yet).
    pub connect_timeout_s: f64,
    /// After subscribing, read nothing for this long [s] (a stalled client).
    pub stall_s: f64,
    /// The socket's receive buffer [bytes] (a slow link), if set.
    pub recv_buffer: Option<u32>,
    /// Try to publish and to set a parameter; the answers go in
    /// [`Probe::refused`].
    pub try_publish: bool,
    /// The live view's rate [Hz]: a gap of more than one 1/rate bin between
    /// two samples of a topic counts the bins between as lost.
    pub rate_hz: f64,
}

/// One topic as the client saw it.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TopicSeen {
    pub messages: u64,
    /// Sample times of the first and last message [s] (from their `t`).
    pub first_t: Option<f64>,
    pub last_t: Option<f64>,
    /// Messages per second of sample time.
    pub rate_hz: f64,
    /// Samples missing from the run's start to the last received (sample
    /// topics only): a client that connects mid-run counts what it missed.
    pub lost: u64,
    /// For a realtime run: when the first message arrived, after the
    /// run's start (its `wall_ns` − `t`) [s].
    pub first_after_start_s: Option<f64>,
    /// The topic's first message.
    pub sample: Option<serde_json::Value>,
    #[serde(skip)]
    last_bin: Option<i64>,
}

/// What a probe saw.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Probe {
    pub server: String,
    pub topics: BTreeMap<String, TopicSeen>,
    /// The server's error statuses (its answers to a publish or a
    /// parameter change).
    pub refused: Vec<String>,
    /// The last message of the live view's statistics topic.
    pub stats: Option<serde_json::Value>,
    /// Whether the server ended the connection (the run ended).
    pub closed_by_server: bool,
    pub listened_s: f64,
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Events (statuses, run control, the live statistics) come as they
/// happen; every other topic is a sample topic at the view's rate.
fn is_sample_topic(topic: &str) -> bool {
    !(topic.starts_with("/rths/status/") || topic == "/rths/control" || topic == crate::STATS_TOPIC)
}

impl Probe {
    fn record(&mut self, topic: &str, data: &[u8], rate_hz: f64) {
        let v: serde_json::Value = serde_json::from_slice(data).unwrap_or_default();
        if topic == crate::STATS_TOPIC {
            self.stats = Some(v.clone());
        }
        let seen = self.topics.entry(topic.to_string()).or_default();
        seen.messages += 1;
        if seen.sample.is_none() {
            seen.sample = Some(v.clone());
        }
        let Some(t) = v.get("t").and_then(serde_json::Value::as_f64) else {
            return;
        };
        if seen.first_t.is_none() {
            seen.first_t = Some(t);
            if let Some(wall) = v.get("wall_ns").and_then(serde_json::Value::as_u64) {
                let start = wall as f64 * 1e-9 - t;
                seen.first_after_start_s = Some(now_ns() as f64 * 1e-9 - start);
            }
        }
        seen.last_t = Some(t);
        // The bins of 1/rate from the run's start (t = 0) that brought
        // nothing: before the first message and between two.
        let bin = (t * rate_hz + 1e-6).floor() as i64;
        if is_sample_topic(topic) {
            let last = seen.last_bin.unwrap_or(-1);
            seen.lost += (bin - last - 1).max(0) as u64;
        }
        seen.last_bin = Some(bin);
    }
}

fn connector(ca: &Option<PathBuf>) -> Result<Option<Connector>, Error> {
    use rustls_pki_types::{CertificateDer, pem::PemObject};
    let Some(ca) = ca else { return Ok(None) };
    let mut roots = rustls::RootCertStore::empty();
    let certs = CertificateDer::pem_file_iter(ca)
        .map_err(|e| Error::Probe(format!("--ca {}: {e}", ca.display())))?;
    for c in certs {
        let c = c.map_err(|e| Error::Probe(format!("--ca {}: {e}", ca.display())))?;
        roots
            .add(c)
            .map_err(|e| Error::Probe(format!("--ca {}: {e}", ca.display())))?;
    }
    // ring: the provider the project's other TLS (Zenoh's) builds already.
    #[allow(deprecated)]
    let provider = rustls::crypto::ring::default_provider();
    let config = rustls::ClientConfig::builder_with_provider(Arc::new(provider))
        .with_safe_default_protocol_versions()
        .map_err(|e| Error::Probe(e.to_string()))?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(Some(Connector::Rustls(Arc::new(config))))
}

/// Connects (retrying until `connect_timeout_s`), subscribes to every
/// channel and listens; returns what it saw.
pub fn probe(opts: &ProbeOptions) -> Result<Probe, Error> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Error::Probe(format!("starting a runtime: {e}")))?;
    rt.block_on(run(opts))
}

async fn run(opts: &ProbeOptions) -> Result<Probe, Error> {
    let mut request = opts
        .url
        .as_str()
        .into_client_request()
        .map_err(|e| Error::Probe(format!("{}: {e}", opts.url)))?;
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let uri = request.uri().clone();
    let host = uri.host().unwrap_or("127.0.0.1").to_string();
    let port = uri
        .port_u16()
        .unwrap_or(if uri.scheme_str() == Some("wss") {
            443
        } else {
            80
        });
    let tls = connector(&opts.ca)?;
    let started = Instant::now();
    let connect_deadline = started + Duration::from_secs_f64(opts.connect_timeout_s.max(0.0));
    let mut ws = loop {
        let attempt = async {
            let addr = tokio::net::lookup_host((host.as_str(), port))
                .await?
                .next()
                .ok_or_else(|| std::io::Error::other("no address"))?;
            let socket = if addr.is_ipv4() {
                tokio::net::TcpSocket::new_v4()?
            } else {
                tokio::net::TcpSocket::new_v6()?
            };
            if let Some(b) = opts.recv_buffer {
                socket.set_recv_buffer_size(b)?;
            }
            socket.connect(addr).await
        };
        match attempt.await {
            Ok(stream) => {
                let (ws, _) = tokio_tungstenite::client_async_tls_with_config(
                    request.clone(),
                    stream,
                    None,
                    tls.clone(),
                )
                .await
                .map_err(|e| Error::Probe(format!("{}: {e}", opts.url)))?;
                break ws;
            }
            Err(e) if Instant::now() >= connect_deadline => {
                return Err(Error::Probe(format!("{}: cannot connect: {e}", opts.url)));
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    };
    let mut seen = Probe::default();
    let mut subscriptions: HashMap<u32, String> = HashMap::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(opts.seconds.max(0.0));
    let listen_start = Instant::now();
    let mut stalled = opts.stall_s <= 0.0;
    loop {
        let next = match tokio::time::timeout_at(deadline, ws.next()).await {
            Err(_) => break,
            Ok(None) | Ok(Some(Err(_))) => {
                seen.closed_by_server = true;
                break;
            }
            Ok(Some(Ok(m))) => m,
        };
        match next {
            Message::Text(text) => match ServerMessage::parse_json(&text) {
                Ok(ServerMessage::ServerInfo(info)) => {
                    seen.server = info.name.clone();
                    if opts.try_publish {
                        let advertise = serde_json::json!({"op": "advertise", "channels": [
                            {"id": 1, "topic": "/rths/command", "encoding": "json", "schemaName": "rths.command"}]});
                        let set = serde_json::json!({"op": "setParameters", "parameters": [
                            {"name": "gain", "value": 2.0}]});
                        let mut data = vec![1u8];
                        data.extend_from_slice(&1u32.to_le_bytes());
                        data.extend_from_slice(br#"{"v_cmd": 10.0}"#);
                        for m in [
                            Message::text(advertise.to_string()),
                            Message::binary(data),
                            Message::text(set.to_string()),
                        ] {
                            let _ = ws.send(m).await;
                        }
                    }
                }
                Ok(ServerMessage::Advertise(adv)) => {
                    let subs: Vec<serde_json::Value> = adv
                        .channels
                        .iter()
                        .map(|c| {
                            let id = c.id as u32;
                            subscriptions.insert(id, c.topic.to_string());
                            serde_json::json!({"id": id, "channelId": c.id})
                        })
                        .collect();
                    let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                    let _ = ws.send(Message::text(msg.to_string())).await;
                }
                Ok(ServerMessage::Status(st)) => {
                    if matches!(
                        st.level,
                        foxglove::ws_protocol::server::status::Level::Error
                    ) {
                        seen.refused.push(st.message.clone());
                    }
                }
                _ => {}
            },
            Message::Binary(data) => {
                if let Ok(ServerMessage::MessageData(m)) = ServerMessage::parse_binary(&data)
                    && let Some(topic) = subscriptions.get(&m.subscription_id)
                {
                    let topic = topic.clone();
                    seen.record(&topic, &m.data, opts.rate_hz);
                }
            }
            Message::Close(_) => {
                seen.closed_by_server = true;
                break;
            }
            _ => {}
        }
        if !stalled && !subscriptions.is_empty() {
            // Subscribed: now be the client that reads nothing.
            stalled = true;
            tokio::time::sleep(Duration::from_secs_f64(opts.stall_s)).await;
        }
    }
    seen.listened_s = listen_start.elapsed().as_secs_f64();
    for t in seen.topics.values_mut() {
        if let (Some(a), Some(b)) = (t.first_t, t.last_t)
            && b > a
        {
            t.rate_hz = (t.messages - 1) as f64 / (b - a);
        }
    }
    let _ = ws.close(None).await;
    Ok(seen)
}
