//! Per-floor values (displacements, velocities, accelerations) of a
//! structure of any number of floors up to [`MAX_FLOORS`], in a fixed-size
//! array so a sample stays `Copy` and allocation-free on the hot path. It
//! reads as a slice of its floors (`x[0]`, `x.iter()`, `x.len()`), and is
//! encoded as the sequence of its floors' values: `[x1, x2, x3]` in the run
//! log's JSON, length-prefixed on the wire.

use serde::{Deserialize, Deserializer, Serialize, Serializer, de};

/// The most floors a sample carries.
pub const MAX_FLOORS: usize = 8;

/// One value per floor, floor 1 first.
#[derive(Clone, Copy, PartialEq)]
pub struct Floors {
    n: u8,
    v: [f64; MAX_FLOORS],
}

impl Serialize for Floors {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

impl<'de> Deserialize<'de> for Floors {
    /// More than [`MAX_FLOORS`] values is malformed, not a panic.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> de::Visitor<'de> for Visit {
            type Value = Floors;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "a sequence of at most {MAX_FLOORS} floor values")
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<Floors, A::Error> {
                let mut f = Floors::zeros(0);
                while let Some(x) = seq.next_element::<f64>()? {
                    if f.len() == MAX_FLOORS {
                        return Err(de::Error::invalid_length(MAX_FLOORS + 1, &self));
                    }
                    f.v[f.len()] = x;
                    f.n += 1;
                }
                Ok(f)
            }
        }
        d.deserialize_seq(Visit)
    }
}

impl Floors {
    /// `n` zeros; `n` ≤ [`MAX_FLOORS`] (more is clamped: the structure's
    /// size is checked where it is built).
    #[inline]
    pub fn zeros(n: usize) -> Self {
        Self {
            n: n.min(MAX_FLOORS) as u8,
            v: [0.0; MAX_FLOORS],
        }
    }

    /// `f(i)` for floors i = 0…n−1 (`n` clamped to [`MAX_FLOORS`]): a fixed
    /// number of lanes, no copy of a runtime length (the hot path's form).
    #[inline]
    pub fn from_fn(n: usize, f: impl Fn(usize) -> f64) -> Self {
        let n = n.min(MAX_FLOORS);
        Self {
            n: n as u8,
            v: std::array::from_fn(|i| if i < n { f(i) } else { 0.0 }),
        }
    }

    /// Sets it to `f(i)` for floors i = 0…n−1, in place ([`Floors::from_fn`]).
    #[inline]
    pub fn set_from_fn(&mut self, n: usize, f: impl Fn(usize) -> f64) {
        let n = n.min(MAX_FLOORS);
        self.n = n as u8;
        for (i, v) in self.v.iter_mut().enumerate() {
            *v = if i < n { f(i) } else { 0.0 };
        }
    }

    /// The first [`MAX_FLOORS`] values of `values`.
    #[inline]
    pub fn from_slice(values: &[f64]) -> Self {
        Self::from_fn(values.len(), |i| values[i])
    }
}

impl Default for Floors {
    /// The seed's three floors at rest.
    #[inline]
    fn default() -> Self {
        Self::zeros(3)
    }
}

impl std::ops::Deref for Floors {
    type Target = [f64];
    #[inline]
    fn deref(&self) -> &[f64] {
        &self.v[..usize::from(self.n)]
    }
}

impl std::ops::DerefMut for Floors {
    #[inline]
    fn deref_mut(&mut self) -> &mut [f64] {
        &mut self.v[..usize::from(self.n)]
    }
}

impl<'a> IntoIterator for &'a Floors {
    type Item = &'a f64;
    type IntoIter = std::slice::Iter<'a, f64>;
    #[inline]
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl IntoIterator for Floors {
    type Item = f64;
    type IntoIter = std::iter::Take<std::array::IntoIter<f64, MAX_FLOORS>>;
    #[inline]
    fn into_iter(self) -> Self::IntoIter {
        self.v.into_iter().take(usize::from(self.n))
    }
}

impl std::fmt::Debug for Floors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl From<[f64; 3]> for Floors {
    #[inline]
    fn from(v: [f64; 3]) -> Self {
        Self::from_slice(&v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_as_its_floors_and_serializes_as_their_sequence() {
        let f = Floors::from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(f.len(), 5);
        assert_eq!(f[4], 5.0);
        assert_eq!(f.iter().sum::<f64>(), 15.0);
        let nine: Result<Floors, _> = serde_json::from_str("[0,0,0,0,0,0,0,0,0]");
        assert!(nine.is_err(), "more than MAX_FLOORS values is malformed");
        assert_eq!(
            serde_json::to_string(&Floors::from([1.0, 2.0, 3.0])).unwrap(),
            "[1.0,2.0,3.0]"
        );
    }
}
