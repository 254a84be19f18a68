//! Log batches: many encoded samples of one topic in one Zenoh message, so
//! the logger costs the loop a put every few milliseconds instead of a second
//! delivery of every sample (each delivery is a syscall and a wake-up on both
//! sides, and the graph runs six processes on two cores).
//!
//! `BATCH_MAGIC (2 bytes) | WIRE_VERSION (u16 LE) | (len u32 LE | sample)*`,
//! each sample exactly as [`crate::encode`] writes it, so the logger decodes
//! and checks every one like a sample from its topic.
//!
//! ```
//! use rths_messages::{batch::{Batch, split}, *};
//! let env = Envelope {
//!     header: Header { run: "r1".into(), publisher: "plant".into(), seq: 0, k: 0, t: 0.0, wall_ns: 0 },
//!     body: Body::Measurement(PlantMeasurement { fd: 1.0, xm: 0.0 }),
//! };
//! let mut b = Batch::default();
//! b.push(&encode(&env));
//! b.push(&encode(&env));
//! let parts = split(b.bytes()).unwrap();
//! assert_eq!(parts.len(), 2);
//! assert_eq!(decode(parts[1]).unwrap(), env);
//! ```

use crate::{DecodeError, HEADER_BYTES, MAX_SAMPLE_BYTES, WIRE_VERSION, payload};

/// Two bytes that open every batch ("RB").
pub const BATCH_MAGIC: [u8; 2] = *b"RB";
/// A batch is sent once it holds this many bytes: well inside one Zenoh
/// message of the low-latency transport (no fragmentation) and one UDP
/// datagram.
pub const BATCH_BYTES: usize = 8 * 1024;
/// Largest batch accepted from the wire [bytes]: one full batch plus one
/// largest sample.
pub const MAX_BATCH_BYTES: usize = BATCH_BYTES + MAX_SAMPLE_BYTES + 64;

/// A batch being filled.
#[derive(Debug, Clone)]
pub struct Batch {
    buf: Vec<u8>,
    samples: usize,
}

impl Default for Batch {
    fn default() -> Self {
        let mut buf = Vec::with_capacity(BATCH_BYTES + 1024);
        buf.extend_from_slice(&BATCH_MAGIC);
        buf.extend_from_slice(&WIRE_VERSION.to_le_bytes());
        Self { buf, samples: 0 }
    }
}

impl Batch {
    /// Appends one encoded sample.
    pub fn push(&mut self, sample: &[u8]) {
        // A sample is at most MAX_SAMPLE_BYTES long, so its length fits a u32.
        self.buf
            .extend_from_slice(&(sample.len() as u32).to_le_bytes());
        self.buf.extend_from_slice(sample);
        self.samples += 1;
    }

    /// Samples in the batch.
    pub fn len(&self) -> usize {
        self.samples
    }

    pub fn is_empty(&self) -> bool {
        self.samples == 0
    }

    /// Whether the batch should go out now.
    pub fn is_full(&self) -> bool {
        self.buf.len() >= BATCH_BYTES
    }

    /// The batch as it goes on the wire.
    pub fn bytes(&self) -> &[u8] {
        &self.buf
    }

    /// Empties the batch, keeping its allocation.
    pub fn clear(&mut self) {
        self.buf.truncate(HEADER_BYTES);
        self.samples = 0;
    }
}

/// The samples of a batch from the wire, each still to be [`crate::decode`]d.
/// Checks magic, version, size and that the length prefixes tile the batch.
pub fn split(bytes: &[u8]) -> Result<Vec<&[u8]>, DecodeError> {
    let mut rest = payload(bytes, BATCH_MAGIC, MAX_BATCH_BYTES)?;
    let mut out = Vec::new();
    while !rest.is_empty() {
        let Some((len, tail)) = rest.split_first_chunk::<4>() else {
            return Err(DecodeError::Malformed(format!(
                "batch: {} bytes left, too few for a length",
                rest.len()
            )));
        };
        let len = u32::from_le_bytes(*len) as usize;
        if len > tail.len() {
            return Err(DecodeError::Malformed(format!(
                "batch: a {len}-byte sample with {} bytes left",
                tail.len()
            )));
        }
        let (sample, tail) = tail.split_at(len);
        out.push(sample);
        rest = tail;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Body, Envelope, GroundSample, Header, decode, encode};

    fn sample(k: u64) -> Vec<u8> {
        encode(&Envelope {
            header: Header {
                run: "r".into(),
                publisher: "ground-motion".into(),
                seq: k,
                k,
                t: k as f64 * 2e-4,
                wall_ns: 1 + k,
            },
            body: Body::Ground(GroundSample { ag: k as f64 * 0.5 }),
        })
    }

    #[test]
    fn a_batch_carries_its_samples_in_order_and_fills_at_its_size() {
        let mut b = Batch::default();
        let mut k = 0;
        while !b.is_full() {
            b.push(&sample(k));
            k += 1;
        }
        let one = sample(0).len() + 4;
        assert_eq!(k as usize, (BATCH_BYTES - HEADER_BYTES).div_ceil(one));
        let parts = split(b.bytes()).unwrap();
        assert_eq!(parts.len(), b.len());
        for (i, p) in parts.iter().enumerate() {
            assert_eq!(decode(p).unwrap().header.k, i as u64);
        }
        b.clear();
        assert!(b.is_empty());
        assert_eq!(split(b.bytes()).unwrap().len(), 0);
    }

    #[test]
    fn a_damaged_batch_is_an_error() {
        let mut b = Batch::default();
        b.push(&sample(1));
        b.push(&sample(2));
        let bytes = b.bytes().to_vec();
        // Cut anywhere inside a sample or a length: never a misread sample.
        let ends = [
            HEADER_BYTES,
            HEADER_BYTES + 4 + sample(1).len(),
            bytes.len(),
        ];
        for cut in 0..bytes.len() {
            if !ends.contains(&cut) {
                assert!(split(&bytes[..cut]).is_err(), "cut at {cut} split");
            }
        }
        let mut v = bytes.clone();
        v[2..4].copy_from_slice(&(WIRE_VERSION - 1).to_le_bytes());
        assert_eq!(
            split(&v),
            Err(DecodeError::UnknownVersion {
                found: WIRE_VERSION - 1
            })
        );
        assert!(matches!(split(b"RTxx"), Err(DecodeError::BadMagic(_))));
        assert!(matches!(
            split(&vec![0; MAX_BATCH_BYTES + 1]),
            Err(DecodeError::TooLarge(_))
        ));
    }
}
