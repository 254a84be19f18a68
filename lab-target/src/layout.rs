//! The datagrams between the plant node and a lab's real-time target: an
//! ordered list of typed fields, as a Simulink Real-Time "UDP Send" block
//! packs a vector (a vector of doubles is every field `f64`). The launch
//! file's `[target]` table describes both datagrams ([`TargetSection`]);
//! [`Layouts::new`] checks them and names the field that is wrong.
//!
//! ```
//! use rths_lab_target::layout::*;
//! let section: TargetSection = toml::from_str(r#"
//!     address = "127.0.0.1:47700"
//!     listen = "127.0.0.1:47701"
//!     command = [{ field = "seq", type = "f64" }, { field = "step", type = "f64" },
//!                { field = "time_s", type = "f64" }, { field = "displacement_m", type = "f64" },
//!                { field = "damper_command", type = "f64" }, { field = "enable", type = "f64" }]
//!     measurement = [{ field = "seq", type = "f64" }, { field = "target_time_s", type = "f64" },
//!                    { field = "displacement_m", type = "f64" }, { field = "force_N", type = "f64" },
//!                    { field = "status", type = "f64" }]
//! "#).unwrap();
//! let l = Layouts::new(&section).unwrap();
//! assert_eq!((l.command.size(), l.measurement.size()), (48, 40));
//! let c = Command { seq: 7, step: 7, time_s: 7.0 / 5000.0, displacement_m: 1e-3, velocity_m_s: 0.0, damper_command: 1.7, enable: true };
//! let bytes = l.command.encode(&c);
//! assert_eq!(l.command.decode(&bytes, 7).unwrap(), c);
//! ```

use serde::Deserialize;

/// `[target]` in a launch file: where the target is and what the two
/// datagrams hold.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSection {
    /// The target's address (`host:port`): it receives the commands there
    /// and sends the measurements from there.
    pub address: String,
    /// The plant node's address (`host:port`): it receives the
    /// measurements there and sends the commands from there.
    pub listen: String,
    /// The target silent this long aborts the run [ms] (`target_timeout_ms`).
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: f64,
    /// The target's watchdog: no command for this long and it holds the
    /// actuator, then returns it to zero on its own [ms].
    #[serde(default = "default_watchdog_ms")]
    pub watchdog_ms: f64,
    /// The byte order of every field.
    #[serde(default)]
    pub byte_order: ByteOrder,
    /// The command datagram's size as the target expects it [bytes]; the
    /// layout must add up to it.
    pub command_bytes: Option<usize>,
    /// The measurement datagram's size as the target sends it [bytes].
    pub measurement_bytes: Option<usize>,
    /// The command datagram's fields, in order.
    pub command: Vec<FieldSpec>,
    /// The measurement datagram's fields, in order.
    pub measurement: Vec<FieldSpec>,
}

fn default_timeout_ms() -> f64 {
    100.0
}

fn default_watchdog_ms() -> f64 {
    200.0
}

/// One field of a datagram: its meaning and its type.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldSpec {
    pub field: String,
    #[serde(rename = "type")]
    pub ty: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ByteOrder {
    /// Intel and ARM targets (Speedgoat, dSPACE): the default.
    #[default]
    Little,
    /// Network byte order.
    Big,
}

/// A field's binary type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ty {
    F64,
    F32,
    I32,
    U32,
    U64,
}

