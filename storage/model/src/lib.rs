//! The 3D Layered Semantic Graph (3DLSG) of SPADE, as plain data.
//!
//! Four layers, top down: [`Layer::Target`] > [`Layer::Level`] > [`Layer::Pose`] >
//! [`Layer::Feature`]. Every node but a Target has a parent in the layer directly above, and the
//! children of one node form that node's *local graph* ([`Scope::Within`]); the Targets form the
//! one global graph ([`Scope::Global`]). Two nodes may be joined by several [`Edge`]s of
//! different [`Relation`]s, and a [`TaskMode`] names the relations a task projects.
//!
//! ```
//! use spade_model::{Edge, EdgeId, Layer, Node, NodeId, Relation, RelationKind, TaskMode};
//!
//! let building = Node::target(NodeId(1), "building-1", "building", [0.0, 0.0, 0.0]);
//! let level = Node::level(NodeId(2), NodeId(1), "level-0", 0, [0.0, 0.0, 0.0]);
//! assert_eq!(level.layer(), Layer::Level);
//! let edge = Edge::new(EdgeId(7), NodeId(2), NodeId(3), Relation::traversable(1.5));
//! assert!(TaskMode::PathFinding.relations().contains(&edge.relation.kind()));
//! assert!(RelationKind::Traversable.allows(Layer::Pose, Layer::Pose));
//! # let _ = building;
//! ```
//!
//! This crate has no I/O: the store (`spade-storage`) persists these types with rkyv, whose
//! format features are pinned once in the workspace manifest.

use std::collections::BTreeMap;
use std::fmt;

use rkyv::{Archive, Deserialize as RkyvDeserialize, Serialize as RkyvSerialize};
use serde::{Deserialize, Serialize};

mod csr;
pub mod read;
mod scope;

pub use csr::{
    ArchivedCsrGraph, CsrGraph, STATUS_BLOCKED, STATUS_NONE, STATUS_TRAVERSABLE, STATUS_UNKNOWN,
    csr_shape_problem, status_code,
};
pub use scope::Scope;

/// Stable id of a node, chosen by the mapping system. `0` is reserved (it encodes the global
/// scope in keys), so valid ids are `1..=u64::MAX`.
#[derive(
    Archive,
    RkyvSerialize,
    RkyvDeserialize,
    Serialize,
    Deserialize,
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
)]
#[serde(transparent)]
pub struct NodeId(pub u64);

/// Stable id of an edge. `0` is reserved, as for [`NodeId`].
#[derive(
    Archive,
    RkyvSerialize,
    RkyvDeserialize,
    Serialize,
    Deserialize,
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
)]
#[serde(transparent)]
pub struct EdgeId(pub u64);

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl fmt::Display for EdgeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// The abstraction layers of the 3DLSG, top down.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[serde(rename_all = "snake_case")]
pub enum Layer {
    /// An inspection target: a building, a car, ... Lives in the global graph.
    Target,
    /// An inspection level of one target; Level-0 is where the robot moves between targets.
    Level,
    /// A view pose the robot can stand at, inside one level.
    Pose,
    /// A semantic feature (window, door, crack) observed from one pose.
    Feature,
}

impl Layer {
    /// All layers, top down.
    pub const ALL: [Layer; 4] = [Layer::Target, Layer::Level, Layer::Pose, Layer::Feature];

    /// The layer a node of this layer must have its parent in; `None` for Targets.
    pub fn parent_layer(self) -> Option<Layer> {
        match self {
            Layer::Target => None,
            Layer::Level => Some(Layer::Target),
            Layer::Pose => Some(Layer::Level),
            Layer::Feature => Some(Layer::Pose),
        }
    }

    /// Lower-case name, as used on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Layer::Target => "target",
            Layer::Level => "level",
            Layer::Pose => "pose",
            Layer::Feature => "feature",
        }
    }

    /// Parses [`Layer::as_str`]'s names (case-insensitive).
    pub fn from_name(name: &str) -> Option<Layer> {
        Layer::ALL
            .into_iter()
            .find(|layer| layer.as_str().eq_ignore_ascii_case(name))
    }
}

impl fmt::Display for Layer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How far the inspection of a target has got.
#[derive(
    Archive,
    RkyvSerialize,
    RkyvDeserialize,
    Serialize,
    Deserialize,
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
)]
#[serde(rename_all = "snake_case")]
pub enum InspectionStatus {
    /// Registered, not inspected yet.
    Pending,
    /// Some levels are covered.
    InProgress,
    /// Every level is covered.
    Inspected,
}

