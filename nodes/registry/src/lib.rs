//! The one place where rths's node kinds and plant backends are
//! registered ([`registry`]), and the in-process run of a model's graph
//! through them ([`sim::Simulation`]).
//!
//! A node kind of one's own is a crate with a [`rths_graph::Kind`] in it,
//! listed in [`kinds!`] below (or added to a registry at run time with
//! [`rths_graph::Registry::with_kind`]); a plant backend likewise, with its
//! [`rths_graph::Backend`], in [`registry`]. docs/extending.md walks
//! through both.

pub mod sim;

use rths_graph::{DynNode, End, Fault, Local, LocalNode, Registry, Stage};

/// Registers the built-in node kinds, one line each: `Variant =>
/// crate::KIND as crate::NodeType` (the kind's static, and its node's type). Each goes into [`registry`], and the
/// in-process executive steps its nodes by a direct call ([`Builtin`]), so
/// the compiler inlines the steps of a whole loop into one.
macro_rules! kinds {
    ($($variant:ident => $krate:ident::$kind:ident as $ty:ident),* $(,)?) => {
        /// Every built-in node kind.
        pub const KINDS: &[&rths_graph::Kind] = &[$(&$krate::$kind),*];

        /// A node of the in-process executive: a built-in kind's, stepped
        /// by a direct call, or any other as a [`DynNode`].
        pub enum Builtin {
            $($variant(Box<$krate::$ty>),)*
            Other(Box<dyn DynNode>),
        }

        impl Builtin {
            /// The node, as its kind's own type when it is a built-in one.
            pub fn of(node: Box<dyn DynNode>) -> Self {
                $(
                    if node.as_any().is::<$krate::$ty>() {
                        return match node.into_any().downcast::<$krate::$ty>() {
                            Ok(n) => Builtin::$variant(n),
                            Err(_) => unreachable!("the node is a {}", stringify!($ty)),
                        };
                    }
                )*
                Builtin::Other(node)
            }
        }

        impl LocalNode for Builtin {
            #[inline]
            fn step(&mut self, stage: Stage, io: &mut Local<'_>) -> Result<(), Fault> {
                match self {
                    $(Builtin::$variant(n) => rths_graph::Node::step(&mut **n, stage, io),)*
                    Builtin::Other(n) => n.step_local(stage, io),
                }
            }

            fn finish(&mut self, end: &End) -> Option<String> {
                match self {
                    $(Builtin::$variant(n) => rths_graph::Node::finish(&mut **n, end),)*
                    Builtin::Other(n) => n.finish(end),
                }
            }
        }
    };
}

kinds! {
    GroundMotion => rths_node_ground_motion::KIND as Player,
    Numerical => rths_node_numerical::KIND as Numerical,
    Actuator => rths_node_actuator::KIND as Actuator,
    Plant => rths_node_plant::KIND as Plant,
    Damper => rths_node_damper::KIND as Damper,
    WanNumerical => rths_node_wan::NUMERICAL as WanNumerical,
    WanPhysical => rths_node_wan::PHYSICAL as WanPhysical,
}

/// Every node kind and plant backend of this build.
pub fn registry() -> Registry {
    Registry::new(
        KINDS,
        &[&rths_node_plant::SIM, &rths_lab_target::backend::UDP],
    )
}
