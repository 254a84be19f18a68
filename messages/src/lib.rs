//! Wire types, key expressions and codec of the rths node graph.
//!
//! Every sample on the wire is `MAGIC (2 bytes) | WIRE_VERSION (u16 LE) |
//! bincode 2 (standard config, size-capped) of an [`Envelope`]`. A receiver
//! checks magic and version before decoding, so a sample of another version is
//! rejected (and counted) instead of being misread.
//!
//! ```
//! use rths_messages::*;
//! let env = Envelope {
//!     header: Header { run: "r1".into(), publisher: "numerical".into(), seq: 7, k: 7, t: 7.0 / 5000.0, wall_ns: 0 },
//!     body: Body::Desired(Desired { x: 1e-3, v: 0.0, force_age: 0 }),
//! };
//! let bytes = encode(&env);
//! assert_eq!(decode(&bytes).unwrap(), env);
//! assert!(matches!(decode(&bytes[..3]), Err(DecodeError::TooShort(_))));
//! ```

use serde::{Deserialize, Serialize};

pub mod batch;
pub mod keys;
pub mod row;
pub mod ticks;

pub use rths_models::floors::{Floors, MAX_FLOORS};
pub use ticks::Ticks;

/// Two bytes that open every rths sample ("RT").
pub const MAGIC: [u8; 2] = *b"RT";
/// Wire version: bump on any change of [`Envelope`]'s encoding or of the
/// graph's protocol (3: the logger takes samples in [`batch`]es on the `log`
/// keys instead of subscribing to the data topics; 4: the start carries the
/// nodes' [`RunParams`]; 5: a status carries the plant backend's counts;
/// 6: a response carries any number of floors, [`Floors`]; 7: topics of
/// several physical substructures, a response carries each one's force).
pub const WIRE_VERSION: u16 = 8;
/// Largest sample accepted from the wire [bytes]: a status message with its
/// detail text is the largest legitimate one, far below this.
pub const MAX_SAMPLE_BYTES: usize = 64 * 1024;

const _: () = assert!(WIRE_VERSION >= 1, "version 0 is reserved for 'unversioned'");
/// Magic and version, before every sample's and every batch's payload.
pub(crate) const HEADER_BYTES: usize = MAGIC.len() + 2;

/// What every sample carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Run identifier, the `<run>` of the key expressions.
    pub run: String,
    /// The publishing node's name.
    pub publisher: String,
    /// Per-publisher sequence number, from 0, +1 per sample on each topic.
    pub seq: u64,
    /// Step index k of the run.
    pub k: u64,
    /// Simulation time k·dt [s].
    pub t: f64,
    /// Publisher wall-clock time at publication [ns since the Unix epoch].
    pub wall_ns: u64,
}

/// Ground acceleration for step k [m/s²] (`ground-motion` → `numerical`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GroundSample {
    pub ag: f64,
}

/// Desired displacement [m] and velocity [m/s] of one physical substructure
/// (its story's drift) at step k (`numerical` → `actuator`), with the age
/// of the measured force it was
/// computed from: steps between k − 1 (the force lockstep uses) and the
/// measurement realtime had. 0 in lockstep; the actuator adds it to the
/// loop delay it compensates.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Desired {
    pub x: f64,
    pub v: f64,
    pub force_age: u32,
}

/// Actuator command: displacement [m] and velocity [m/s] (`actuator` → `plant`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ActuatorCommand {
    pub x: f64,
    pub v: f64,
}

/// Measured force [N] and displacement [m] of one physical substructure
/// (`plant` → `numerical`, `damper`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantMeasurement {
    pub fd: f64,
    pub xm: f64,
}

/// Damper command voltage [V] and the desired force behind it [N]
/// (`damper` → `plant`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DamperCommand {
    pub v: f64,
    pub fc: f64,
}

/// The desired motion of a numerical step across a long link
/// (`wan-numerical` → `wan-physical`): the displacement [m] and velocity
/// [m/s] of numerical step `step`. `n` numbers the link's samples from 1
/// (0: none yet), so a reader takes each once and sees a gap.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WanMotion {
    pub n: u64,
    pub step: u64,
    pub x: f64,
    pub v: f64,
}

/// The damper command [V] of numerical step `step` across a long link
/// (`wan-numerical` → `wan-physical`), numbered as [`WanMotion`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WanCommand {
    pub n: u64,
    pub step: u64,
    pub v: f64,
}

