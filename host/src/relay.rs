//! A fault-injecting relay for the link between two sites: what `tc netem`
//! would do, for kernels without it. It forwards UDP datagrams or a
//! TCP byte stream from a listen address to a target, each way, and delays
//! every datagram/chunk by `delay + U(0, jitter)`, and loses a fraction
//! `loss` of them. A lost UDP datagram is gone, and because each datagram's
//! delay is drawn on its own, datagrams closer than the jitter are reordered.
//! A TCP stream cannot lose bytes: loss on the path shows up as a
//! retransmission, so a "lost" chunk arrives `rto` later and holds up every
//! chunk behind it, as TCP's head-of-line blocking does. Seeded, so a failing
//! run can be replayed.
//!
//! Zenoh does not retransmit over UDP (reliability is left to the link), so
//! a lossy UDP link also loses declarations and control messages; the tests
//! use it to show that lockstep then aborts cleanly.
//!
//! Zenoh's `udp/` and `tcp/` links go through it unchanged; a site reaches
//! the other site's endpoints through the relay with `[sites.X] via` in the
//! launch file.

use std::{
    collections::{BinaryHeap, HashMap},
    io::{Read, Write},
    net::{SocketAddr, TcpListener, TcpStream, UdpSocket},
    sync::{
        Arc, Condvar, Mutex,
        atomic::{AtomicU64, Ordering},
        mpsc,
    },
    thread,
    time::{Duration, Instant},
};

use rand_core::{Rng, SeedableRng};

/// What the relay does to each datagram or chunk.
#[derive(Debug, Clone, Copy)]
pub struct Impairment {
    /// Fixed one-way delay [s].
    pub delay_s: f64,
    /// Uniform jitter added to the delay, in [0, jitter_s] [s].
    pub jitter_s: f64,
    /// Probability of losing a datagram or chunk, in [0, 1).
    pub loss: f64,
    /// TCP: the extra delay of a lost chunk (its retransmission) [s].
    pub rto_s: f64,
    pub seed: u64,
}

impl Impairment {
    /// Checks the ranges; the message names the option.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.delay_s.is_finite() && self.delay_s >= 0.0) {
            return Err(format!(
                "--delay-ms: must be ≥ 0, got {}",
                self.delay_s * 1e3
            ));
        }
        if !(self.jitter_s.is_finite() && self.jitter_s >= 0.0) {
            return Err(format!(
                "--jitter-ms: must be ≥ 0, got {}",
                self.jitter_s * 1e3
            ));
        }
        if !(self.loss.is_finite() && (0.0..1.0).contains(&self.loss)) {
            return Err(format!(
                "--loss: must be a fraction in [0, 1), got {}",
                self.loss
            ));
        }
        if !(self.rto_s.is_finite() && self.rto_s >= 0.0) {
            return Err(format!("--rto-ms: must be ≥ 0, got {}", self.rto_s * 1e3));
        }
        Ok(())
    }
}

/// The fate of each packet, drawn from a seeded generator.
pub struct Fate {
    imp: Impairment,
    rng: rand_pcg::Pcg64Mcg,
}

impl Fate {
    pub fn new(imp: Impairment, stream: u64) -> Self {
        Self {
            imp,
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(imp.seed ^ stream.wrapping_mul(0x9E37_79B9)),
        }
    }

    fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn lost(&mut self) -> bool {
        self.imp.loss > 0.0 && self.uniform() < self.imp.loss
    }

    fn delay(&mut self) -> f64 {
        self.imp.delay_s + self.imp.jitter_s * self.uniform()
    }

    /// The delay of the next datagram, or `None` when it is lost.
    pub fn datagram(&mut self) -> Option<Duration> {
        if self.lost() {
            return None;
        }
        Some(Duration::from_secs_f64(self.delay()))
    }

    /// The delay of the next stream chunk and whether it was retransmitted.
    pub fn chunk(&mut self) -> (Duration, bool) {
        let lost = self.lost();
        let d = self.delay() + if lost { self.imp.rto_s } else { 0.0 };
        (Duration::from_secs_f64(d), lost)
    }
}

/// Counts since start, shared by every forwarding thread.
#[derive(Debug, Default)]
pub struct RelayCounts {
    pub forwarded: AtomicU64,
    pub dropped: AtomicU64,
    /// Datagrams sent after one that arrived later than them.
    pub reordered: AtomicU64,
    /// TCP chunks delayed by a retransmission.
    pub retransmitted: AtomicU64,
    pub bytes: AtomicU64,
}

