//! The plant backend that talks to a lab's real-time target over UDP
//! (`backend = "udp"`). Each step it sends the command datagram and reads
//! the target's measurement:
//!
//! - **stepped** (lockstep runs): it waits for the measurement that echoes
//!   the command just sent, up to the timeout;
//! - **free-running** (realtime runs): it takes the newest measurement that
//!   has come, holds the last one when none did, and counts it.
//!
//! A datagram from another address, of the wrong length, with a value that
//! is not of its field's kind, or answering a command older than the newest
//! answered, is rejected and counted, never used. The target silent for
//! `timeout_ms`, its interlock tripped, or its clock going back while it
//! answers the current commands (a restart) is a fault: the run aborts and
//! the plant goes to its safe state, whose commands this backend still
//! sends, at the loop's rate, to a target that no longer answers.

use std::{
    io::ErrorKind,
    net::{SocketAddr, ToSocketAddrs, UdpSocket},
    thread,
    time::{Duration, Instant},
};

use rths_models::plant::{PlantBackend, PlantFault, PlantMeasurement, Trial};

use crate::layout::{Command, DecodeError, Layouts, Measurement, Status, TargetSection};

/// How the target answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answering {
    /// One measurement for each command, of that command (lockstep).
    Stepped,
    /// Measurements at the target's own clock, of its newest command
    /// (realtime).
    FreeRunning,
}

/// What the backend saw of the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    pub sent: u64,
    pub received: u64,
    /// Datagrams that were waiting when the run began (not the run's).
    pub before_run: u64,
    /// Rejected: not from the target's address.
    pub wrong_source: u64,
    /// Rejected: not the measurement's size.
    pub wrong_length: u64,
    /// Rejected: a field that is not of its kind, or an echo of a command
    /// never sent.
    pub garbage: u64,
    /// Rejected: the same measurement again.
    pub duplicate: u64,
    /// Rejected: a measurement answering a command older than the newest
    /// answered (late, or repeated from the past).
    pub out_of_order: u64,
    /// Measurements the target sent that never came (or came too late to
    /// be taken): gaps in its clock between those taken, in its ticks.
    pub missing: u64,
    /// Free-running: steps without a new measurement (the last one held).
    pub held: u64,
    /// Free-running: steps whose newest measurement answers a command more
    /// than `late_steps` older than the one just sent.
    pub late: u64,
}

impl Counts {
    /// Each count with its name.
    pub fn named(&self) -> Vec<(&'static str, u64)> {
        vec![
            ("sent", self.sent),
            ("received", self.received),
            ("before_run", self.before_run),
            ("wrong_source", self.wrong_source),
            ("wrong_length", self.wrong_length),
            ("garbage", self.garbage),
            ("duplicate", self.duplicate),
            ("out_of_order", self.out_of_order),
            ("missing", self.missing),
            ("held", self.held),
            ("late", self.late),
        ]
    }
}

/// Round trips [µs]: a histogram of 1 µs bins up to 20 ms, so its
/// quantiles cost the same whatever the run's length.
#[derive(Debug, Clone)]
struct RoundTrips {
    bins: Vec<u64>,
    count: u64,
}

impl RoundTrips {
    const BINS: usize = 20_000;

    fn new() -> Self {
        Self {
            bins: vec![0; Self::BINS + 1],
            count: 0,
        }
    }

    fn record(&mut self, d: Duration) {
        let us = (d.as_micros() as usize).min(Self::BINS);
        self.bins[us] += 1;
        self.count += 1;
    }

    /// The `q` quantile [µs]; 20 000 stands for 20 ms or more.
    fn quantile(&self, q: f64) -> u64 {
        let want = ((self.count as f64 * q).ceil() as u64).max(1);
        let mut seen = 0;
        for (us, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= want {
                return us as u64;
            }
        }
        Self::BINS as u64
    }
}

/// What one datagram was.
enum Got {
    Nothing,
    Rejected,
    Valid,
}