/// The physical site's answer across a long link (`wan-physical` →
/// `wan-numerical`): the measured force [N] and displacement [m] at its
/// step `step`, which played the motion of numerical step `answers`.
/// Numbered as [`WanMotion`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WanMeasurement {
    pub n: u64,
    pub step: u64,
    pub answers: u64,
    pub fd: f64,
    pub xm: f64,
}

/// The numerical site's coupling at one step (`wan-numerical` → the log):
/// the weights of the specimen model's force parts (the RLS's, 1 as the
/// model is), the correction it adds [N], the energy the coupling added
/// and the work the specimen's force exchanged, Σ|F v| dt, so far [J],
/// and the round trip of the newest measurement [steps].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CouplingState {
    pub theta: [f64; 3],
    pub correction: f64,
    pub added_j: f64,
    pub exchanged_j: f64,
    pub round_trip_steps: u64,
}

/// Floor responses at step k (`numerical` → `damper`, logger): relative
/// displacements [m] and velocities [m/s], absolute accelerations [m/s²], and
/// the ground acceleration and the physical substructures' forces [N] (one
/// each, in order) they were computed with.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Response {
    pub x: Floors,
    pub v: Floors,
    pub a: Floors,
    pub ag: f64,
    pub fd: Floors,
}

/// Life cycle of a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum NodeState {
    /// Session open, inputs declared; waiting for the start.
    Ready,
    Running,
    /// Finished every step.
    Done,
    /// Stopped by a fault; `detail` says which.
    Failed,
}

/// Counters a node reports in its status.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Counters {
    pub steps: u64,
    pub published: u64,
    pub received: u64,
    /// Samples rejected on decoding (unknown version, garbage, wrong run).
    pub rejected: u64,
    /// Realtime: inputs that arrived after the step that needed them.
    pub late: u64,
    /// Realtime: steps computed with an older input than that step's.
    pub stale: u64,
    /// Gaps in input sequence numbers.
    pub missing: u64,
    /// Realtime: steps whose work ended after the next period began.
    pub deadline_misses: u64,
}

/// A node's heartbeat and final report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub node: String,
    pub state: NodeState,
    pub detail: String,
    pub counters: Counters,
    /// Latency samples summary of this node's inputs [ns]: p50, p99, max of
    /// (receive wall time − publish wall time), per input topic.
    pub latency: Vec<HopLatency>,
    /// The plant's backend counts (a lab target's datagrams sent, received,
    /// rejected…); empty for the other nodes and the simulation.
    #[serde(default)]
    pub backend: std::collections::BTreeMap<String, u64>,
}

/// One hop's latency distribution, publisher → this node [ns].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HopLatency {
    pub topic: String,
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// Run mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// Every node waits for its step-k inputs: deterministic.
    Lockstep,
    /// Wall-clock paced at the rate; newest sample wins.
    Realtime,
}

/// What the nodes' own code needs of the launch file, sent with the start
/// so that every node of every site runs with the coordinator's values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunParams {
    /// Realtime: an input whose newest sample is older than this many steps
    /// is stale (it is held, and counted).
    pub max_age_steps: u64,
    /// Lockstep: how many steps the ground-motion player may run ahead of
    /// the loop.
    pub ground_window: u64,
    /// Realtime: the actuator leads the desired motion by the loop delay it
    /// measures.
    pub lead_loop_delay: bool,
}

/// Run control from the coordinating launcher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Control {
    /// Begin: `steps` steps at `rate_hz`; in realtime, step 0 is due at
    /// `t0_wall_ns` ([`Ticks`]).
    Start {
        steps: u64,
        rate_hz: f64,
        mode: Mode,
        t0_wall_ns: u64,
        params: RunParams,
    },
    /// Stop now and go to a safe state.
    Abort { reason: String },
}

/// The payload of a sample: one variant per payload type ([`payloads!`]),
/// a node's status and the run control.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Body {
    Ground(GroundSample),
    Desired(Desired),
    Command(ActuatorCommand),
    Measurement(PlantMeasurement),
    DamperCommand(DamperCommand),
    Response(Response),
    WanMotion(WanMotion),
    WanCommand(WanCommand),
    WanMeasurement(WanMeasurement),
    CouplingState(CouplingState),
    Status(Status),
    Control(Control),
}

