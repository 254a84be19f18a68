//! The graph's topology, defined once: the node kinds, the order of one
//! step, the data topics, and which kind publishes and reads each. Launch validation,
//! the executive, the logger, the access-control policy and the `rths`
//! command all read it here, so adding a node kind is a change to this enum
//! and to the node's own crate.
//!
//! ```text
//!  ground-motion ──ground/accel──▶ numerical ──numerical/desired──▶ actuator
//!        ▲                          │   ▲                              │
//!        └──numerical/response──────┤   └──────plant/measurement──┐    │ actuator/command
//!            (lockstep window)      ▼                             │    ▼
//!                                 damper ──damper/command──────▶ plant
//! ```

/// A kind of node; a run has exactly one node of each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum NodeKind {
    /// Plays the ground-motion record, one sample per step.
    GroundMotion,
    /// The numerical substructure: integrates the structure model.
    Numerical,
    /// The tracking controller: desired → commanded actuator motion.
    Actuator,
    /// The physical substructure behind its backend.
    Plant,
    /// The semi-active controller: the damper command.
    Damper,
    /// Records every topic of the run to MCAP.
    Logger,
}

impl NodeKind {
    /// Every kind, in the order reports list them.
    pub const ALL: [NodeKind; 6] = [
        NodeKind::GroundMotion,
        NodeKind::Numerical,
        NodeKind::Actuator,
        NodeKind::Damper,
        NodeKind::Plant,
        NodeKind::Logger,
    ];

    /// The dataflow order of one step, the in-process simulation's: the
    /// ground sample, the structure's desired motion, the actuator command,
    /// the plant's measurement, then the damper command from that
    /// measurement. The logger is not in the loop.
    pub const LOOP: [NodeKind; 5] = [
        NodeKind::GroundMotion,
        NodeKind::Numerical,
        NodeKind::Actuator,
        NodeKind::Plant,
        NodeKind::Damper,
    ];

    /// The name in launch files, keys and commands (`ground-motion`).
    pub const fn name(self) -> &'static str {
        match self {
            NodeKind::GroundMotion => "ground-motion",
            NodeKind::Numerical => "numerical",
            NodeKind::Actuator => "actuator",
            NodeKind::Plant => "plant",
            NodeKind::Damper => "damper",
            NodeKind::Logger => "logger",
        }
    }

    /// Every kind's name, in [`NodeKind::ALL`]'s order.
    pub const NAMES: [&'static str; 6] = {
        let mut names = [""; 6];
        let mut i = 0;
        while i < 6 {
            names[i] = Self::ALL[i].name();
            i += 1;
        }
        names
    };

    pub fn from_name(name: &str) -> Option<NodeKind> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the kind runs the run's steps (paced in realtime, on its
    /// process's executive), unlike the logger.
    pub const fn is_loop(self) -> bool {
        !matches!(self, NodeKind::Logger)
    }

    /// Its place in [`NodeKind::LOOP`].
    pub fn loop_position(self) -> Option<usize> {
        Self::LOOP.iter().position(|k| *k == self)
    }

    /// The data topics it publishes.
    pub const fn publishes(self) -> &'static [Topic] {
        match self {
            NodeKind::GroundMotion => &[Topic::Ground],
            NodeKind::Numerical => &[Topic::Desired, Topic::Response],
            NodeKind::Actuator => &[Topic::Command],
            NodeKind::Plant => &[Topic::Measurement],
            NodeKind::Damper => &[Topic::DamperCommand],
            NodeKind::Logger => &[],
        }
    }

    /// The data topics it may read: the ground-motion player reads the
    /// responses only for its lockstep window, the actuator the measurement
    /// only with an adaptive inverse; the logger takes every topic's log
    /// batches instead.
    pub const fn reads(self) -> &'static [Topic] {
        match self {
            NodeKind::GroundMotion => &[Topic::Response],
            NodeKind::Numerical => &[Topic::Ground, Topic::Measurement],
            NodeKind::Actuator => &[Topic::Desired, Topic::Measurement],
            NodeKind::Plant => &[Topic::Command, Topic::DamperCommand],
            NodeKind::Damper => &[Topic::Response, Topic::Measurement],
            NodeKind::Logger => &Topic::ALL,
        }
    }
}

impl std::fmt::Display for NodeKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The data topics, with the node that publishes each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// Ground acceleration, from `ground-motion`.
    Ground,
    /// Desired damper kinematics, from `numerical`.
    Desired,
    /// Floor responses, from `numerical`.
    Response,
    /// Actuator command, from `actuator`.
    Command,
    /// Measured force and displacement, from `plant`.
    Measurement,
    /// Damper voltage, from `damper`.
    DamperCommand,
}

impl Topic {
    pub const ALL: [Topic; 6] = [
        Topic::Ground,
        Topic::Desired,
        Topic::Response,
        Topic::Command,
        Topic::Measurement,
        Topic::DamperCommand,
    ];

    /// The key suffix after `rths/<run>/`.
    pub fn suffix(self) -> &'static str {
        match self {
            Topic::Ground => "ground/accel",
            Topic::Desired => "numerical/desired",
            Topic::Response => "numerical/response",
            Topic::Command => "actuator/command",
            Topic::Measurement => "plant/measurement",
            Topic::DamperCommand => "damper/command",
        }
    }

    /// The node kind that publishes this topic.
    pub const fn publisher(self) -> NodeKind {
        match self {
            Topic::Ground => NodeKind::GroundMotion,
            Topic::Desired | Topic::Response => NodeKind::Numerical,
            Topic::Command => NodeKind::Actuator,
            Topic::Measurement => NodeKind::Plant,
            Topic::DamperCommand => NodeKind::Damper,
        }
    }

    pub fn from_suffix(s: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.suffix() == s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_has_one_publisher_and_a_reader_in_the_loop() {
        for t in Topic::ALL {
            let publishers: Vec<NodeKind> = NodeKind::ALL
                .into_iter()
                .filter(|k| k.publishes().contains(&t))
                .collect();
            assert_eq!(publishers, [t.publisher()], "{t:?}");
            assert!(
                NodeKind::LOOP.iter().any(|k| k.reads().contains(&t)),
                "nobody in the loop reads {t:?}"
            );
        }
    }

    #[test]
    fn no_node_reads_its_own_topics_and_only_the_logger_is_outside_the_loop() {
        for k in NodeKind::LOOP {
            for t in k.reads() {
                assert_ne!(t.publisher(), k, "{k} reads its own {t:?}");
            }
        }
        assert_eq!(NodeKind::LOOP.len(), NodeKind::ALL.len() - 1);
        assert!(
            NodeKind::ALL
                .iter()
                .all(|k| k.is_loop() == k.loop_position().is_some())
        );
    }

    #[test]
    fn names_round_trip() {
        for k in NodeKind::ALL {
            assert_eq!(NodeKind::from_name(k.name()), Some(k));
        }
        assert_eq!(
            NodeKind::NAMES,
            [
                "ground-motion",
                "numerical",
                "actuator",
                "damper",
                "plant",
                "logger"
            ]
        );
        assert_eq!(NodeKind::from_name("shake-table"), None);
    }
}