/// The UDP backend.
pub struct UdpTarget {
    socket: UdpSocket,
    target: SocketAddr,
    layouts: Layouts,
    answering: Answering,
    dt: f64,
    timeout: Duration,
    late_steps: u64,
    /// The next command's sequence number (from 1: a target that has had
    /// no command yet echoes 0) and step.
    seq: u64,
    step: u64,
    /// The newest valid measurement and when it came.
    newest: Option<Measurement>,
    heard: Option<Instant>,
    /// When the first and the last command went out.
    first_sent: Option<Instant>,
    sent_at: Option<Instant>,
    /// When this host last resumed from a stall of its own (a gap between
    /// two commands beyond half the timeout: the process stopped or
    /// starved). The target's silence is counted from there at the
    /// earliest: it cannot answer commands this host did not send, so a
    /// stall here is not the target's silence. The target still has the
    /// whole timeout after the resume to answer.
    resumed: Option<Instant>,
    /// Returning to zero after a stop: trials at the loop's rate, a silent
    /// target no longer a fault.
    safe: bool,
    /// In the safe state, the target stopped answering: do not wait for it.
    deaf: bool,
    /// The run stopped on the target's silence: how long it had been
    /// silent when the safe state began [ms].
    silent_before_safe_ms: Option<u64>,
    silence_fault: bool,
    /// When the recent commands went out, by sequence number modulo its
    /// length, for the round trip of the measurement that answers each.
    sent_times: Vec<(u64, Instant)>,
    round_trips: RoundTrips,
    /// Whether the socket is in non-blocking mode now.
    nonblocking: bool,
    counts: Counts,
    buf: Vec<u8>,
}

/// A `host:port` of the `[target]` table.
pub fn address(field: &str, a: &str) -> Result<SocketAddr, String> {
    a.to_socket_addrs()
        .ok()
        .and_then(|mut it| it.next())
        .ok_or_else(|| format!("{field}: {a:?} is not a host:port"))
}

impl UdpTarget {
    /// Binds `target.listen` and faces `target.address`. `dt` is the
    /// loop's step [s]; a measurement answering a command more than
    /// `late_steps` behind the newest counts late.
    pub fn new(
        section: &TargetSection,
        answering: Answering,
        dt: f64,
        late_steps: u64,
    ) -> Result<Self, String> {
        let layouts = Layouts::new(section).map_err(|e| e.to_string())?;
        let target = address("target.address", &section.address)?;
        let listen = address("target.listen", &section.listen)?;
        let socket = UdpSocket::bind(listen)
            .map_err(|e| format!("target.listen: cannot bind {listen}: {e}"))?;
        Ok(Self {
            socket,
            target,
            layouts,
            answering,
            dt,
            timeout: Duration::from_secs_f64(section.timeout_ms * 1e-3),
            late_steps,
            seq: 1,
            step: 0,
            newest: None,
            heard: None,
            first_sent: None,
            sent_at: None,
            resumed: None,
            safe: false,
            deaf: false,
            silent_before_safe_ms: None,
            silence_fault: false,
            sent_times: vec![(0, Instant::now()); 1024],
            round_trips: RoundTrips::new(),
            nonblocking: false,
            counts: Counts::default(),
            buf: vec![0; 65_536],
        })
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// The address it receives the measurements at.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// In the safe state, waits for the next step of the loop's rate: the
    /// return to zero goes out as the run did, not in a burst.
    fn pace(&self) {
        if self.safe
            && let Some(at) = self.sent_at
        {
            let due = at + Duration::from_secs_f64(self.dt);
            thread::sleep(due.saturating_duration_since(Instant::now()));
        }
    }

    fn send(&mut self, c: &Command) -> Result<(), PlantFault> {
        let bytes = self.layouts.command.encode(c);
        self.socket.send_to(&bytes, self.target).map_err(|e| {
            PlantFault::Backend(format!("sending to the target {}: {e}", self.target))
        })?;
        let now = Instant::now();
        if self.sent_at.is_some_and(|at| now - at > self.timeout / 2) {
            self.resumed = Some(now);
        }
        self.counts.sent += 1;
        self.first_sent.get_or_insert(now);
        self.sent_at = Some(now);
        let slot = (c.seq % self.sent_times.len() as u64) as usize;
        self.sent_times[slot] = (c.seq, now);
        Ok(())
    }

    /// Takes one datagram from the socket, waiting up to `wait` (`None`:
    /// not at all).
    fn receive(&mut self, wait: Option<Duration>) -> Result<Got, PlantFault> {
        // One system call less a datagram: the socket's mode changes only
        // between waiting and not.
        let mode = match (wait, self.nonblocking) {
            (None, true) => Ok(()),
            (None, false) => self.socket.set_nonblocking(true),
            (Some(w), nb) => {
                let block = if nb {
                    self.socket.set_nonblocking(false)
                } else {
                    Ok(())
                };
                block.and_then(|()| {
                    self.socket
                        .set_read_timeout(Some(w.max(Duration::from_micros(10))))
                })
            }
        };
        mode.map_err(|e| PlantFault::Backend(format!("the target's socket: {e}")))?;
        self.nonblocking = wait.is_none();
        match self.socket.recv_from(&mut self.buf) {
            Ok((n, from)) => self.accept(n, from),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                Ok(Got::Nothing)
            }
            Err(e) => Err(PlantFault::Backend(format!(
                "receiving from the target: {e}"
            ))),
        }
    }