impl RelayCounts {
    pub fn line(&self) -> String {
        format!(
            "forwarded {} dropped {} reordered {} retransmitted {} bytes {}",
            self.forwarded.load(Ordering::Relaxed),
            self.dropped.load(Ordering::Relaxed),
            self.reordered.load(Ordering::Relaxed),
            self.retransmitted.load(Ordering::Relaxed),
            self.bytes.load(Ordering::Relaxed)
        )
    }
}

/// A datagram waiting in the delay line.
struct Pending {
    due: Instant,
    order: u64,
    socket: Arc<UdpSocket>,
    to: Option<SocketAddr>,
    data: Vec<u8>,
}

impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        self.due == o.due && self.order == o.order
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    // Earliest due first (BinaryHeap is a max-heap).
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        o.due.cmp(&self.due).then(o.order.cmp(&self.order))
    }
}

/// The delay line every UDP datagram goes through, sent by one thread.
struct DelayLine {
    queue: Mutex<BinaryHeap<Pending>>,
    ready: Condvar,
    next_order: AtomicU64,
}

impl DelayLine {
    fn push(&self, due: Instant, socket: Arc<UdpSocket>, to: Option<SocketAddr>, data: Vec<u8>) {
        let order = self.next_order.fetch_add(1, Ordering::Relaxed);
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        q.push(Pending {
            due,
            order,
            socket,
            to,
            data,
        });
        self.ready.notify_one();
    }

    fn run(&self, counts: &RelayCounts) {
        // The newest order sent on each path (socket, destination): a
        // datagram older than that on its own path was reordered.
        let mut last_order: HashMap<(usize, Option<SocketAddr>), u64> = HashMap::new();
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            let now = Instant::now();
            match q.peek() {
                Some(p) if p.due <= now => {
                    let Some(p) = q.pop() else { continue };
                    drop(q);
                    let sent = match p.to {
                        Some(to) => p.socket.send_to(&p.data, to),
                        None => p.socket.send(&p.data),
                    };
                    if sent.is_ok() {
                        counts.forwarded.fetch_add(1, Ordering::Relaxed);
                        counts
                            .bytes
                            .fetch_add(p.data.len() as u64, Ordering::Relaxed);
                    }
                    let path = (Arc::as_ptr(&p.socket) as usize, p.to);
                    let newest = last_order.entry(path).or_insert(0);
                    if p.order < *newest {
                        counts.reordered.fetch_add(1, Ordering::Relaxed);
                    }
                    *newest = (*newest).max(p.order);
                    q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
                }
                Some(p) => {
                    let wait = p.due - now;
                    q = self
                        .ready
                        .wait_timeout(q, wait)
                        .unwrap_or_else(|p| p.into_inner())
                        .0;
                }
                None => q = self.ready.wait(q).unwrap_or_else(|p| p.into_inner()),
            }
        }
    }
}

