//! A step's samples as one row of the measurement table: the graph's log
//! and the in-process run make their rows here alike.

use rths_models::sample::{Others, Sample};

use crate::{DamperCommand, PlantMeasurement, Response};

/// One physical substructure's part of a row: its measured force [N] and
/// displacement [m], and its damper command [V] (none: 0 V).
pub fn device(m: &PlantMeasurement, c: Option<&DamperCommand>) -> [f64; 3] {
    [m.fd, m.xm, c.map_or(0.0, |c| c.v)]
}

/// Writes the row of a step at time `t` [s] into `s`: the floor responses
/// (with the ground acceleration), and each physical substructure's part
/// (`devices(i)`, [`device`]) for the `n` substructures, first one first.
#[inline]
pub fn fill(
    s: &mut Sample,
    t: f64,
    response: &Response,
    n: usize,
    devices: impl Fn(usize) -> [f64; 3],
) {
    s.t = t;
    s.ag = response.ag;
    // Floor by floor, as the numerical node wrote them: a copy of the
    // whole array would wait for those stores to drain.
    let floors = response.x.len();
    s.x.set_from_fn(floors, |i| response.x[i]);
    s.v.set_from_fn(floors, |i| response.v[i]);
    s.a.set_from_fn(floors, |i| response.a[i]);
    [s.fd, s.xd, s.v_cmd] = devices(0);
    if s.others.len() + 1 != n {
        s.others = Others::zeros(n.saturating_sub(1));
    }
    for i in 1..n {
        if let Some(o) = s.others.get_mut(i - 1) {
            *o = devices(i);
        }
    }
}

/// The row of a step ([`fill`]) from its samples.
pub fn row(
    t: f64,
    response: &Response,
    devices: &[(PlantMeasurement, Option<DamperCommand>)],
) -> Sample {
    let mut s = Sample::default();
    fill(&mut s, t, response, devices.len().max(1), |i| {
        devices
            .get(i)
            .map_or([0.0; 3], |(m, c)| device(m, c.as_ref()))
    });
    s
}
