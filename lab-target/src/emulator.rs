//! An emulator of a lab's real-time target (`rths target`), so a lab can
//! try the coupling before any oil flows. It plays the part the Speedgoat
//! or dSPACE machine plays in the lab: it closes the actuator's loop on the
//! commands it receives (the model file's actuator, its perturbation, the
//! MR damper and the sensors' noise), samples at its own clock and answers
//! over the same datagrams.
//!
//! - **Free-running** (realtime runs): every tick of its own wall clock at
//!   the model's rate it applies the newest command and sends one
//!   measurement, answering that command.
//! - **Stepped** (`--stepped`, lockstep runs): it answers each command with
//!   that step's measurement.
//! - **Interlocks of its own**: stroke and force (the model's `[limits]`)
//!   latch a trip; commands silent for `watchdog_ms`, or a command that
//!   disables it, make it hold and return to zero at the limits' return
//!   speed, as a real controller's watchdog does.
//! - **Faults** ([`Faults`]) to try the plant's side against: datagrams
//!   dropped or delayed, a freeze, garbage, wrong lengths, stale repeats, a
//!   restart mid-run.
//!
//! It writes every command it receives to its record and counts what it
//! did ([`Report`]).

use std::{
    collections::VecDeque,
    io::{ErrorKind, Write},
    net::{SocketAddr, UdpSocket},
    thread,
    time::{Duration, Instant},
};

use rand_core::{Rng, SeedableRng};
use rths_models::{
    damper::Kinematics,
    plant::{Limits, SimPlant, Trial},
};

use crate::{
    client::address,
    layout::{Command, DecodeError, Layouts, Measurement, Status, TargetSection},
};

/// The faults to inject.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// The fraction of measurements not sent, in [0, 1).
    pub drop: f64,
    /// Every measurement sent this much later [ms].
    pub delay_ms: f64,
    /// At this many seconds into the run, for this many: no command read,
    /// no measurement sent, no step taken.
    pub freeze: Option<(f64, f64)>,
    /// Every this many measurements, one more datagram of random bytes of
    /// the right length (0: never).
    pub garbage_every: u64,
    /// Every this many measurements, one more datagram one byte short.
    pub wrong_length_every: u64,
    /// Every this many measurements, the one of ten before sent again.
    pub stale_every: u64,
    /// At this many seconds into the run the target restarts: its clock,
    /// its specimen and its commands start afresh.
    pub restart_at: Option<f64>,
    /// Seed of the drops and of the garbage.
    pub seed: u64,
}

impl Faults {
    /// Checks the ranges; the message names the option.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.drop.is_finite() && (0.0..1.0).contains(&self.drop)) {
            return Err(format!("--drop: a fraction in [0, 1), got {}", self.drop));
        }
        if !(self.delay_ms.is_finite() && self.delay_ms >= 0.0) {
            return Err(format!("--delay-ms: must be ≥ 0, got {}", self.delay_ms));
        }
        if let Some((at, length)) = self.freeze
            && !(at.is_finite() && at >= 0.0 && length.is_finite() && length > 0.0)
        {
            return Err(format!(
                "--freeze-at/--freeze-for: a time ≥ 0 and a length > 0 in s, got {at}, {length}"
            ));
        }
        if let Some(at) = self.restart_at
            && !(at.is_finite() && at >= 0.0)
        {
            return Err(format!("--restart-at: a time ≥ 0 in s, got {at}"));
        }
        Ok(())
    }
}

/// How the emulator runs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Options {
    /// Answer each command with its step's measurement (lockstep runs).
    pub stepped: bool,
    /// Exit once a run is over (the target disabled, or its watchdog fired
    /// and the actuator is back at zero).
    pub once: bool,
    /// Exit after this long [s].
    pub duration_s: Option<f64>,
    pub faults: Faults,
}