    /// Checks one datagram of `n` bytes from `from` and, when it is a new
    /// measurement of a command sent, takes it as the newest.
    fn accept(&mut self, n: usize, from: SocketAddr) -> Result<Got, PlantFault> {
        if from != self.target {
            self.counts.wrong_source += 1;
            return Ok(Got::Rejected);
        }
        let last_sent = self.seq - 1;
        let m = match self.layouts.measurement.decode(&self.buf[..n], last_sent) {
            Ok(m) => m,
            Err(DecodeError::Length { .. }) => {
                self.counts.wrong_length += 1;
                return Ok(Got::Rejected);
            }
            Err(DecodeError::Field(_)) => {
                self.counts.garbage += 1;
                return Ok(Got::Rejected);
            }
        };
        if m.seq > last_sent {
            self.counts.garbage += 1;
            return Ok(Got::Rejected);
        }
        let newest_seq = self.newest.map_or(1, |p| p.seq);
        if m.seq < newest_seq {
            self.counts.out_of_order += 1;
            return Ok(Got::Rejected);
        }
        if let Some(p) = self.newest {
            // Returning to zero, a restarted target is followed: its new
            // clock is the one that counts.
            if m.target_time_s < p.target_time_s && !self.safe {
                return Err(PlantFault::Backend(format!(
                    "the target restarted: its clock went back from {:.4} s to {:.4} s",
                    p.target_time_s, m.target_time_s
                )));
            }
            if m.target_time_s == p.target_time_s {
                self.counts.duplicate += 1;
                return Ok(Got::Rejected);
            }
        }
        self.counts.received += 1;
        if let Some(p) = self.newest {
            let ticks = ((m.target_time_s - p.target_time_s) / self.dt).round();
            if ticks > 1.0 {
                self.counts.missing += ticks as u64 - 1;
            }
        }
        let now = Instant::now();
        // The round trip of the first answer to a command: send to receipt.
        let (sent_seq, sent_at) = self.sent_times[(m.seq % self.sent_times.len() as u64) as usize];
        if sent_seq == m.seq && self.newest.is_none_or(|p| p.seq < m.seq) {
            self.round_trips.record(now - sent_at);
        }
        self.newest = Some(m);
        self.heard = Some(now);
        if m.status.has(Status::TRIPPED) && !self.safe {
            return Err(PlantFault::Backend(format!(
                "the target's interlock tripped (status {:#b}) at its time {:.4} s",
                m.status.0, m.target_time_s
            )));
        }
        Ok(Got::Valid)
    }

    /// How long the target has been silent: since its last valid
    /// measurement, or since the first command when none came, and at the
    /// earliest since this host resumed from a stall of its own.
    fn silent_for(&self) -> Duration {
        self.heard
            .or(self.first_sent)
            .max(self.resumed)
            .map_or(Duration::ZERO, |t| t.elapsed())
    }

    fn silent(&mut self) -> PlantFault {
        self.silence_fault = true;
        PlantFault::Backend(format!(
            "the target {} is silent: no valid measurement for {:.0} ms (target.timeout_ms = {:.0})",
            self.target,
            self.silent_for().as_secs_f64() * 1e3,
            self.timeout.as_secs_f64() * 1e3
        ))
    }

    fn measurement(&self) -> PlantMeasurement {
        self.newest
            .map_or_else(PlantMeasurement::default, |m| PlantMeasurement {
                fd: m.force_n,
                xm: m.displacement_m,
            })
    }
}