impl Ty {
    pub const NAMES: [&'static str; 5] = ["f64", "f32", "i32", "u32", "u64"];

    fn parse(s: &str) -> Option<Ty> {
        Some(match s {
            "f64" => Ty::F64,
            "f32" => Ty::F32,
            "i32" => Ty::I32,
            "u32" => Ty::U32,
            "u64" => Ty::U64,
            _ => return None,
        })
    }

    pub const fn size(self) -> usize {
        match self {
            Ty::F64 | Ty::U64 => 8,
            Ty::F32 | Ty::I32 | Ty::U32 => 4,
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Ty::F64 | Ty::F32)
    }

    /// The counts it holds exactly: an integer field (a sequence number)
    /// wraps at this modulus.
    fn integer_modulus(self) -> u128 {
        match self {
            Ty::F64 => 1 << 53,
            Ty::F32 => 1 << 24,
            Ty::I32 => 1 << 31,
            Ty::U32 => 1 << 32,
            Ty::U64 => 1 << 64,
        }
    }

    fn put(self, order: ByteOrder, v: Value, out: &mut Vec<u8>) {
        macro_rules! bytes {
            ($x:expr) => {
                match order {
                    ByteOrder::Little => out.extend_from_slice(&$x.to_le_bytes()),
                    ByteOrder::Big => out.extend_from_slice(&$x.to_be_bytes()),
                }
            };
        }
        let int = |n: u64| (u128::from(n) % self.integer_modulus()) as u64;
        match (self, v) {
            (Ty::F64, Value::Real(x)) => bytes!(x),
            (Ty::F64, v) => bytes!(int(v.as_int()) as f64),
            (Ty::F32, Value::Real(x)) => bytes!(x as f32),
            (Ty::F32, v) => bytes!(int(v.as_int()) as f32),
            // Validation keeps real values out of integer fields.
            (Ty::I32, v) => bytes!(int(v.as_int()) as i32),
            (Ty::U32, v) => bytes!(int(v.as_int()) as u32),
            (Ty::U64, v) => bytes!(int(v.as_int())),
        }
    }

    fn get(self, order: ByteOrder, b: &[u8]) -> Value {
        macro_rules! read {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                match order {
                    ByteOrder::Little => <$t>::from_le_bytes(a),
                    ByteOrder::Big => <$t>::from_be_bytes(a),
                }
            }};
        }
        match self {
            Ty::F64 => Value::Real(read!(f64, 8)),
            Ty::F32 => Value::Real(f64::from(read!(f32, 4))),
            Ty::I32 => Value::Signed(i64::from(read!(i32, 4))),
            Ty::U32 => Value::Int(u64::from(read!(u32, 4))),
            Ty::U64 => Value::Int(read!(u64, 8)),
        }
    }
}

/// A field's value on its way in or out.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Value {
    Real(f64),
    Int(u64),
    Signed(i64),
}

impl Value {
    fn as_int(self) -> u64 {
        match self {
            Value::Int(n) => n,
            Value::Signed(n) => n.max(0) as u64,
            Value::Real(x) => x.max(0.0) as u64,
        }
    }

    /// A real number, or `None` when it is not a finite one.
    fn real(self) -> Option<f64> {
        let x = match self {
            Value::Real(x) => x,
            Value::Int(n) => n as f64,
            Value::Signed(n) => n as f64,
        };
        x.is_finite().then_some(x)
    }

    /// A count (sequence number, step, flag, status bits), or `None` when it
    /// is not a whole number ≥ 0 below `modulus`.
    fn count(self, modulus: u128) -> Option<u64> {
        let n = match self {
            Value::Int(n) => n,
            Value::Signed(n) => u64::try_from(n).ok()?,
            Value::Real(x) => {
                if !(x.is_finite() && x >= 0.0 && x.fract() == 0.0) {
                    return None;
                }
                x as u64
            }
        };
        (u128::from(n) < modulus).then_some(n)
    }
}

/// What a field of a datagram means.
pub trait FieldName: Copy + PartialEq + Sized + 'static {
    /// Every field and its name, in the launch file's spelling.
    const ALL: &'static [(Self, &'static str)];
    /// Fields a datagram must have, once each.
    const REQUIRED: &'static [Self];
    /// The field that fills the datagram without a meaning.
    const SPARE: Self;
    /// Whether its values are counts (whole numbers) rather than reals.
    fn is_count(self) -> bool;
}