/// What the emulator did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Report {
    pub runs: u64,
    pub commands: u64,
    pub wrong_source: u64,
    pub wrong_length: u64,
    pub garbage: u64,
    pub measurements: u64,
    pub dropped: u64,
    pub delayed: u64,
    pub garbage_sent: u64,
    pub wrong_length_sent: u64,
    pub stale_sent: u64,
    pub watchdogs: u64,
    pub trips: u64,
    pub restarts: u64,
    pub freezes: u64,
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rths target: {} run(s); commands received {} (rejected: {} from another address, {} of the wrong length, {} garbage); \
             measurements sent {} (dropped {}, delayed {}); faults sent: {} garbage, {} of the wrong length, {} stale; \
             watchdog {} time(s), interlock {} time(s), frozen {} time(s), restarted {} time(s)",
            self.runs,
            self.commands,
            self.wrong_source,
            self.wrong_length,
            self.garbage,
            self.measurements,
            self.dropped,
            self.delayed,
            self.garbage_sent,
            self.wrong_length_sent,
            self.stale_sent,
            self.watchdogs,
            self.trips,
            self.freezes,
            self.restarts
        )
    }
}

/// What drives the actuator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// No command yet: at rest.
    Idle,
    /// Following the commands.
    Running,
    /// Commanded off, or silent for the watchdog: holding, then back to zero.
    Holding,
    /// Its own interlock tripped: latched until a new run.
    Tripped,
}

/// The emulator between two ticks.
struct Target<'a> {
    socket: UdpSocket,
    plant_addr: SocketAddr,
    layouts: Layouts,
    has_velocity: bool,
    make_plant: &'a dyn Fn() -> SimPlant,
    specimen: SimPlant,
    dt: f64,
    limits: Option<Limits>,
    watchdog: Duration,
    faults: Faults,
    rng: rand_pcg::Pcg64Mcg,
    state: State,
    /// The newest command and when it came.
    newest: Option<Command>,
    heard: Option<Instant>,
    /// Ticks since the target (re)started: its clock.
    tick: u64,
    /// Where the actuator is asked to be [m], and the damper command.
    x: f64,
    damper: f64,
    /// The last measurements sent, newest last.
    history: VecDeque<Vec<u8>>,
    delayed: VecDeque<(Instant, Vec<u8>)>,
    /// When the current run began (its first command).
    run_began: Option<Instant>,
    frozen: bool,
    restarted: bool,
    report: Report,
    started: Instant,
    buf: Vec<u8>,
}