/// Relays UDP from `listen` to `target` (and the answers back) until the
/// process ends. Each client address gets its own upstream socket, as a NAT
/// would give it.
pub fn udp(
    listen: SocketAddr,
    target: SocketAddr,
    imp: Impairment,
    counts: Arc<RelayCounts>,
) -> std::io::Result<()> {
    let front = Arc::new(UdpSocket::bind(listen)?);
    let line = Arc::new(DelayLine {
        queue: Mutex::new(BinaryHeap::new()),
        ready: Condvar::new(),
        next_order: AtomicU64::new(0),
    });
    {
        let (line, counts) = (line.clone(), counts.clone());
        thread::spawn(move || line.run(&counts));
    }
    let unspecified: SocketAddr = if target.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    }
    .parse()
    .expect("literal address");
    let mut upstream: HashMap<SocketAddr, Arc<UdpSocket>> = HashMap::new();
    let mut fate = Fate::new(imp, u64::from(listen.port()));
    let mut buf = vec![0u8; 65_536];
    loop {
        let (n, client) = match front.recv_from(&mut buf) {
            Ok(r) => r,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
            Err(e) => return Err(e),
        };
        let up = match upstream.get(&client) {
            Some(u) => u.clone(),
            None => {
                let u = Arc::new(UdpSocket::bind(unspecified)?);
                u.connect(target)?;
                upstream.insert(client, u.clone());
                // The answers: target → this upstream socket → client.
                let (u2, front, line, counts) =
                    (u.clone(), front.clone(), line.clone(), counts.clone());
                let mut back = Fate::new(imp, u64::from(client.port()) << 16);
                thread::spawn(move || {
                    let mut buf = vec![0u8; 65_536];
                    loop {
                        let n = match u2.recv(&mut buf) {
                            Ok(n) => n,
                            // An ICMP "port unreachable" for an earlier
                            // datagram (the target was not up yet): the
                            // client retries, so keep listening.
                            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                                continue;
                            }
                            Err(_) => break,
                        };
                        match back.datagram() {
                            Some(d) => line.push(
                                Instant::now() + d,
                                front.clone(),
                                Some(client),
                                buf[..n].to_vec(),
                            ),
                            None => {
                                counts.dropped.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                });
                u
            }
        };
        match fate.datagram() {
            Some(d) => line.push(Instant::now() + d, up, None, buf[..n].to_vec()),
            None => {
                counts.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// One direction of a relayed TCP connection: chunks keep their order (the
/// due time never decreases), so jitter varies the delay without reordering
/// and a retransmitted chunk holds up those behind it.
fn pump(mut from: TcpStream, mut to: TcpStream, mut fate: Fate, counts: Arc<RelayCounts>) {
    let retransmits = counts.clone();
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    let writer = thread::spawn(move || {
        for (due, data) in rx {
            let now = Instant::now();
            if due > now {
                thread::sleep(due - now);
            }
            if to.write_all(&data).is_err() {
                break;
            }
            counts.forwarded.fetch_add(1, Ordering::Relaxed);
            counts.bytes.fetch_add(data.len() as u64, Ordering::Relaxed);
        }
        let _ = to.shutdown(std::net::Shutdown::Write);
    });
    let mut buf = vec![0u8; 65_536];
    let mut last = Instant::now();
    while let Ok(n) = from.read(&mut buf) {
        if n == 0 {
            break;
        }
        let (d, retransmitted) = fate.chunk();
        if retransmitted {
            retransmits.retransmitted.fetch_add(1, Ordering::Relaxed);
        }
        last = last.max(Instant::now() + d);
        if tx.send((last, buf[..n].to_vec())).is_err() {
            break;
        }
    }
    drop(tx);
    let _ = writer.join();
}

/// Relays TCP connections from `listen` to `target` until the process ends.
pub fn tcp(
    listen: SocketAddr,
    target: SocketAddr,
    imp: Impairment,
    counts: Arc<RelayCounts>,
) -> std::io::Result<()> {
    let l = TcpListener::bind(listen)?;
    let mut n = 0u64;
    for client in l.incoming() {
        let Ok(client) = client else { continue };
        let Ok(server) = TcpStream::connect(target) else {
            continue; // the target is not up yet: the client retries
        };
        let _ = (client.set_nodelay(true), server.set_nodelay(true));
        let (c2, s2) = match (client.try_clone(), server.try_clone()) {
            (Ok(c), Ok(s)) => (c, s),
            _ => continue,
        };
        n += 2;
        let (ca, cb) = (counts.clone(), counts.clone());
        let (fa, fb) = (Fate::new(imp, n), Fate::new(imp, n + 1));
        thread::spawn(move || pump(client, server, fa, ca));
        thread::spawn(move || pump(s2, c2, fb, cb));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imp(delay_ms: f64, jitter_ms: f64, loss: f64) -> Impairment {
        Impairment {
            delay_s: delay_ms * 1e-3,
            jitter_s: jitter_ms * 1e-3,
            loss,
            rto_s: 0.05,
            seed: 7,
        }
    }

    #[test]
    fn fate_draws_the_configured_loss_and_delay_range() {
        let mut f = Fate::new(imp(2.0, 1.0, 0.1), 1);
        let draws: Vec<Option<Duration>> = (0..20_000).map(|_| f.datagram()).collect();
        let lost = draws.iter().filter(|d| d.is_none()).count() as f64 / 20_000.0;
        assert!((lost - 0.1).abs() < 0.01, "loss {lost}");
        let ds: Vec<f64> = draws.iter().flatten().map(|d| d.as_secs_f64()).collect();
        let (lo, hi) = ds
            .iter()
            .fold((1.0f64, 0.0f64), |(a, b), &d| (a.min(d), b.max(d)));
        let mean = ds.iter().sum::<f64>() / ds.len() as f64;
        assert!(lo >= 2e-3 && hi <= 3e-3, "{lo} {hi}");
        assert!((mean - 2.5e-3).abs() < 2e-5, "mean {mean}");
        // TCP chunks are never dropped: a lost one comes an RTO later.
        let chunks: Vec<(Duration, bool)> = (0..20_000).map(|_| f.chunk()).collect();
        let late = chunks.iter().filter(|(_, r)| *r).count() as f64 / 20_000.0;
        assert!((late - 0.1).abs() < 0.01, "retransmitted {late}");
        assert!(
            chunks
                .iter()
                .all(|(d, r)| (*d >= Duration::from_millis(52)) == *r)
        );
    }

    #[test]
    fn udp_relay_delays_drops_and_reorders() {
        let target = UdpSocket::bind("127.0.0.1:0").unwrap();
        let t_addr = target.local_addr().unwrap();
        let listen: SocketAddr = {
            let s = UdpSocket::bind("127.0.0.1:0").unwrap();
            s.local_addr().unwrap()
        };
        let counts = Arc::new(RelayCounts::default());
        let c2 = counts.clone();
        thread::spawn(move || udp(listen, t_addr, imp(5.0, 4.0, 0.2), c2));
        thread::sleep(Duration::from_millis(100));
        // The target reads (and answers through the relay) while the client
        // sends: 500 datagrams left unread would overrun its socket buffer.
        let reader = thread::spawn(move || {
            target
                .set_read_timeout(Some(Duration::from_millis(300)))
                .unwrap();
            let mut got = Vec::new();
            let mut buf = [0u8; 16];
            let mut first = None;
            while let Ok((n, from)) = target.recv_from(&mut buf) {
                first.get_or_insert(Instant::now());
                got.push(u32::from_le_bytes(buf[..n].try_into().unwrap()));
                target.send_to(&buf[..n], from).unwrap();
            }
            (got, first)
        });
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(300)))
            .unwrap();
        let answers = {
            let c = client.try_clone().unwrap();
            thread::spawn(move || {
                let mut buf = [0u8; 16];
                let mut back = 0;
                while c.recv(&mut buf).is_ok() {
                    back += 1;
                }
                back
            })
        };
        let sent_at = Instant::now();
        for i in 0u32..500 {
            client.send_to(&i.to_le_bytes(), listen).unwrap();
            thread::sleep(Duration::from_micros(200));
        }
        let (got, first) = reader.join().unwrap();
        let first = first.map(|f| f - sent_at);
        let lost = 500 - got.len();
        assert!((60..=140).contains(&lost), "dropped {lost} of 500 at 20 %");
        assert!(first.unwrap() >= Duration::from_millis(5), "{first:?}");
        let inversions = got.windows(2).filter(|w| w[1] < w[0]).count();
        assert!(
            inversions > 10,
            "jitter 4 ms over 0.2 ms spacing must reorder: {inversions}"
        );
        let back = answers.join().unwrap();
        assert!(
            back > 0 && back < got.len(),
            "answers back: {back} of {}",
            got.len()
        );
        assert_eq!(
            counts.dropped.load(Ordering::Relaxed) as usize,
            lost + got.len() - back
        );
    }

    #[test]
    fn tcp_relay_keeps_order_and_delays() {
        let server = TcpListener::bind("127.0.0.1:0").unwrap();
        let s_addr = server.local_addr().unwrap();
        let listen = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap();
        let counts = Arc::new(RelayCounts::default());
        let c2 = counts.clone();
        thread::spawn(move || tcp(listen, s_addr, imp(10.0, 5.0, 0.5), c2));
        thread::sleep(Duration::from_millis(100));
        let mut c = TcpStream::connect(listen).unwrap();
        let (mut s, _) = server.accept().unwrap();
        let payload: Vec<u8> = (0..200_000u32).map(|i| (i % 251) as u8).collect();
        let t = Instant::now();
        let p2 = payload.clone();
        let w = thread::spawn(move || {
            for chunk in p2.chunks(1000) {
                c.write_all(chunk).unwrap();
            }
            c
        });
        let mut got = vec![0u8; payload.len()];
        s.read_exact(&mut got).unwrap();
        assert!(t.elapsed() >= Duration::from_millis(10));
        assert_eq!(
            got, payload,
            "a TCP relay must keep the byte order, losses included"
        );
        assert!(counts.retransmitted.load(Ordering::Relaxed) > 0);
        // And back.
        s.write_all(b"pong").unwrap();
        let mut c = w.join().unwrap();
        let mut b = [0u8; 4];
        c.read_exact(&mut b).unwrap();
        assert_eq!(&b, b"pong");
    }
}