/// A command field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandField {
    /// The command's sequence number: the target echoes it.
    Seq,
    /// The loop's step k.
    Step,
    /// The simulation time k·dt [s].
    Time,
    /// The commanded actuator displacement [m].
    Displacement,
    /// The commanded actuator velocity [m/s] (optional).
    Velocity,
    /// The damper command [V] (or [A]).
    DamperCommand,
    /// 1: servo enabled; 0: hold, damper off, return to zero.
    Enable,
    /// Padding, sent as 0.
    Spare,
}

impl FieldName for CommandField {
    const ALL: &'static [(Self, &'static str)] = &[
        (CommandField::Seq, "seq"),
        (CommandField::Step, "step"),
        (CommandField::Time, "time_s"),
        (CommandField::Displacement, "displacement_m"),
        (CommandField::Velocity, "velocity_m_s"),
        (CommandField::DamperCommand, "damper_command"),
        (CommandField::Enable, "enable"),
        (CommandField::Spare, "spare"),
    ];
    const REQUIRED: &'static [Self] = &[
        CommandField::Seq,
        CommandField::Step,
        CommandField::Time,
        CommandField::Displacement,
        CommandField::DamperCommand,
        CommandField::Enable,
    ];
    const SPARE: Self = CommandField::Spare;
    fn is_count(self) -> bool {
        matches!(
            self,
            CommandField::Seq | CommandField::Step | CommandField::Enable
        )
    }
}

/// A measurement field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeasurementField {
    /// The sequence number of the command the measurement answers.
    Seq,
    /// The target's own clock [s] since it started.
    TargetTime,
    /// The measured actuator (damper) displacement [m], the LVDT.
    Displacement,
    /// The measured damper force [N], the load cell.
    Force,
    /// Status bits ([`Status`]).
    Status,
    /// Padding, ignored.
    Spare,
}

impl FieldName for MeasurementField {
    const ALL: &'static [(Self, &'static str)] = &[
        (MeasurementField::Seq, "seq"),
        (MeasurementField::TargetTime, "target_time_s"),
        (MeasurementField::Displacement, "displacement_m"),
        (MeasurementField::Force, "force_N"),
        (MeasurementField::Status, "status"),
        (MeasurementField::Spare, "spare"),
    ];
    const REQUIRED: &'static [Self] = &[
        MeasurementField::Seq,
        MeasurementField::TargetTime,
        MeasurementField::Displacement,
        MeasurementField::Force,
        MeasurementField::Status,
    ];
    const SPARE: Self = MeasurementField::Spare;
    fn is_count(self) -> bool {
        matches!(self, MeasurementField::Seq | MeasurementField::Status)
    }
}

/// The target's status bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status(pub u32);

impl Status {
    /// The servo loop is closed on the commands.
    pub const ENABLED: u32 = 1;
    /// The target's own interlock tripped: it holds and returns to zero.
    pub const TRIPPED: u32 = 2;
    /// The target's watchdog fired: commands stopped coming.
    pub const WATCHDOG: u32 = 4;

    pub fn has(self, bit: u32) -> bool {
        self.0 & bit != 0
    }
}

/// One command datagram.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    pub seq: u64,
    pub step: u64,
    pub time_s: f64,
    pub displacement_m: f64,
    pub velocity_m_s: f64,
    pub damper_command: f64,
    pub enable: bool,
}

/// One measurement datagram.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    pub seq: u64,
    pub target_time_s: f64,
    pub displacement_m: f64,
    pub force_n: f64,
    pub status: Status,
}

/// Why a datagram is not one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("{got} bytes; the layout has {want}")]
    Length { got: usize, want: usize },
    #[error("field {0}: not a value of its kind")]
    Field(&'static str),
}

/// A checked layout of one datagram.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout<F> {
    fields: Vec<(F, Ty)>,
    order: ByteOrder,
    size: usize,
}