impl Target<'_> {
    fn status(&self) -> Status {
        let mut s = 0;
        if self.state == State::Running {
            s |= Status::ENABLED;
        }
        if self.state == State::Tripped {
            s |= Status::TRIPPED;
        }
        if self.state == State::Holding && self.newest.is_some_and(|c| c.enable) {
            s |= Status::WATCHDOG;
        }
        Status(s)
    }

    /// A new run: the specimen at rest, the clock kept.
    fn begin_run(&mut self) {
        self.specimen = (self.make_plant)();
        self.state = State::Idle;
        self.newest = None;
        self.x = 0.0;
        self.damper = 0.0;
        self.run_began = Some(Instant::now());
        self.frozen = false;
        self.restarted = false;
        self.report.runs += 1;
    }

    /// Reads one datagram, waiting up to `wait` (`None`: not at all);
    /// returns a valid command.
    fn receive(&mut self, wait: Option<Duration>, record: &mut dyn Write) -> Option<Command> {
        let mode = match wait {
            None => self.socket.set_nonblocking(true),
            Some(w) => self
                .socket
                .set_nonblocking(false)
                .and_then(|()| self.socket.set_read_timeout(Some(w))),
        };
        mode.ok()?;
        let (n, from) = match self.socket.recv_from(&mut self.buf) {
            Ok(r) => r,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                return None;
            }
            Err(_) => return None,
        };
        if from != self.plant_addr {
            self.report.wrong_source += 1;
            return None;
        }
        let near = self.newest.map_or(0, |c| c.seq);
        let c = match self.layouts.command.decode(&self.buf[..n], near) {
            Ok(c) => c,
            Err(DecodeError::Length { .. }) => {
                self.report.wrong_length += 1;
                return None;
            }
            Err(DecodeError::Field(_)) => {
                self.report.garbage += 1;
                return None;
            }
        };
        self.report.commands += 1;
        let _ = writeln!(
            record,
            "{:.6},command,{},{},{},{},{},{},{},{}",
            self.started.elapsed().as_secs_f64(),
            c.seq,
            c.step,
            c.time_s,
            c.displacement_m,
            c.velocity_m_s,
            c.damper_command,
            u8::from(c.enable),
            self.x
        );
        if c.step == 0 {
            self.begin_run();
        }
        if self.newest.is_none_or(|n| c.seq > n.seq) {
            self.newest = Some(c);
            self.heard = Some(Instant::now());
        }
        Some(c)
    }

    /// A row of the record for what the target did by itself: `watchdog`
    /// (commands stopped: holding) or `zero` (back at zero after a hold).
    fn event(&self, record: &mut dyn Write, event: &str) {
        let _ = writeln!(
            record,
            "{:.6},{event},,,,,,,,{}",
            self.started.elapsed().as_secs_f64(),
            self.x
        );
    }

    /// One step of the specimen under the newest command, through the
    /// target's own interlocks; the measurement to send.
    fn step(&mut self, record: &mut dyn Write) -> Measurement {
        let silent = self.heard.is_some_and(|t| t.elapsed() > self.watchdog);
        let prev = self.x;
        match (self.state, self.newest) {
            (State::Tripped, _) | (_, None) => {}
            (_, Some(c)) if !c.enable => self.state = State::Holding,
            (State::Running, Some(_)) if silent => {
                self.state = State::Holding;
                self.report.watchdogs += 1;
                self.event(record, "watchdog");
                if self.x == 0.0 {
                    self.event(record, "zero");
                }
            }
            (State::Holding, _) => {}
            (_, Some(c)) => {
                self.state = State::Running;
                self.x = c.displacement_m;
                self.damper = c.damper_command;
            }
        }
        let mut v = if self.has_velocity && self.state == State::Running {
            self.newest.map_or(0.0, |c| c.velocity_m_s)
        } else {
            (self.x - prev) / self.dt
        };
        if matches!(self.state, State::Holding | State::Tripped) {
            // Back to zero at the return speed, the damper off.
            let speed = self.limits.map_or(0.005, |l| l.return_speed_m_s);
            let next = self.x - (speed * self.dt).min(self.x.abs()) * self.x.signum();
            v = (next - self.x) / self.dt;
            self.x = next;
            self.damper = 0.0;
            if next == 0.0 && prev != 0.0 {
                self.event(record, "zero");
            }
        }
        if let Some(l) = self.limits
            && self.state == State::Running
            && self.x.abs() > l.stroke_m
        {
            self.trip();
            self.x = prev;
            v = 0.0;
        }
        let m = self.specimen.measure(Trial {
            actuator: Kinematics { x: self.x, v },
            damper_command: self.damper,
        });
        if let Some(l) = self.limits
            && self.state == State::Running
            && m.fd.abs() > l.force
        {
            self.trip();
        }
        let answer = Measurement {
            seq: self.newest.map_or(0, |c| c.seq),
            target_time_s: self.tick as f64 * self.dt,
            displacement_m: m.xm,
            force_n: m.fd,
            status: self.status(),
        };
        self.tick += 1;
        answer
    }

    fn trip(&mut self) {
        self.state = State::Tripped;
        self.report.trips += 1;
    }

    fn send_raw(&mut self, bytes: &[u8]) {
        let _ = self.socket.send_to(bytes, self.plant_addr);
    }

    /// Sends a measurement, with the faults that go with it.
    fn send(&mut self, m: &Measurement) {
        let bytes = self.layouts.measurement.encode(m);
        let n = self.report.measurements + 1;
        let every = |k: u64| k > 0 && n.is_multiple_of(k);
        if every(self.faults.garbage_every) {
            let junk: Vec<u8> = (0..bytes.len())
                .map(|_| self.rng.next_u64() as u8)
                .collect();
            self.send_raw(&junk);
            self.report.garbage_sent += 1;
        }
        if every(self.faults.wrong_length_every) {
            self.send_raw(&bytes[..bytes.len() - 1]);
            self.report.wrong_length_sent += 1;
        }
        if every(self.faults.stale_every)
            && self.history.len() >= 10
            && let Some(old) = self.history.front().cloned()
        {
            self.send_raw(&old);
            self.report.stale_sent += 1;
        }
        self.history.push_back(bytes.clone());
        if self.history.len() > 10 {
            self.history.pop_front();
        }
        self.report.measurements += 1;
        if self.faults.drop > 0.0
            && (self.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 <= self.faults.drop
        {
            self.report.dropped += 1;
            return;
        }
        if self.faults.delay_ms > 0.0 {
            let due = Instant::now() + Duration::from_secs_f64(self.faults.delay_ms * 1e-3);
            self.delayed.push_back((due, bytes));
            self.report.delayed += 1;
        } else {
            self.send_raw(&bytes);
        }
    }

    fn send_delayed(&mut self) {
        while let Some((due, _)) = self.delayed.front()
            && *due <= Instant::now()
        {
            if let Some((_, b)) = self.delayed.pop_front() {
                self.send_raw(&b);
            }
        }
    }

    /// Seconds into the current run.
    fn run_time(&self) -> f64 {
        self.run_began.map_or(0.0, |t| t.elapsed().as_secs_f64())
    }

    /// The freeze and the restart, when their time has come; returns how
    /// long the target stood frozen.
    fn scheduled_faults(&mut self) -> Duration {
        let mut stood = Duration::ZERO;
        if let Some((at, length)) = self.faults.freeze
            && !self.frozen
            && self.run_began.is_some()
            && self.run_time() >= at
        {
            self.frozen = true;
            self.report.freezes += 1;
            stood = Duration::from_secs_f64(length);
            thread::sleep(stood);
        }
        if let Some(at) = self.faults.restart_at
            && !self.restarted
            && self.run_began.is_some()
            && self.run_time() >= at
        {
            self.restarted = true;
            self.report.restarts += 1;
            self.specimen = (self.make_plant)();
            self.tick = 0;
            self.newest = None;
            self.state = State::Idle;
            self.x = 0.0;
            self.damper = 0.0;
        }
        stood
    }

    /// A run is over: the target was commanded off, or its watchdog held
    /// it, and the actuator is back at zero.
    fn run_over(&self) -> bool {
        self.run_began.is_some()
            && (self.state == State::Holding || self.state == State::Tripped)
            && self.x == 0.0
            && self.heard.is_some_and(|t| t.elapsed() > self.watchdog)
    }
}

