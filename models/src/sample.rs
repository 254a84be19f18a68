//! One row of a run: the measurement-table channels plus the floor
//! velocities, as the in-process simulation and the graph's log give them.

pub use crate::floors::{Floors, MAX_FLOORS};

/// The most physical substructures a run couples (the first and up to
/// three more, `[[substructures]]`).
pub const MAX_SUBSTRUCTURES: usize = 4;

/// What a sample records of the substructures after the first: each one's
/// force [N], displacement [m] and command [V], in `[[substructures]]`
/// order (substructure 2 first). Empty for a run of one.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Others {
    n: u8,
    v: [[f64; 3]; MAX_SUBSTRUCTURES - 1],
}

impl Others {
    /// `n` substructures after the first, at rest.
    pub fn zeros(n: usize) -> Self {
        Self {
            n: n.min(MAX_SUBSTRUCTURES - 1) as u8,
            v: [[0.0; 3]; MAX_SUBSTRUCTURES - 1],
        }
    }

    pub fn len(&self) -> usize {
        usize::from(self.n)
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Substructure `i` (0 = the second of the run): [fd, xd, v_cmd].
    pub fn get(&self, i: usize) -> Option<&[f64; 3]> {
        self.v[..self.len()].get(i)
    }

    pub fn get_mut(&mut self, i: usize) -> Option<&mut [f64; 3]> {
        let n = self.len();
        self.v[..n].get_mut(i)
    }
}

/// One row of a run: the measurement-table channels plus velocities.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Time k·dt [s].
    pub t: f64,
    /// Ground (table) absolute acceleration [m/s²].
    pub ag: f64,
    /// Floor displacements relative to the ground [m].
    pub x: Floors,
    /// Floor velocities relative to the ground [m/s].
    pub v: Floors,
    /// Floor absolute accelerations [m/s²].
    pub a: Floors,
    /// Damper force [N] (resisting floor-1 motion).
    pub fd: f64,
    /// Damper displacement [m] (= x1).
    pub xd: f64,
    /// Damper command voltage [V].
    pub v_cmd: f64,
    /// The same of the run's other physical substructures, if any.
    pub others: Others,
}

/// The names of substructure `i`'s (1-based) force, displacement and
/// command channels: `fd`, `xd`, `v_cmd` for the first, `fd_2`, `xd_2`,
/// `v_cmd_2` for the second, …
pub fn device_channels(i: usize) -> [String; 3] {
    if i <= 1 {
        ["fd".into(), "xd".into(), "v_cmd".into()]
    } else {
        [format!("fd_{i}"), format!("xd_{i}"), format!("v_cmd_{i}")]
    }
}

/// SI unit of a measurement-table column (by its name's family: `t`, `ag`,
/// `x1`, `v1`, `a1`, `fd`, `xd`, `v_cmd`, `fd_2`, …); "" when unknown.
pub fn unit(column: &str) -> &'static str {
    if column.starts_with("v_cmd") {
        return "V";
    }
    let family = column.split('_').next().unwrap_or(column);
    match family.trim_end_matches(|c: char| c.is_ascii_digit()) {
        "t" => "s",
        "ag" | "a" => "m/s²",
        "x" | "xd" => "m",
        "v" => "m/s",
        "f" | "fd" => "N",
        _ => "",
    }
}

impl Sample {
    /// Column names of a run of `floors` floors and `substructures`
    /// physical substructures, in the order of [`Sample::values`]: t, ag,
    /// x1…xn, v1…vn, a1…an, fd, xd, v_cmd, then fd_2, xd_2, v_cmd_2, … of
    /// the others.
    pub fn columns(floors: usize, substructures: usize) -> Vec<String> {
        let mut c = vec!["t".to_string(), "ag".to_string()];
        for q in ["x", "v", "a"] {
            c.extend((1..=floors).map(|i| format!("{q}{i}")));
        }
        for i in 1..=substructures.max(1) {
            c.extend(device_channels(i));
        }
        c
    }