/// Why a layout is refused; the message names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct LayoutError {
    pub field: String,
    pub message: String,
}

fn name_of<F: FieldName>(f: F) -> &'static str {
    F::ALL
        .iter()
        .find(|(g, _)| *g == f)
        .map_or("?", |(_, n)| *n)
}

impl<F: FieldName> Layout<F> {
    /// Checks `specs` (the launch file's `target.<what>`): every name and
    /// type known, every required field once, no real field in an integer
    /// type, and the size `bytes` when given.
    fn new(
        what: &str,
        specs: &[FieldSpec],
        order: ByteOrder,
        bytes: Option<usize>,
    ) -> Result<Self, LayoutError> {
        let err = |field: String, message: String| LayoutError { field, message };
        let mut fields: Vec<(F, Ty)> = Vec::new();
        for (i, s) in specs.iter().enumerate() {
            let at = format!("target.{what}[{i}]");
            let names: Vec<&str> = F::ALL.iter().map(|(_, n)| *n).collect();
            let Some(&(f, _)) = F::ALL.iter().find(|(_, n)| *n == s.field) else {
                return Err(err(
                    format!("{at}.field"),
                    format!("unknown field {:?}; expected one of {names:?}", s.field),
                ));
            };
            let Some(ty) = Ty::parse(&s.ty) else {
                return Err(err(
                    format!("{at}.type"),
                    format!(
                        "unknown type {:?} for {}; expected one of {:?}",
                        s.ty,
                        s.field,
                        Ty::NAMES
                    ),
                ));
            };
            if f != F::SPARE && fields.iter().any(|(g, _)| *g == f) {
                return Err(err(
                    format!("{at}.field"),
                    format!("{} appears twice", s.field),
                ));
            }
            if !f.is_count() && f != F::SPARE && !ty.is_float() {
                return Err(err(
                    format!("{at}.type"),
                    format!(
                        "{} is a real number: it needs f64 or f32, got {}",
                        s.field, s.ty
                    ),
                ));
            }
            fields.push((f, ty));
        }
        for r in F::REQUIRED {
            if !fields.iter().any(|(f, _)| f == r) {
                return Err(err(
                    format!("target.{what}"),
                    format!("no field {}; the {what} datagram needs it", name_of(*r)),
                ));
            }
        }
        let size = fields.iter().map(|(_, t)| t.size()).sum();
        if let Some(b) = bytes
            && b != size
        {
            return Err(err(
                format!("target.{what}_bytes"),
                format!("the target expects {b} bytes; the layout's fields add up to {size}"),
            ));
        }
        Ok(Self {
            fields,
            order,
            size,
        })
    }

    /// The datagram's size [bytes].
    pub fn size(&self) -> usize {
        self.size
    }

    fn encode_with(&self, value: impl Fn(F) -> Value) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.size);
        for &(f, ty) in &self.fields {
            let v = if f == F::SPARE {
                Value::Int(0)
            } else {
                value(f)
            };
            ty.put(self.order, v, &mut out);
        }
        out
    }

    /// The fields' values of `bytes`, checked for their kind.
    fn decode_with(&self, bytes: &[u8]) -> Result<Vec<(F, Value, Ty)>, DecodeError> {
        if bytes.len() != self.size {
            return Err(DecodeError::Length {
                got: bytes.len(),
                want: self.size,
            });
        }
        let mut at = 0;
        let mut out = Vec::with_capacity(self.fields.len());
        for &(f, ty) in &self.fields {
            let v = ty.get(self.order, &bytes[at..]);
            at += ty.size();
            if f == F::SPARE {
                continue;
            }
            let ok = if f.is_count() {
                v.count(ty.integer_modulus()).is_some()
            } else {
                v.real().is_some()
            };
            if !ok {
                return Err(DecodeError::Field(name_of(f)));
            }
            out.push((f, v, ty));
        }
        Ok(out)
    }
}