/// A payload type: what a data topic carries. A node's inputs and outputs
/// are typed by it, and the in-process executive keeps each topic's newest
/// sample in the [`Slots`] of its type.
pub trait Payload: Copy + Default + Send + 'static {
    /// Its name ([`Body::kind`]), for declarations and messages.
    const NAME: &'static str;
    fn into_body(self) -> Body;
    /// The payload; `None` when the body is another type's.
    fn from_body(body: &Body) -> Option<&Self>;
    /// The in-process slots of its type.
    fn slots(slots: &Slots) -> &Vec<Self>;
    fn slots_mut(slots: &mut Slots) -> &mut Vec<Self>;
}

/// Registers the payload types, one line each: `Type => Variant`. Each
/// gets its [`Payload`] implementation, its [`Body::kind`] name and its
/// vector of [`Slots`].
macro_rules! payloads {
    ($($ty:ident => $variant:ident),* $(,)?) => {
        $(
            impl Payload for $ty {
                const NAME: &'static str = stringify!($variant);
                fn into_body(self) -> Body {
                    Body::$variant(self)
                }
                fn from_body(body: &Body) -> Option<&Self> {
                    match body {
                        Body::$variant(v) => Some(v),
                        _ => None,
                    }
                }
                fn slots(slots: &Slots) -> &Vec<Self> {
                    &slots.$variant
                }
                fn slots_mut(slots: &mut Slots) -> &mut Vec<Self> {
                    &mut slots.$variant
                }
            }
        )*

        /// The in-process executive's storage: for each payload type, the
        /// newest sample of each topic of that type, by slot.
        #[derive(Debug, Clone, Default)]
        #[allow(non_snake_case)]
        pub struct Slots {
            $($variant: Vec<$ty>,)*
        }

        impl Body {
            /// The variant's name, for messages.
            pub fn kind(&self) -> &'static str {
                match self {
                    $(Body::$variant(_) => stringify!($variant),)*
                    Body::Status(_) => "Status",
                    Body::Control(_) => "Control",
                }
            }
        }

        /// Every payload type's name, in registration order.
        pub const PAYLOADS: &[&str] = &[$(stringify!($variant)),*];
    };
}

payloads! {
    GroundSample => Ground,
    Desired => Desired,
    ActuatorCommand => Command,
    PlantMeasurement => Measurement,
    DamperCommand => DamperCommand,
    Response => Response,
    WanMotion => WanMotion,
    WanCommand => WanCommand,
    WanMeasurement => WanMeasurement,
    CouplingState => CouplingState,
}

/// A sample: header and body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    pub header: Header,
    pub body: Body,
}

/// Why bytes from the wire were not a sample.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("{0} bytes: too short for a sample header")]
    TooShort(usize),
    #[error("{0} bytes: larger than the {MAX_SAMPLE_BYTES}-byte cap")]
    TooLarge(usize),
    #[error("not an rths sample (magic {0:02x?})")]
    BadMagic([u8; 2]),
    #[error("wire version {found}, this build speaks {WIRE_VERSION}")]
    UnknownVersion { found: u16 },
    #[error("malformed sample: {0}")]
    Malformed(String),
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_SAMPLE_BYTES>()
}

/// Encodes a sample with magic and version.
pub fn encode(env: &Envelope) -> Vec<u8> {
    let mut out = Vec::with_capacity(128);
    encode_into(env, &mut out);
    out
}

/// Encodes into `out` (cleared first), reusing its allocation.
pub fn encode_into(env: &Envelope, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&WIRE_VERSION.to_le_bytes());
    // Encoding plain data into a Vec cannot fail: no I/O, no size limit hit
    // for the bounded types above.
    if let Err(e) = bincode::serde::encode_into_std_write(env, out, config()) {
        unreachable!("encoding an Envelope into a Vec failed: {e}");
    }
}

/// What follows `magic | WIRE_VERSION` in a frame of at most `max` bytes.
pub(crate) fn payload(bytes: &[u8], magic: [u8; 2], max: usize) -> Result<&[u8], DecodeError> {
    if bytes.len() < HEADER_BYTES {
        return Err(DecodeError::TooShort(bytes.len()));
    }
    if bytes.len() > max {
        return Err(DecodeError::TooLarge(bytes.len()));
    }
    let found = [bytes[0], bytes[1]];
    if found != magic {
        return Err(DecodeError::BadMagic(found));
    }
    let version = u16::from_le_bytes([bytes[2], bytes[3]]);
    if version != WIRE_VERSION {
        return Err(DecodeError::UnknownVersion { found: version });
    }
    Ok(&bytes[HEADER_BYTES..])
}