impl PlantBackend for UdpTarget {
    fn set_trial(&mut self, trial: Trial) -> Result<(), PlantFault> {
        if self.counts.sent == 0 {
            // What the target sent before the run began is not the run's.
            self.nonblocking = true;
            while let Ok((_, _)) = self
                .socket
                .set_nonblocking(true)
                .and_then(|()| self.socket.recv_from(&mut self.buf))
            {
                self.counts.before_run += 1;
            }
        }
        self.pace();
        let c = Command {
            seq: self.seq,
            step: self.step,
            time_s: self.step as f64 * self.dt,
            displacement_m: trial.actuator.x,
            velocity_m_s: trial.actuator.v,
            damper_command: trial.damper_command,
            enable: true,
        };
        self.send(&c)?;
        self.seq += 1;
        self.step += 1;
        Ok(())
    }

    fn daq_response(&mut self) -> Result<PlantMeasurement, PlantFault> {
        let want = self.seq - 1;
        match self.answering {
            Answering::Stepped if !self.deaf => {
                let deadline = Instant::now() + self.timeout;
                while self.newest.is_none_or(|m| m.seq < want) {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        if self.safe {
                            self.deaf = true;
                            break;
                        }
                        self.silence_fault = true;
                        return Err(PlantFault::Backend(format!(
                            "the target {} did not answer command {want} within {:.0} ms (target.timeout_ms)",
                            self.target,
                            self.timeout.as_secs_f64() * 1e3
                        )));
                    }
                    self.receive(Some(left))?;
                }
            }
            _ => {
                let before = self.newest.map(|m| m.seq);
                let mut fresh = false;
                loop {
                    match self.receive(None)? {
                        Got::Nothing => break,
                        Got::Valid => fresh = true,
                        Got::Rejected => {}
                    }
                }
                if !fresh {
                    self.counts.held += 1;
                    if !self.safe && self.silent_for() > self.timeout {
                        return Err(self.silent());
                    }
                }
                if let Some(m) = self.newest
                    && m.seq + self.late_steps < want
                    && before.is_some()
                {
                    self.counts.late += 1;
                }
            }
        }
        Ok(self.measurement())
    }

    fn begin_safe_state(&mut self) {
        self.safe = true;
        if self.silence_fault {
            self.silent_before_safe_ms = Some(self.silent_for().as_millis() as u64);
        }
    }

    /// The last command: servo disabled, the damper off, at zero.
    fn safe_state(&mut self) -> Result<(), PlantFault> {
        self.safe = true;
        self.pace();
        let c = Command {
            seq: self.seq,
            step: self.step,
            time_s: self.step as f64 * self.dt,
            enable: false,
            ..Command::default()
        };
        self.send(&c)?;
        self.seq += 1;
        Ok(())
    }

    fn describe(&self) -> String {
        format!("udp to the target at {}", self.target)
    }

    fn counts(&self) -> Vec<(&'static str, u64)> {
        let mut c = self.counts.named();
        if self.round_trips.count > 0 {
            c.push(("round_trip_p50_us", self.round_trips.quantile(0.5)));
            c.push(("round_trip_p99_us", self.round_trips.quantile(0.99)));
        }
        if let Some(ms) = self.silent_before_safe_ms {
            c.push(("silent_before_safe_state_ms", ms));
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use rths_models::damper::Kinematics;

    use super::*;

    /// A backend facing a fake target socket on loopback.
    fn pair(answering: Answering) -> (UdpTarget, UdpSocket, Layouts) {
        let fake = UdpSocket::bind("127.0.0.1:0").unwrap();
        let section = crate::layout::test_section(
            fake.local_addr().unwrap().to_string(),
            "127.0.0.1:0".into(),
        );
        let layouts = Layouts::new(&section).unwrap();
        let udp = UdpTarget::new(&section, answering, 2e-4, 2).unwrap();
        fake.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        (udp, fake, layouts)
    }

    fn trial(x: f64) -> Trial {
        Trial {
            actuator: Kinematics { x, v: 0.0 },
            damper_command: 1.0,
        }
    }

    /// The fake target reads one command and returns it with its sender.
    fn command(fake: &UdpSocket, l: &Layouts) -> (Command, SocketAddr) {
        let mut b = [0u8; 256];
        let (n, from) = fake.recv_from(&mut b).unwrap();
        (l.command.decode(&b[..n], 0).unwrap(), from)
    }

    fn answer(seq: u64, time: f64, fd: f64) -> Measurement {
        Measurement {
            seq,
            target_time_s: time,
            displacement_m: 1e-3,
            force_n: fd,
            status: Status(Status::ENABLED),
        }
    }

    #[test]
    fn stepped_it_takes_the_answer_to_its_command_and_rejects_the_rest() {
        let (mut udp, fake, l) = pair(Answering::Stepped);
        udp.set_trial(trial(2e-3)).unwrap();
        let (c, plant) = command(&fake, &l);
        assert_eq!(
            (c.seq, c.step, c.displacement_m, c.enable),
            (1, 0, 2e-3, true)
        );
        // Before the answer: one from another address, one short, one with
        // a NaN force, and one echoing a command never sent.
        let rogue = UdpSocket::bind("127.0.0.1:0").unwrap();
        rogue
            .send_to(&l.measurement.encode(&answer(1, 0.0, 5.0)), plant)
            .unwrap();
        let good = l.measurement.encode(&answer(1, 0.0, 10.0));
        fake.send_to(&good[..39], plant).unwrap();
        fake.send_to(&l.measurement.encode(&answer(1, 0.0, f64::NAN)), plant)
            .unwrap();
        fake.send_to(&l.measurement.encode(&answer(9, 0.0, 7.0)), plant)
            .unwrap();
        fake.send_to(&good, plant).unwrap();
        let m = udp.daq_response().unwrap();
        assert_eq!((m.fd, m.xm), (10.0, 1e-3));
        let k = udp.counts();
        assert_eq!(
            (
                k.sent,
                k.received,
                k.wrong_source,
                k.wrong_length,
                k.garbage
            ),
            (1, 1, 1, 1, 2)
        );
        // The next: a repeat of the first answer (from the past) is
        // refused, the answer to command 2 taken.
        udp.set_trial(trial(3e-3)).unwrap();
        let (c, _) = command(&fake, &l);
        assert_eq!(c.seq, 2);
        fake.send_to(&good, plant).unwrap();
        fake.send_to(&l.measurement.encode(&answer(2, 2e-4, 20.0)), plant)
            .unwrap();
        assert_eq!(udp.daq_response().unwrap().fd, 20.0);
        assert_eq!(udp.counts().duplicate + udp.counts().out_of_order, 1);
        // Silence: no answer within the timeout is a fault.
        udp.set_trial(trial(4e-3)).unwrap();
        let e = udp.daq_response().unwrap_err().to_string();
        assert!(e.contains("did not answer command 3 within 50 ms"), "{e}");
    }

    /// The rths-side limits are checked before anything is sent.
    #[test]
    fn a_command_beyond_the_limits_never_reaches_the_target() {
        use rths_models::plant::{Interlocked, Limits};
        let (udp, fake, _) = pair(Answering::Stepped);
        let limits = Limits {
            stroke_m: 0.01,
            velocity_m_s: 0.1,
            force: 1000.0,
            return_speed_m_s: 0.005,
        };
        let mut plant = Interlocked::new(udp, Some(limits), 2e-4).unwrap();
        let e = plant.step(trial(0.02)).unwrap_err().to_string();
        assert!(e.contains("limits.stroke_m"), "{e}");
        fake.set_nonblocking(true).unwrap();
        let mut b = [0u8; 256];
        assert!(fake.recv_from(&mut b).is_err(), "a command went out");
        assert_eq!(plant.backend().counts().sent, 0);
    }

    #[test]
    fn round_trip_quantiles_of_a_known_spread() {
        let mut r = RoundTrips::new();
        for us in 1..=100u64 {
            r.record(Duration::from_micros(us));
        }
        assert_eq!((r.quantile(0.5), r.quantile(0.99)), (50, 99));
        r.record(Duration::from_secs(1));
        assert_eq!(r.quantile(1.0), 20_000);
    }

    #[test]
    fn a_restarted_or_tripped_target_is_a_fault() {
        let (mut udp, fake, l) = pair(Answering::Stepped);
        udp.set_trial(trial(0.0)).unwrap();
        let (_, plant) = command(&fake, &l);
        fake.send_to(&l.measurement.encode(&answer(1, 5.0, 0.0)), plant)
            .unwrap();
        udp.daq_response().unwrap();
        // Its clock back from 5 s to 0.001 s while it answers command 2.
        udp.set_trial(trial(0.0)).unwrap();
        command(&fake, &l);
        fake.send_to(&l.measurement.encode(&answer(2, 1e-3, 0.0)), plant)
            .unwrap();
        let e = udp.daq_response().unwrap_err().to_string();
        assert!(
            e.starts_with("the target restarted: its clock went back from 5.0000 s"),
            "{e}"
        );

        let (mut udp, fake, l) = pair(Answering::Stepped);
        udp.set_trial(trial(0.0)).unwrap();
        let (_, plant) = command(&fake, &l);
        let mut m = answer(1, 0.0, 0.0);
        m.status = Status(Status::TRIPPED);
        fake.send_to(&l.measurement.encode(&m), plant).unwrap();
        let e = udp.daq_response().unwrap_err().to_string();
        assert!(e.starts_with("the target's interlock tripped"), "{e}");
    }

    #[test]
    fn a_stall_of_this_host_is_not_the_targets_silence() {
        // Free-running: answered, then this process stalls past the
        // timeout (no command sent). On resume the target gets the whole
        // timeout again before its silence is a fault.
        let (mut udp, fake, l) = pair(Answering::FreeRunning);
        udp.set_trial(trial(0.0)).unwrap();
        let (_, plant) = command(&fake, &l);
        fake.send_to(&l.measurement.encode(&answer(1, 0.0, 1.0)), plant)
            .unwrap();
        std::thread::sleep(Duration::from_millis(5));
        assert_eq!(udp.daq_response().unwrap().fd, 1.0);
        std::thread::sleep(Duration::from_millis(80));
        udp.set_trial(trial(0.0)).unwrap();
        assert_eq!(udp.daq_response().unwrap().fd, 1.0, "held, not a fault");
        // Still silent a timeout after the resume: a fault.
        std::thread::sleep(Duration::from_millis(60));
        let e = udp.daq_response().unwrap_err().to_string();
        assert!(e.contains("is silent"), "{e}");
    }

    #[test]
    fn free_running_it_holds_the_newest_and_a_silent_target_is_a_fault_until_the_safe_state() {
        let (mut udp, fake, l) = pair(Answering::FreeRunning);
        udp.set_trial(trial(0.0)).unwrap();
        let (_, plant) = command(&fake, &l);
        // Nothing yet: at rest, held.
        assert_eq!(udp.daq_response().unwrap().fd, 0.0);
        for (i, fd) in [1.0, 2.0, 3.0].into_iter().enumerate() {
            fake.send_to(
                &l.measurement.encode(&answer(1, i as f64 * 2e-4, fd)),
                plant,
            )
            .unwrap();
        }
        udp.set_trial(trial(0.0)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
        assert_eq!(udp.daq_response().unwrap().fd, 3.0);
        assert_eq!(udp.counts().held, 1);
        // Then silence: held until the timeout, then a fault.
        assert_eq!(udp.daq_response().unwrap().fd, 3.0);
        std::thread::sleep(Duration::from_millis(60));
        let e = udp.daq_response().unwrap_err().to_string();
        assert!(e.contains("is silent"), "{e}");
        // In the safe state the return is sent to a silent target anyway,
        // at the loop's rate, and the last command disables it.
        udp.begin_safe_state();
        let t = Instant::now();
        for x in [3e-3, 2e-3, 1e-3] {
            udp.set_trial(trial(x)).unwrap();
            udp.daq_response().unwrap();
        }
        udp.safe_state().unwrap();
        assert!(
            t.elapsed() >= Duration::from_micros(600),
            "{:?}",
            t.elapsed()
        );
        // The second step's command, the three of the return, the last.
        let sent: Vec<Command> = (0..5).map(|_| command(&fake, &l).0).collect();
        assert!(sent[..4].iter().all(|c| c.enable));
        assert_eq!(sent[3].displacement_m, 1e-3);
        assert!(!sent[4].enable);
    }
}
