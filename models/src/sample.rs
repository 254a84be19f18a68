//! One row of a run: the measurement-table channels plus the floor
//! velocities, as the in-process simulation and the graph's log give them.

/// One row of a run: the measurement-table channels plus velocities.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Time k·dt [s].
    pub t: f64,
    /// Ground (table) absolute acceleration [m/s²].
    pub ag: f64,
    /// Floor displacements relative to the ground [m].
    pub x: [f64; 3],
    /// Floor velocities relative to the ground [m/s].
    pub v: [f64; 3],
    /// Floor absolute accelerations [m/s²].
    pub a: [f64; 3],
    /// Damper force [N] (resisting floor-1 motion).
    pub fd: f64,
    /// Damper displacement [m] (= x1).
    pub xd: f64,
    /// Damper command voltage [V].
    pub v_cmd: f64,
}

impl Sample {
    /// Column names, in the order of [`Sample::values`].
    pub const COLUMNS: [&'static str; 14] = [
        "t", "ag", "x1", "x2", "x3", "v1", "v2", "v3", "a1", "a2", "a3", "fd", "xd", "v_cmd",
    ];

    /// A recorded channel by its measurement-table name (`x1`…`a3`, `fd`, `xd`).
    pub fn channel(&self, name: &str) -> Option<f64> {
        let mut copy = *self;
        copy.channel_mut(name).map(|v| *v)
    }

    /// The recorded channel `name`, writable.
    pub fn channel_mut(&mut self, name: &str) -> Option<&mut f64> {
        Some(match name {
            "x1" => &mut self.x[0],
            "x2" => &mut self.x[1],
            "x3" => &mut self.x[2],
            "a1" => &mut self.a[0],
            "a2" => &mut self.a[1],
            "a3" => &mut self.a[2],
            "fd" => &mut self.fd,
            "xd" => &mut self.xd,
            _ => return None,
        })
    }

    pub fn values(&self) -> [f64; 14] {
        [
            self.t, self.ag, self.x[0], self.x[1], self.x[2], self.v[0], self.v[1], self.v[2],
            self.a[0], self.a[1], self.a[2], self.fd, self.xd, self.v_cmd,
        ]
    }
}