/// Decodes a sample, checking magic, version, size and that every byte is used.
pub fn decode(bytes: &[u8]) -> Result<Envelope, DecodeError> {
    let body = payload(bytes, MAGIC, MAX_SAMPLE_BYTES + HEADER_BYTES)?;
    let (env, used): (Envelope, usize) = bincode::serde::decode_from_slice(body, config())
        .map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if used != body.len() {
        return Err(DecodeError::Malformed(format!(
            "{} trailing bytes",
            body.len() - used
        )));
    }
    Ok(env)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Envelope {
        Envelope {
            header: Header {
                run: "run-1".into(),
                publisher: "plant".into(),
                seq: 41,
                k: 42,
                t: 42.0 / 5000.0,
                wall_ns: 1_765_000_000_000_000_000,
            },
            body: Body::Measurement(PlantMeasurement {
                fd: -123.25,
                xm: 0.0042,
            }),
        }
    }

    #[test]
    fn each_payload_type_has_its_variant_and_its_slots() {
        fn check<T: Payload + PartialEq + std::fmt::Debug>(v: T) -> &'static str {
            let body = v.into_body();
            assert_eq!(T::from_body(&body), Some(&v));
            assert_eq!(body.kind(), T::NAME);
            let mut slots = Slots::default();
            T::slots_mut(&mut slots).push(v);
            assert_eq!(T::slots(&slots), &[v]);
            T::NAME
        }
        let names = [
            check(GroundSample { ag: 1.0 }),
            check(Desired {
                x: 1.0,
                v: 2.0,
                force_age: 3,
            }),
            check(ActuatorCommand { x: 1.0, v: 0.5 }),
            check(PlantMeasurement { fd: 1.0, xm: 2.0 }),
            check(DamperCommand { v: 1.7, fc: 3.0 }),
            check(Response {
                x: Floors::zeros(3),
                v: Floors::zeros(3),
                a: Floors::zeros(3),
                ag: 0.0,
                fd: Floors::zeros(1),
            }),
            check(WanMotion {
                n: 1,
                step: 2,
                x: 3.0,
                v: 4.0,
            }),
            check(WanCommand {
                n: 1,
                step: 2,
                v: 1.5,
            }),
            check(WanMeasurement {
                n: 1,
                step: 9,
                answers: 2,
                fd: 5.0,
                xm: 6.0,
            }),
            check(CouplingState {
                theta: [1.0, 0.9, 1.1],
                correction: 2.0,
                added_j: 0.1,
                exchanged_j: 3.0,
                round_trip_steps: 750,
            }),
        ];
        assert_eq!(names, PAYLOADS);
        let wrong = PlantMeasurement::from_body(&Body::Ground(GroundSample { ag: 1.0 }));
        assert_eq!(wrong, None);
    }

    #[test]
    fn floors_on_the_wire_are_their_count_and_values_and_no_more_than_the_cap() {
        let cfg = bincode::config::standard();
        let f = Floors::from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        let bytes = bincode::serde::encode_to_vec(f, cfg).unwrap();
        let (back, _): (Floors, usize) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, f);
        assert_eq!(bytes.len(), 1 + 5 * 8);
        let nine = bincode::serde::encode_to_vec([0.0f64; 9].to_vec(), cfg).unwrap();
        assert!(bincode::serde::decode_from_slice::<Floors, _>(&nine, cfg).is_err());
    }

    #[test]
    fn round_trip_is_exact() {
        let e = sample();
        assert_eq!(decode(&encode(&e)).unwrap(), e);
    }

    #[test]
    fn other_version_is_rejected_not_misread() {
        let mut b = encode(&sample());
        b[2..4].copy_from_slice(&1u16.to_le_bytes());
        assert_eq!(decode(&b), Err(DecodeError::UnknownVersion { found: 1 }));
    }

    #[test]
    fn garbage_and_truncation_are_errors() {
        let b = encode(&sample());
        for cut in 0..b.len() {
            assert!(decode(&b[..cut]).is_err(), "prefix of {cut} bytes decoded");
        }
        assert!(matches!(decode(b"XXXXXXXX"), Err(DecodeError::BadMagic(_))));
        let mut long = b.clone();
        long.push(0);
        assert!(matches!(decode(&long), Err(DecodeError::Malformed(_))));
        // Random bytes after a valid header never panic.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..2000 {
            let mut v = vec![b'R', b'T', 1, 0];
            for _ in 0..(x % 97) {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                v.push(x as u8);
            }
            let _ = decode(&v);
        }
    }
}
