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
            ("held", self.held),
            ("late", self.late),
        ]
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
    /// Returning to zero after a stop: trials at the loop's rate, a silent
    /// target no longer a fault.
    safe: bool,
    /// In the safe state, the target stopped answering: do not wait for it.
    deaf: bool,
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
            safe: false,
            deaf: false,
            counts: Counts::default(),
            buf: vec![0; 65_536],
        })
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }

    fn send(&mut self, c: &Command) -> Result<(), PlantFault> {
        let bytes = self.layouts.command.encode(c);
        self.socket.send_to(&bytes, self.target).map_err(|e| {
            PlantFault::Backend(format!("sending to the target {}: {e}", self.target))
        })?;
        let now = Instant::now();
        self.counts.sent += 1;
        self.first_sent.get_or_insert(now);
        self.sent_at = Some(now);
        Ok(())
    }

    /// Takes one datagram from the socket, waiting up to `wait` (`None`:
    /// not at all).
    fn receive(&mut self, wait: Option<Duration>) -> Result<Got, PlantFault> {
        let mode = match wait {
            None => self.socket.set_nonblocking(true),
            Some(w) => self.socket.set_nonblocking(false).and_then(|()| {
                self.socket
                    .set_read_timeout(Some(w.max(Duration::from_micros(10))))
            }),
        };
        mode.map_err(|e| PlantFault::Backend(format!("the target's socket: {e}")))?;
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
            if m.target_time_s < p.target_time_s {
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
        self.newest = Some(m);
        self.heard = Some(Instant::now());
        if m.status.has(Status::TRIPPED) && !self.safe {
            return Err(PlantFault::Backend(format!(
                "the target's interlock tripped (status {:#b}) at its time {:.4} s",
                m.status.0, m.target_time_s
            )));
        }
        Ok(Got::Valid)
    }

    /// How long the target has been silent: since its last valid
    /// measurement, or since the first command when none came.
    fn silent_for(&self) -> Duration {
        self.heard
            .or(self.first_sent)
            .map_or(Duration::ZERO, |t| t.elapsed())
    }

    fn silent(&self) -> PlantFault {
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
            while let Ok((_, _)) = self
                .socket
                .set_nonblocking(true)
                .and_then(|()| self.socket.recv_from(&mut self.buf))
            {
                self.counts.before_run += 1;
            }
        }
        if self.safe
            && let Some(at) = self.sent_at
        {
            // The ramp to zero at the loop's rate, as the run was.
            let due = at + Duration::from_secs_f64(self.dt);
            thread::sleep(due.saturating_duration_since(Instant::now()));
        }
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
    }

    /// The last command: servo disabled, the damper off, at zero.
    fn safe_state(&mut self) -> Result<(), PlantFault> {
        self.safe = true;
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
        self.counts.named()
    }
}