/// The fields that only nodes of one layer have; the variant decides the node's [`Layer`].
#[derive(
    Archive, RkyvSerialize, RkyvDeserialize, Serialize, Deserialize, Clone, Debug, PartialEq,
)]
#[serde(rename_all = "snake_case", tag = "layer")]
pub enum LayerFields {
    /// A Target: its inspection status and the Level the robot enters and leaves it through
    /// (Level-0 in the paper), designated when the graph is built.
    Target {
        /// Inspection progress.
        inspection: InspectionStatus,
        /// The designated transition level: a Level child of this target.
        transition_level: Option<NodeId>,
    },
    /// A Level: its index, 0 being the ground level the robot moves between targets on.
    Level {
        /// Level index, 0 = ground.
        index: i32,
    },
    /// A view pose: its heading.
    Pose {
        /// Heading in radians, map frame, about +z.
        yaw_rad: f64,
    },
    /// A semantic feature.
    Feature,
}

impl LayerFields {
    /// The layer these fields belong to.
    pub fn layer(&self) -> Layer {
        match self {
            LayerFields::Target { .. } => Layer::Target,
            LayerFields::Level { .. } => Layer::Level,
            LayerFields::Pose { .. } => Layer::Pose,
            LayerFields::Feature => Layer::Feature,
        }
    }
}

/// A free-form typed attribute value.
#[derive(
    Archive, RkyvSerialize, RkyvDeserialize, Serialize, Deserialize, Clone, Debug, PartialEq,
)]
#[serde(rename_all = "snake_case")]
pub enum AttrValue {
    /// A flag.
    Bool(bool),
    /// An integer.
    Int(i64),
    /// A real number; must be finite.
    Float(f64),
    /// Text.
    Text(String),
    /// A vector of reals (a colour, a bounding box, ...); every element finite.
    Vector(Vec<f64>),
}

/// A node of the 3DLSG.
#[derive(
    Archive, RkyvSerialize, RkyvDeserialize, Serialize, Deserialize, Clone, Debug, PartialEq,
)]
pub struct Node {
    /// Stable id.
    pub id: NodeId,
    /// The node whose local graph this node belongs to; `None` exactly for Targets.
    pub parent: Option<NodeId>,
    /// Name, unique among the node's siblings (the Targets are siblings of each other).
    pub name: String,
    /// Semantic class (`building`, `car`, `window`, ...).
    pub class: String,
    /// Position in metres, map frame, z up.
    pub position: [f64; 3],
    /// Layer-specific fields; they decide the layer.
    pub fields: LayerFields,
    /// Free-form typed attributes, sorted by key.
    pub attributes: BTreeMap<String, AttrValue>,
}

impl Node {
    /// The node's layer, decided by its [`LayerFields`].
    pub fn layer(&self) -> Layer {
        self.fields.layer()
    }

    /// The scope of the local graph this node is a member of.
    pub fn member_of(&self) -> Scope {
        match self.parent {
            Some(parent) => Scope::Within(parent),
            None => Scope::Global,
        }
    }

    /// A Target, pending inspection, with no transition level yet.
    pub fn target(id: NodeId, name: &str, class: &str, position: [f64; 3]) -> Node {
        Node::with_fields(
            id,
            None,
            name,
            class,
            position,
            LayerFields::Target {
                inspection: InspectionStatus::Pending,
                transition_level: None,
            },
        )
    }

    /// A Level of `target` with the given index (class `level`).
    pub fn level(id: NodeId, target: NodeId, name: &str, index: i32, position: [f64; 3]) -> Node {
        Node::with_fields(
            id,
            Some(target),
            name,
            "level",
            position,
            LayerFields::Level { index },
        )
    }

    /// A view Pose of `level` (class `view_pose`).
    pub fn pose(id: NodeId, level: NodeId, name: &str, position: [f64; 3], yaw_rad: f64) -> Node {
        Node::with_fields(
            id,
            Some(level),
            name,
            "view_pose",
            position,
            LayerFields::Pose { yaw_rad },
        )
    }

    /// A Feature observed from `pose`.
    pub fn feature(id: NodeId, pose: NodeId, name: &str, class: &str, position: [f64; 3]) -> Node {
        Node::with_fields(id, Some(pose), name, class, position, LayerFields::Feature)
    }

    /// A node with explicit layer fields and no attributes.
    pub fn with_fields(
        id: NodeId,
        parent: Option<NodeId>,
        name: &str,
        class: &str,
        position: [f64; 3],
        fields: LayerFields,
    ) -> Node {
        Node {
            id,
            parent,
            name: name.to_owned(),
            class: class.to_owned(),
            position,
            fields,
            attributes: BTreeMap::new(),
        }
    }

    /// Adds a free-form attribute.
    pub fn with_attribute(mut self, key: &str, value: AttrValue) -> Node {
        self.attributes.insert(key.to_owned(), value);
        self
    }
}