/// The value of a count field, unwrapped to the one nearest `near` (a
/// sequence number in a type that wraps).
fn unwrap_count(v: Value, ty: Ty, near: u64) -> u64 {
    let m = ty.integer_modulus();
    let n = u128::from(v.count(m).unwrap_or(0));
    if m > u128::from(u64::MAX) {
        return n as u64;
    }
    let near = u128::from(near);
    let base = near - near % m;
    [
        Some(base + n),
        (base + n).checked_sub(m),
        Some(base + n + m),
    ]
    .into_iter()
    .flatten()
    .min_by_key(|c| c.abs_diff(near))
    .map_or(0, |c| c.min(u128::from(u64::MAX)) as u64)
}

impl Layout<CommandField> {
    pub fn encode(&self, c: &Command) -> Vec<u8> {
        self.encode_with(|f| match f {
            CommandField::Seq => Value::Int(c.seq),
            CommandField::Step => Value::Int(c.step),
            CommandField::Time => Value::Real(c.time_s),
            CommandField::Displacement => Value::Real(c.displacement_m),
            CommandField::Velocity => Value::Real(c.velocity_m_s),
            CommandField::DamperCommand => Value::Real(c.damper_command),
            CommandField::Enable => Value::Int(u64::from(c.enable)),
            CommandField::Spare => Value::Int(0),
        })
    }

    /// A command datagram; its sequence number and step unwrapped near
    /// `near` (the last one seen).
    pub fn decode(&self, bytes: &[u8], near: u64) -> Result<Command, DecodeError> {
        let mut c = Command::default();
        for (f, v, ty) in self.decode_with(bytes)? {
            match f {
                CommandField::Seq => c.seq = unwrap_count(v, ty, near),
                CommandField::Step => c.step = unwrap_count(v, ty, near),
                CommandField::Time => c.time_s = v.real().unwrap_or(0.0),
                CommandField::Displacement => c.displacement_m = v.real().unwrap_or(0.0),
                CommandField::Velocity => c.velocity_m_s = v.real().unwrap_or(0.0),
                CommandField::DamperCommand => c.damper_command = v.real().unwrap_or(0.0),
                CommandField::Enable => c.enable = v.as_int() != 0,
                CommandField::Spare => {}
            }
        }
        Ok(c)
    }

    /// Whether the layout carries the commanded velocity.
    pub fn has_velocity(&self) -> bool {
        self.fields
            .iter()
            .any(|(f, _)| *f == CommandField::Velocity)
    }
}

impl Layout<MeasurementField> {
    pub fn encode(&self, m: &Measurement) -> Vec<u8> {
        self.encode_with(|f| match f {
            MeasurementField::Seq => Value::Int(m.seq),
            MeasurementField::TargetTime => Value::Real(m.target_time_s),
            MeasurementField::Displacement => Value::Real(m.displacement_m),
            MeasurementField::Force => Value::Real(m.force_n),
            MeasurementField::Status => Value::Int(u64::from(m.status.0)),
            MeasurementField::Spare => Value::Int(0),
        })
    }

    /// A measurement datagram; its sequence number unwrapped near `near`
    /// (the last command sent).
    pub fn decode(&self, bytes: &[u8], near: u64) -> Result<Measurement, DecodeError> {
        let mut m = Measurement::default();
        for (f, v, ty) in self.decode_with(bytes)? {
            match f {
                MeasurementField::Seq => m.seq = unwrap_count(v, ty, near),
                MeasurementField::TargetTime => m.target_time_s = v.real().unwrap_or(0.0),
                MeasurementField::Displacement => m.displacement_m = v.real().unwrap_or(0.0),
                MeasurementField::Force => m.force_n = v.real().unwrap_or(0.0),
                MeasurementField::Status => m.status = Status(v.as_int() as u32),
                MeasurementField::Spare => {}
            }
        }
        Ok(m)
    }
}