    /// The physical substructures it records (at least the first).
    pub fn substructures(&self) -> usize {
        1 + self.others.len()
    }

    /// The number of floors.
    pub fn floors(&self) -> usize {
        self.x.len()
    }

    /// A recorded channel by its measurement-table name (`x1`…, `a1`…,
    /// `fd`, `xd`).
    pub fn channel(&self, name: &str) -> Option<f64> {
        let mut copy = *self;
        copy.channel_mut(name).map(|v| *v)
    }

    /// The recorded channel `name`, writable.
    pub fn channel_mut(&mut self, name: &str) -> Option<&mut f64> {
        match name {
            "fd" => return Some(&mut self.fd),
            "xd" => return Some(&mut self.xd),
            _ => {}
        }
        for (prefix, j) in [("fd_", 0), ("xd_", 1)] {
            if let Some(i) = name.strip_prefix(prefix) {
                let i = i.parse::<usize>().ok()?.checked_sub(2)?;
                return self.others.get_mut(i).map(|d| &mut d[j]);
            }
        }
        let (a, i) = Self::floor_channel(name)?;
        (if a { &mut self.a } else { &mut self.x }).get_mut(i)
    }

    /// A floor channel's name read: `x3` → (false, 2), `a1` → (true, 0)
    /// (acceleration?, 0-based floor); `None` for any other name.
    pub fn floor_channel(name: &str) -> Option<(bool, usize)> {
        let (q, i) = name.split_at_checked(1)?;
        let i = i.parse::<usize>().ok()?.checked_sub(1)?;
        match q {
            "x" => Some((false, i)),
            "a" => Some((true, i)),
            _ => None,
        }
    }

    /// The recorded channels of a run of `floors` floors: x1…xn, a1…an,
    /// fd, xd.
    pub fn channel_names_of(floors: usize) -> Vec<String> {
        (1..=floors)
            .map(|i| format!("x{i}"))
            .chain((1..=floors).map(|i| format!("a{i}")))
            .chain(["fd".to_string(), "xd".to_string()])
            .collect()
    }

    /// This sample's recorded channels ([`Sample::channel_names_of`]).
    pub fn channel_names(&self) -> Vec<String> {
        Self::channel_names_of(self.floors())
    }

    /// Whether `name` is a recorded channel of a run of some number of
    /// floors (`x1`…, `a1`… up to [`MAX_FLOORS`], `fd`, `xd`).
    pub fn is_channel(name: &str) -> bool {
        matches!(name, "fd" | "xd")
            || Self::floor_channel(name).is_some_and(|(_, i)| i < MAX_FLOORS)
    }

    /// The row in [`Sample::columns`] order.
    pub fn values(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(5 + 3 * self.floors() + 3 * self.others.len());
        self.values_into(&mut v);
        v
    }

    /// The row in [`Sample::columns`] order into `out` (cleared first),
    /// reusing its allocation: a run's loop writes every row through one.
    pub fn values_into(&self, out: &mut Vec<f64>) {
        out.clear();
        out.extend([self.t, self.ag]);
        out.extend_from_slice(&self.x);
        out.extend_from_slice(&self.v);
        out.extend_from_slice(&self.a);
        out.extend([self.fd, self.xd, self.v_cmd]);
        for i in 0..self.others.len() {
            out.extend_from_slice(&self.others.v[i]);
        }
    }
}

#[cfg(test)]
mod unit_tests {
    #[test]
    fn each_column_family_has_its_unit() {
        let u: Vec<&str> = [
            "t", "ag", "x2", "v1", "a3", "fd", "xd_2", "v_cmd", "v_cmd_2", "q",
        ]
        .map(super::unit)
        .to_vec();
        assert_eq!(u, ["s", "m/s²", "m", "m/s", "m/s²", "N", "m", "V", "V", ""]);
    }
}