/// Whether a robot may currently use a traversable edge.
#[derive(
    Archive,
    RkyvSerialize,
    RkyvDeserialize,
    Serialize,
    Deserialize,
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
)]
#[serde(rename_all = "snake_case")]
pub enum TraversalStatus {
    /// Known to be passable.
    Traversable,
    /// Known to be obstructed: planners never use it.
    Blocked,
    /// Not observed recently.
    Unknown,
}

/// What a symbolic edge states.
#[derive(
    Archive,
    RkyvSerialize,
    RkyvDeserialize,
    Serialize,
    Deserialize,
    Clone,
    Debug,
    PartialEq,
    Eq,
    Hash,
)]
#[serde(rename_all = "snake_case")]
pub enum SymbolicKind {
    /// The structural parent-child link of the layers.
    ParentChild,
    /// One is part of the other.
    PartOf,
    /// Both have the same semantic class.
    SameClass,
    /// The two are next to each other.
    Adjacent,
    /// Any other statement, named by the mapping system.
    Custom(String),
}

/// An edge's relation and its relation-specific attributes.
#[derive(
    Archive, RkyvSerialize, RkyvDeserialize, Serialize, Deserialize, Clone, Debug, PartialEq,
)]
#[serde(rename_all = "snake_case", tag = "relation")]
pub enum Relation {
    /// A symbolic statement (scene understanding).
    Symbolic {
        /// What it states.
        kind: SymbolicKind,
    },
    /// The robot can move between the two nodes (path finding).
    Traversable {
        /// Traversal cost `w_t >= 0`, metres-equivalent.
        cost: f64,
        /// Current status; Blocked edges are never planned over.
        status: TraversalStatus,
    },
    /// One node observes the other (anomaly detection, scene understanding).
    Observational {
        /// Detection confidence `gamma` in `[0, 1]`.
        confidence: f64,
        /// Distance to the observed node `w_o >= 0`, metres.
        distance: f64,
    },
}

impl Relation {
    /// A traversable relation with status Traversable.
    pub fn traversable(cost: f64) -> Relation {
        Relation::Traversable {
            cost,
            status: TraversalStatus::Traversable,
        }
    }

    /// The relation's kind, the part that keys the projection index.
    pub fn kind(&self) -> RelationKind {
        match self {
            Relation::Symbolic { .. } => RelationKind::Symbolic,
            Relation::Traversable { .. } => RelationKind::Traversable,
            Relation::Observational { .. } => RelationKind::Observational,
        }
    }

    /// The weight a search over this relation uses: traversal cost, observed distance, or 0.
    pub fn weight(&self) -> f64 {
        match self {
            Relation::Symbolic { .. } => 0.0,
            Relation::Traversable { cost, .. } => *cost,
            Relation::Observational { distance, .. } => *distance,
        }
    }
}

/// The kinds of relation, each with a stable one-byte code used in keys.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[serde(rename_all = "snake_case")]
pub enum RelationKind {
    /// [`Relation::Symbolic`].
    Symbolic,
    /// [`Relation::Traversable`].
    Traversable,
    /// [`Relation::Observational`].
    Observational,
}

impl RelationKind {
    /// All kinds, in code order.
    pub const ALL: [RelationKind; 3] = [
        RelationKind::Symbolic,
        RelationKind::Traversable,
        RelationKind::Observational,
    ];

    /// The stable code of this kind in keys. Codes are never reused.
    pub fn code(self) -> u8 {
        match self {
            RelationKind::Symbolic => 1,
            RelationKind::Traversable => 2,
            RelationKind::Observational => 3,
        }
    }

    /// The kind with this code.
    pub fn from_code(code: u8) -> Option<RelationKind> {
        RelationKind::ALL
            .into_iter()
            .find(|kind| kind.code() == code)
    }

    /// Lower-case name, as used in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            RelationKind::Symbolic => "symbolic",
            RelationKind::Traversable => "traversable",
            RelationKind::Observational => "observational",
        }
    }

    /// Whether an edge of this kind may join a node of layer `a` and one of layer `b` (in
    /// either order).
    ///
    /// Traversable edges join places the robot can stand at or pass: Targets, Levels and Poses,
    /// each with its own layer. Observational edges join an observer (a Pose, or a Target seen
    /// from another) with what it observes. Symbolic statements may join any two nodes.
    pub fn allows(self, a: Layer, b: Layer) -> bool {
        let (low, high) = if a <= b { (a, b) } else { (b, a) };
        match self {
            RelationKind::Symbolic => true,
            RelationKind::Traversable => low == high && low != Layer::Feature,
            RelationKind::Observational => matches!(
                (low, high),
                (Layer::Target, Layer::Target)
                    | (Layer::Pose, Layer::Feature)
                    | (Layer::Target, Layer::Pose)
                    | (Layer::Target, Layer::Feature)
            ),
        }
    }
}