/// Runs the emulator of `section`'s target at `rate_hz`, its specimen made
/// by `make_plant` (at rest) and its interlocks `limits`; writes every
/// command received to `record` (CSV) and returns what it did.
pub fn run(
    section: &TargetSection,
    rate_hz: f64,
    limits: Option<Limits>,
    make_plant: &dyn Fn() -> SimPlant,
    opts: &Options,
    record: &mut dyn Write,
) -> Result<Report, String> {
    opts.faults.validate()?;
    let layouts = Layouts::new(section).map_err(|e| e.to_string())?;
    let own = address("target.address", &section.address)?;
    let plant_addr = address("target.listen", &section.listen)?;
    let socket =
        UdpSocket::bind(own).map_err(|e| format!("target.address: cannot bind {own}: {e}"))?;
    let _ = writeln!(
        record,
        "wall_s,event,seq,step,time_s,displacement_m,velocity_m_s,damper_command,enable,actuator_m"
    );
    let mut t = Target {
        socket,
        plant_addr,
        has_velocity: layouts.command.has_velocity(),
        layouts,
        make_plant,
        specimen: make_plant(),
        dt: 1.0 / rate_hz,
        limits,
        watchdog: Duration::from_secs_f64(section.watchdog_ms * 1e-3),
        faults: opts.faults,
        rng: rand_pcg::Pcg64Mcg::seed_from_u64(opts.faults.seed),
        state: State::Idle,
        newest: None,
        heard: None,
        tick: 0,
        x: 0.0,
        damper: 0.0,
        history: VecDeque::new(),
        delayed: VecDeque::new(),
        run_began: None,
        frozen: false,
        restarted: false,
        report: Report::default(),
        started: Instant::now(),
        buf: vec![0; 65_536],
    };
    let end = opts
        .duration_s
        .map(|d| Instant::now() + Duration::from_secs_f64(d));
    let done = |t: &Target| end.is_some_and(|e| Instant::now() >= e) || (opts.once && t.run_over());
    if opts.stepped {
        // Silence past the watchdog: when the hold began, and its ticks.
        let (mut hold_clock, mut held): (Option<Instant>, u64) = (None, 0);
        while !done(&t) {
            t.scheduled_faults();
            // Each command, in order, gets its step's measurement.
            let Some(c) = t.receive(Some(Duration::from_millis(5)), record) else {
                if t.newest.is_some() && t.heard.is_some_and(|h| h.elapsed() > t.watchdog) {
                    // The plant stopped: the target holds and returns to
                    // zero on its own clock, as a real one would; nobody
                    // asks for the measurements.
                    let since = *hold_clock.get_or_insert_with(Instant::now);
                    let due = (since.elapsed().as_secs_f64() / t.dt) as u64;
                    while held < due && !t.run_over() {
                        t.step(record);
                        held += 1;
                    }
                }
                continue;
            };
            (hold_clock, held) = (None, 0);
            if t.newest.is_some_and(|n| n.seq != c.seq) {
                continue; // an old command: already answered
            }
            let m = t.step(record);
            t.send(&m);
            t.send_delayed();
        }
    } else {
        let mut t0 = Instant::now();
        let mut ticks: u64 = 0;
        while !done(&t) {
            // A frozen target resumes at its own pace, not in a burst.
            t0 += t.scheduled_faults();
            while t.receive(None, record).is_some() {}
            let m = t.step(record);
            t.send(&m);
            t.send_delayed();
            ticks += 1;
            let due = t0 + Duration::from_secs_f64(ticks as f64 * t.dt);
            thread::sleep(due.saturating_duration_since(Instant::now()));
        }
    }
    let _ = record.flush();
    Ok(t.report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn free_address() -> String {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.local_addr().unwrap().to_string()
    }

    /// Stepped, the plant going silent mid-run: after `watchdog_ms` the
    /// target holds and brings the actuator back to zero at the return
    /// speed on its own clock, then ends the run (`once`); the record
    /// shows the watchdog and the return.
    #[test]
    fn stepped_silence_holds_and_returns_to_zero_on_the_targets_clock() {
        let section = TargetSection {
            timeout_ms: 100.0,
            ..crate::layout::test_section(free_address(), free_address())
        };
        let layouts = Layouts::new(&section).unwrap();
        let plant = UdpSocket::bind(&section.listen).unwrap();
        plant
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let limits = Limits {
            stroke_m: 0.05,
            velocity_m_s: 1.0,
            force: 1e4,
            return_speed_m_s: 0.01,
        };
        let target = {
            let section = section.clone();
            thread::spawn(move || {
                let make = || SimPlant::new(None, None, None, 1e-3).unwrap();
                let opts = Options {
                    stepped: true,
                    once: true,
                    duration_s: Some(10.0),
                    faults: Faults::default(),
                };
                let mut record = Vec::new();
                let report = run(&section, 1000.0, Some(limits), &make, &opts, &mut record);
                (report, String::from_utf8(record).unwrap())
            })
        };
        thread::sleep(Duration::from_millis(100));
        let mut buf = [0u8; 64];
        for k in 0..50u64 {
            let c = Command {
                seq: k + 1,
                step: k,
                time_s: k as f64 * 1e-3,
                displacement_m: 2e-3,
                velocity_m_s: 0.0,
                damper_command: 0.0,
                enable: true,
            };
            plant
                .send_to(&layouts.command.encode(&c), &section.address)
                .unwrap();
            let n = plant.recv(&mut buf).expect("an answer to each command");
            assert_eq!(n, 40);
        }
        let (report, record) = target.join().unwrap();
        let report = report.unwrap();
        assert_eq!((report.commands, report.watchdogs), (50, 1), "{report}");
        let rows: Vec<Vec<&str>> = record
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect())
            .collect();
        let time = |event: &str| -> f64 {
            let r = rows.iter().rfind(|r| r[1] == event).expect(event);
            r[0].parse().unwrap()
        };
        let (last, watchdog, zero) = (time("command"), time("watchdog"), time("zero"));
        let x_at_watchdog: f64 = rows.iter().find(|r| r[1] == "watchdog").unwrap()[9]
            .parse()
            .unwrap();
        assert_eq!(x_at_watchdog, 2e-3);
        assert!(
            (0.2..0.35).contains(&(watchdog - last)),
            "the watchdog fired {:.3} s after the last command",
            watchdog - last
        );
        // 2 mm at 10 mm/s: 0.2 s.
        let back = zero - watchdog;
        assert!((0.18..0.3).contains(&back), "back at zero in {back:.3} s");
    }
}