/// Both layouts of a `[target]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct Layouts {
    pub command: Layout<CommandField>,
    pub measurement: Layout<MeasurementField>,
}

impl Layouts {
    /// Checks both datagrams and the table's times.
    pub fn new(s: &TargetSection) -> Result<Self, LayoutError> {
        for (field, v) in [
            ("target.timeout_ms", s.timeout_ms),
            ("target.watchdog_ms", s.watchdog_ms),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(LayoutError {
                    field: field.into(),
                    message: format!("must be a positive time in ms, got {v}"),
                });
            }
        }
        Ok(Self {
            command: Layout::new("command", &s.command, s.byte_order, s.command_bytes)?,
            measurement: Layout::new(
                "measurement",
                &s.measurement,
                s.byte_order,
                s.measurement_bytes,
            )?,
        })
    }
}

/// The six-command, five-measurement f64 layout of `launch/lab-target.toml`
/// between `address` (the target) and `listen` (the plant), for tests.
#[cfg(test)]
pub(crate) fn test_section(address: String, listen: String) -> TargetSection {
    let fields = |names: &[&str]| -> Vec<FieldSpec> {
        names
            .iter()
            .map(|n| FieldSpec {
                field: n.to_string(),
                ty: "f64".into(),
            })
            .collect()
    };
    TargetSection {
        address,
        listen,
        timeout_ms: 50.0,
        watchdog_ms: 200.0,
        byte_order: ByteOrder::Little,
        command_bytes: Some(48),
        measurement_bytes: Some(40),
        command: fields(&[
            "seq",
            "step",
            "time_s",
            "displacement_m",
            "damper_command",
            "enable",
        ]),
        measurement: fields(&[
            "seq",
            "target_time_s",
            "displacement_m",
            "force_N",
            "status",
        ]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(pairs: &[(&str, &str)]) -> Vec<FieldSpec> {
        pairs
            .iter()
            .map(|(f, t)| FieldSpec {
                field: f.to_string(),
                ty: t.to_string(),
            })
            .collect()
    }

    fn section(command: &[(&str, &str)], measurement: &[(&str, &str)]) -> TargetSection {
        TargetSection {
            address: "127.0.0.1:1".into(),
            listen: "127.0.0.1:2".into(),
            timeout_ms: 100.0,
            watchdog_ms: 200.0,
            byte_order: ByteOrder::Little,
            command_bytes: None,
            measurement_bytes: None,
            command: spec(command),
            measurement: spec(measurement),
        }
    }

    const CMD: [(&str, &str); 7] = [
        ("seq", "u32"),
        ("step", "u64"),
        ("time_s", "f64"),
        ("displacement_m", "f64"),
        ("velocity_m_s", "f32"),
        ("damper_command", "f64"),
        ("enable", "u32"),
    ];
    const MEAS: [(&str, &str); 6] = [
        ("seq", "u32"),
        ("spare", "u32"),
        ("target_time_s", "f64"),
        ("displacement_m", "f64"),
        ("force_N", "f64"),
        ("status", "u32"),
    ];

    #[test]
    fn mixed_types_round_trip_in_both_byte_orders() {
        for order in [ByteOrder::Little, ByteOrder::Big] {
            let mut s = section(&CMD, &MEAS);
            s.byte_order = order;
            let l = Layouts::new(&s).unwrap();
            assert_eq!(l.command.size(), 4 + 8 + 8 + 8 + 4 + 8 + 4);
            let c = Command {
                seq: 12,
                step: 1 << 40,
                time_s: 0.0024,
                displacement_m: -3.5e-3,
                velocity_m_s: 0.25,
                damper_command: 1.7,
                enable: true,
            };
            assert_eq!(l.command.decode(&l.command.encode(&c), 12).unwrap(), c);
            let m = Measurement {
                seq: 11,
                target_time_s: 1.5,
                displacement_m: 2e-3,
                force_n: -120.5,
                status: Status(Status::ENABLED | Status::TRIPPED),
            };
            let b = l.measurement.encode(&m);
            assert_eq!(b.len(), 36);
            assert_eq!(l.measurement.decode(&b, 12).unwrap(), m);
        }
        // Big-endian puts the most significant byte first.
        let mut s = section(&CMD, &MEAS);
        s.byte_order = ByteOrder::Big;
        let l = Layouts::new(&s).unwrap();
        let b = l.command.encode(&Command {
            seq: 1,
            ..Command::default()
        });
        assert_eq!(&b[..4], &[0, 0, 0, 1]);
    }

    #[test]
    fn a_sequence_number_wraps_with_its_type_and_unwraps_near_the_last() {
        let l = Layouts::new(&section(&CMD, &MEAS)).unwrap();
        // Far from a wrap, the value as it is, whatever the last one seen.
        for (seq, near) in [(1, 0), (5, 0), (0, 3), (40_000, 39_990)] {
            let b = l.measurement.encode(&Measurement {
                seq,
                ..Measurement::default()
            });
            assert_eq!(l.measurement.decode(&b, near).unwrap().seq, seq);
        }
        let m = Measurement {
            seq: (1 << 32) + 5,
            ..Measurement::default()
        };
        let b = l.measurement.encode(&m);
        assert_eq!(l.measurement.decode(&b, (1 << 32) + 9).unwrap().seq, m.seq);
        assert_eq!(l.measurement.decode(&b, (1 << 32) - 2).unwrap().seq, m.seq);
    }

    #[test]
    fn garbage_and_wrong_lengths_are_refused_not_read_as_numbers() {
        let l = Layouts::new(&section(&CMD, &MEAS)).unwrap();
        let good = l.measurement.encode(&Measurement::default());
        assert_eq!(
            l.measurement.decode(&good[..good.len() - 1], 0),
            Err(DecodeError::Length { got: 35, want: 36 })
        );
        // A NaN force.
        let mut bad = good.clone();
        bad[24..32].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(
            l.measurement.decode(&bad, 0),
            Err(DecodeError::Field("force_N"))
        );
        // All doubles (a Simulink vector): a sequence number must be whole.
        let all_f64: Vec<(&str, &str)> = MEAS.iter().map(|(f, _)| (*f, "f64")).collect();
        let l = Layouts::new(&section(&CMD, &all_f64)).unwrap();
        let mut b = l.measurement.encode(&Measurement::default());
        b[..8].copy_from_slice(&2.5f64.to_le_bytes());
        assert_eq!(l.measurement.decode(&b, 0), Err(DecodeError::Field("seq")));
    }

    #[test]
    fn a_malformed_layout_names_its_field() {
        let bad = |command: &[(&str, &str)], want: &str| {
            let e = Layouts::new(&section(command, &MEAS))
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(want), "{e}");
        };
        let mut c = CMD.to_vec();
        c[2].1 = "f16";
        bad(
            &c,
            "target.command[2].type: unknown type \"f16\" for time_s",
        );
        let mut c = CMD.to_vec();
        c[3].0 = "position";
        bad(&c, "target.command[3].field: unknown field \"position\"");
        let mut c = CMD.to_vec();
        c.push(("seq", "u32"));
        bad(&c, "target.command[7].field: seq appears twice");
        bad(&CMD[1..], "target.command: no field seq");
        let mut c = CMD.to_vec();
        c[3].1 = "i32";
        bad(
            &c,
            "target.command[3].type: displacement_m is a real number",
        );
        let mut s = section(&CMD, &MEAS);
        s.command_bytes = Some(48);
        let e = Layouts::new(&s).unwrap_err().to_string();
        assert_eq!(
            e,
            "target.command_bytes: the target expects 48 bytes; the layout's fields add up to 44"
        );
    }
}