impl fmt::Display for RelationKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A task a robot plans for; it names the relations whose edges that task needs.
///
/// Adding a mode is adding a variant here and its relations below; the store projects any mode
/// by its relations, and the planner only ever asks for [`TaskMode::PathFinding`].
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[serde(rename_all = "snake_case")]
pub enum TaskMode {
    /// Routes for the robot: traversable edges.
    PathFinding,
    /// What was seen, from where and how surely: observational edges.
    AnomalyDetection,
    /// What the scene is made of: symbolic and observational edges.
    SceneUnderstanding,
}

impl TaskMode {
    /// All modes.
    pub const ALL: [TaskMode; 3] = [
        TaskMode::PathFinding,
        TaskMode::AnomalyDetection,
        TaskMode::SceneUnderstanding,
    ];

    /// The relations this mode projects, in code order.
    pub fn relations(self) -> &'static [RelationKind] {
        match self {
            TaskMode::PathFinding => &[RelationKind::Traversable],
            TaskMode::AnomalyDetection => &[RelationKind::Observational],
            TaskMode::SceneUnderstanding => &[RelationKind::Symbolic, RelationKind::Observational],
        }
    }

    /// The stable code of this mode in keys.
    pub fn code(self) -> u8 {
        match self {
            TaskMode::PathFinding => 1,
            TaskMode::AnomalyDetection => 2,
            TaskMode::SceneUnderstanding => 3,
        }
    }

    /// Lower-case name, as used on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            TaskMode::PathFinding => "path_finding",
            TaskMode::AnomalyDetection => "anomaly_detection",
            TaskMode::SceneUnderstanding => "scene_understanding",
        }
    }
}

impl fmt::Display for TaskMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An edge of one relation between two nodes. Edges are undirected for planning: `src` and
/// `dst` keep the order the mapping system gave (for an observation, observer first).
#[derive(
    Archive, RkyvSerialize, RkyvDeserialize, Serialize, Deserialize, Clone, Debug, PartialEq,
)]
pub struct Edge {
    /// Stable id.
    pub id: EdgeId,
    /// One end (the observer, for an observation).
    pub src: NodeId,
    /// The other end.
    pub dst: NodeId,
    /// The relation and its attributes.
    pub relation: Relation,
    /// Free-form typed attributes, sorted by key (an imported map's edge metadata: Hydra's
    /// obstacle clearance, a way type, the source system's ids). Added in schema version 7.
    #[serde(default)]
    pub attributes: BTreeMap<String, AttrValue>,
}

impl Edge {
    /// An edge without attributes.
    pub fn new(id: EdgeId, src: NodeId, dst: NodeId, relation: Relation) -> Edge {
        Edge {
            id,
            src,
            dst,
            relation,
            attributes: BTreeMap::new(),
        }
    }

    /// Adds a free-form attribute.
    pub fn with_attribute(mut self, key: &str, value: AttrValue) -> Edge {
        self.attributes.insert(key.to_owned(), value);
        self
    }

    /// The end that is not `node`, if `node` is an end.
    pub fn other_end(&self, node: NodeId) -> Option<NodeId> {
        if self.src == node {
            Some(self.dst)
        } else if self.dst == node {
            Some(self.src)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relation_codes_round_trip_and_are_distinct() {
        for kind in RelationKind::ALL {
            assert_eq!(RelationKind::from_code(kind.code()), Some(kind));
        }
        assert_eq!(RelationKind::from_code(0), None);
    }

    #[test]
    fn traversable_edges_stay_within_one_layer_and_never_touch_features() {
        assert!(RelationKind::Traversable.allows(Layer::Target, Layer::Target));
        assert!(!RelationKind::Traversable.allows(Layer::Target, Layer::Level));
        assert!(!RelationKind::Traversable.allows(Layer::Feature, Layer::Feature));
        assert!(RelationKind::Observational.allows(Layer::Feature, Layer::Pose));
        assert!(!RelationKind::Observational.allows(Layer::Level, Layer::Level));
    }

    #[test]
    fn path_finding_projects_only_traversable_edges() {
        assert_eq!(
            TaskMode::PathFinding.relations(),
            &[RelationKind::Traversable]
        );
    }

    #[test]
    fn layer_names_parse_back() {
        for layer in Layer::ALL {
            assert_eq!(Layer::from_name(layer.as_str()), Some(layer));
        }
        assert_eq!(Layer::from_name("POSE"), Some(Layer::Pose));
        assert_eq!(Layer::from_name("room"), None);
    }
}
