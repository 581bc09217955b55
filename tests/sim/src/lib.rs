//! Procedural cities: deterministic, seeded 3D Layered Semantic Graphs of any size.
//!
//! A city is a roughly square street grid of blocks [`BLOCK_SPACING_M`] apart, one inspection
//! target (building, car, tree, kiosk, bridge) per block, placed with a small seeded jitter.
//! Each target has levels [`LEVEL_HEIGHT_M`] apart, each level a ring of view poses around the
//! target, each pose 2-4 features it observes: about 100 nodes per target on average, so
//! 10,000 targets make about a million nodes. The edges make the graph multi-domain as in the
//! SPADE paper:
//!
//! * **Traversable**: pose rings (plus chords) inside every level; pose-0 of each level to
//!   pose-0 of the level below, summarised by a Level-Level edge; the facing Level-0 poses of
//!   grid-neighbouring targets, summarised by a Target-Target edge. The targets are connected.
//! * **Observational**: every pose observes its features; every target observes the targets of
//!   the surrounding blocks (the 8-neighbourhood).
//! * **Symbolic**: parent-child for every parent-child pair.
//! * **Extras** ([`CityConfig::extra_edges`] = `K`): for every traversable edge, exactly `K`
//!   more edges between the same two nodes, so of the same local graph: Observational in the
//!   target graph, Symbolic (Adjacent or SameClass) everywhere else. They let a benchmark grow
//!   the edges of other domains without touching the traversable ones.
//!
//! Missions ([`mission`], [`robot`]): a simulated robot follows its route at a set speed in
//! fixed time steps through a city with hidden obstructions it perceives only within sensor
//! range, to a sequence of goals, replanning with SPADE's local-first cascade
//! ([`Strategy::Spade`]) or the decoupled global baseline ([`Strategy::Global`]); every
//! planning event is logged with its time step ([`run_mission`]).
//!
//! The same config gives the same city, bit for bit. The extras draw from their own random
//! stream, so the nodes and every non-extra edge do not depend on `K` (only edge ids shift):
//! cities that differ only in `K` have the same geometry and the same routes.
//!
//! Node ids and edge ids start at 1 and follow generation order: the node with id `i` is
//! `city.nodes[i - 1]`, and every parent comes before its children (target by target: the
//! target, then per level the level, and per pose the pose and its features).
//!
//! ```
//! use spade_model::{Layer, RelationKind};
//! use spade_sim::{City, CityConfig};
//!
//! let config = CityConfig { targets: 9, seed: 7, extra_edges: 2 };
//! let city = City::generate(&config);
//! let counts = city.counts();
//! assert_eq!(counts.nodes_in(Layer::Target), 9);
//! assert_eq!(counts.total_nodes(), city.nodes.len());
//! assert!(counts.edges_of(RelationKind::Traversable) > 0);
//! assert_eq!(City::generate(&config), city);
//! ```

mod irregular;
pub mod mission;
pub mod robot;
pub mod truth;

pub use irregular::IrregularConfig;

pub use mission::{
    EVENT_KINDS, GoalOutcome, GoalReport, HiddenObstruction, MissionConfig, MissionEvent,
    MissionReport, MissionSummary, Placement, SimError, Strategy, UnknownStrategy,
    place_obstructions, run_mission,
};
pub use robot::SimRobot;
pub use truth::TrueMap;

use std::f64::consts::TAU;
use std::fmt;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_model::{
    Edge, EdgeId, InspectionStatus, Layer, LayerFields, Node, NodeId, Relation, RelationKind,
    SymbolicKind,
};

/// Distance between the centres of neighbouring blocks of the street grid, metres.
pub const BLOCK_SPACING_M: f64 = 40.0;
/// Height between two levels of a target, metres.
pub const LEVEL_HEIGHT_M: f64 = 3.0;
/// Height of a view pose above its level, metres.
pub const POSE_HEIGHT_M: f64 = 1.5;
/// Largest offset of a target from its block centre, per axis, metres.
const JITTER_M: f64 = 4.0;
/// What a level change costs on top of its length (stairs are slower than flat ground).
const LEVEL_CHANGE_PENALTY_M: f64 = 0.5;
/// The random stream the extra edges draw from, apart from the one of the geometry.
const EXTRA_EDGE_STREAM: u64 = 1;

/// What a city looks like.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct CityConfig {
    /// Number of inspection targets (one per grid block).
    pub targets: usize,
    /// Seed of every random choice.
    pub seed: u64,
    /// Extra non-traversable edges per traversable edge (`K`), in the same local graph.
    pub extra_edges: u32,
}

/// A generated city: nodes with every parent before its children, and edges between them.
#[derive(Clone, Debug, PartialEq)]
pub struct City {
    /// The nodes; the node with id `i` is at index `i - 1`.
    pub nodes: Vec<Node>,
    /// The edges; the edge with id `i` is at index `i - 1`.
    pub edges: Vec<Edge>,
    /// The config the city was generated from.
    pub config: CityConfig,
}

/// How many nodes per layer and edges per relation a city has.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct CityCounts {
    /// Nodes per layer, in [`Layer::ALL`] order: target, level, pose, feature.
    pub nodes: [usize; 4],
    /// Edges per relation, in [`RelationKind::ALL`] order: symbolic, traversable, observational.
    pub edges: [usize; 3],
}

impl CityCounts {
    /// Nodes of `layer`.
    pub fn nodes_in(&self, layer: Layer) -> usize {
        self.nodes[layer_slot(layer)]
    }

    /// Edges of relation `kind`.
    pub fn edges_of(&self, kind: RelationKind) -> usize {
        self.edges[relation_slot(kind)]
    }

    /// All nodes.
    pub fn total_nodes(&self) -> usize {
        self.nodes.iter().sum()
    }

    /// All edges.
    pub fn total_edges(&self) -> usize {
        self.edges.iter().sum()
    }
}

impl fmt::Display for CityCounts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} nodes (", self.total_nodes())?;
        for (i, layer) in Layer::ALL.into_iter().enumerate() {
            let sep = if i == 0 { "" } else { ", " };
            write!(f, "{sep}{layer} {}", self.nodes_in(layer))?;
        }
        write!(f, "), {} edges (", self.total_edges())?;
        for (i, kind) in RelationKind::ALL.into_iter().enumerate() {
            let sep = if i == 0 { "" } else { ", " };
            write!(f, "{sep}{kind} {}", self.edges_of(kind))?;
        }
        f.write_str(")")
    }
}

fn layer_slot(layer: Layer) -> usize {
    match layer {
        Layer::Target => 0,
        Layer::Level => 1,
        Layer::Pose => 2,
        Layer::Feature => 3,
    }
}

fn relation_slot(kind: RelationKind) -> usize {
    match kind {
        RelationKind::Symbolic => 0,
        RelationKind::Traversable => 1,
        RelationKind::Observational => 2,
    }
}

impl City {
    /// Generates the city `config` describes. Deterministic: the same config, the same city.
    pub fn generate(config: &CityConfig) -> City {
        let mut builder = Builder::new(config);
        let side = grid_side(config.targets);
        let mut placed = Vec::with_capacity(config.targets);
        for index in 0..config.targets {
            let cell = (index % side, index / side);
            placed.push(builder.target(cell));
        }
        for (index, target) in placed.iter().enumerate() {
            let (col, row) = target.cell;
            // Right and up neighbours: every row is a chain, every column too, and the last
            // (partial) row hangs off the full row below it, so the targets are connected.
            if col + 1 < side
                && let Some(right) = placed.get(index + 1)
            {
                builder.join_targets(target, right);
            }
            if let Some(up) = placed.get(index + side) {
                builder.join_targets(target, up);
            }
            // Observations of the surrounding blocks, each pair once, lower id observing.
            for (dcol, drow) in [(1_isize, 0_usize), (-1, 1), (0, 1), (1, 1)] {
                let Some(other_col) = col.checked_add_signed(dcol).filter(|c| *c < side) else {
                    continue;
                };
                let other = (row + drow) * side + other_col;
                if let Some(other) = placed.get(other) {
                    builder.observe_target(target, other);
                }
            }
        }
        City {
            nodes: builder.nodes,
            edges: builder.edges,
            config: *config,
        }
    }

    /// How many nodes per layer and edges per relation the city has.
    pub fn counts(&self) -> CityCounts {
        let mut counts = CityCounts::default();
        for node in &self.nodes {
            counts.nodes[layer_slot(node.layer())] += 1;
        }
        for edge in &self.edges {
            counts.edges[relation_slot(edge.relation.kind())] += 1;
        }
        counts
    }
}

/// The side of the smallest square grid that holds `targets` blocks (at least 1).
fn grid_side(targets: usize) -> usize {
    let side = targets.isqrt();
    if side.saturating_mul(side) < targets {
        side + 1
    } else {
        side.max(1)
    }
}

/// A class of target and how its instances are shaped.
struct TargetClass {
    name: &'static str,
    /// Relative frequency among the targets.
    weight: u32,
    /// Levels, inclusive range; at least 1.
    levels: (i32, i32),
    /// View poses per level, inclusive range; at least 4 (a ring with chords).
    poses_per_level: (usize, usize),
    /// Radius of the pose ring around the target centre, metres.
    ring_radius_m: (f64, f64),
    /// Features per pose, inclusive range.
    features_per_pose: (usize, usize),
    /// Classes of the features of this target.
    feature_classes: &'static [&'static str],
}

/// The target classes of a city. On average a target has about 2.7 levels, 24 poses and 73
/// features: 100 nodes, so 10,000 targets make about a million nodes. Without extras a city
/// has about 2.1 edges per node, 0.36 of them traversable (so each unit of `K` adds 0.36).
const TARGET_CLASSES: [TargetClass; 5] = [
    TargetClass {
        name: "building",
        weight: 45,
        levels: (3, 5),
        poses_per_level: (8, 10),
        ring_radius_m: (8.0, 10.0),
        features_per_pose: (2, 4),
        feature_classes: &["window", "door", "crack", "balcony"],
    },
    TargetClass {
        name: "car",
        weight: 20,
        levels: (1, 1),
        poses_per_level: (8, 10),
        ring_radius_m: (5.0, 6.5),
        features_per_pose: (2, 4),
        feature_classes: &["wheel", "door", "windshield", "dent"],
    },
    TargetClass {
        name: "tree",
        weight: 10,
        levels: (1, 2),
        poses_per_level: (6, 8),
        ring_radius_m: (6.0, 7.5),
        features_per_pose: (2, 3),
        feature_classes: &["trunk", "canopy", "branch"],
    },
    TargetClass {
        name: "kiosk",
        weight: 15,
        levels: (1, 2),
        poses_per_level: (8, 10),
        ring_radius_m: (6.0, 7.0),
        features_per_pose: (2, 4),
        feature_classes: &["window", "door", "sign", "awning"],
    },
    TargetClass {
        name: "bridge",
        weight: 10,
        levels: (2, 4),
        poses_per_level: (10, 12),
        ring_radius_m: (9.0, 10.0),
        features_per_pose: (2, 4),
        feature_classes: &["pillar", "deck", "railing", "crack"],
    },
];

/// A generated target, as far as joining it to its neighbours needs.
struct PlacedTarget {
    id: NodeId,
    centre: [f64; 3],
    cell: (usize, usize),
    /// The view poses of Level-0, with their positions.
    ground_poses: Vec<(NodeId, [f64; 3])>,
}

/// The local graph an extra edge goes to, which decides its relation.
#[derive(Clone, Copy)]
enum ExtraDomain {
    /// Pose, level and crossing graphs: Symbolic.
    Symbolic,
    /// The target graph: Observational, at this distance.
    Observational { distance_m: f64 },
}

struct Builder {
    rng: ChaCha8Rng,
    extra_rng: ChaCha8Rng,
    extra_edges: u32,
    class_counters: [usize; TARGET_CLASSES.len()],
    nodes: Vec<Node>,
    edges: Vec<Edge>,
}

impl Builder {
    fn new(config: &CityConfig) -> Builder {
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mut extra_rng = rng.clone();
        extra_rng.set_stream(EXTRA_EDGE_STREAM);
        // Capacities from the averages of TARGET_CLASSES with a few percent of headroom, so
        // that a big city does not regrow: 100.7 nodes per target, 2.11 edges per node and
        // 0.36 more per unit of `K`.
        let nodes = config.targets.saturating_mul(103);
        let extra = usize::try_from(config.extra_edges).unwrap_or(usize::MAX);
        let edges = nodes.saturating_mul(extra.saturating_mul(37).saturating_add(216)) / 100;
        Builder {
            rng,
            extra_rng,
            extra_edges: config.extra_edges,
            class_counters: [0; TARGET_CLASSES.len()],
            nodes: Vec::with_capacity(nodes),
            edges: Vec::with_capacity(edges),
        }
    }

    fn next_node_id(&self) -> NodeId {
        NodeId(self.nodes.len() as u64 + 1)
    }

    fn push_node(&mut self, node: Node) -> NodeId {
        debug_assert_eq!(node.id, self.next_node_id());
        let id = node.id;
        self.nodes.push(node);
        id
    }

    fn push_edge(&mut self, src: NodeId, dst: NodeId, relation: Relation) {
        let id = EdgeId(self.edges.len() as u64 + 1);
        self.edges.push(Edge::new(id, src, dst, relation));
    }

    fn parent_child(&mut self, parent: NodeId, child: NodeId) {
        let kind = SymbolicKind::ParentChild;
        self.push_edge(parent, child, Relation::Symbolic { kind });
    }

    /// A traversable edge and its `K` extras between the same two nodes.
    fn traversable(&mut self, src: NodeId, dst: NodeId, cost_m: f64, extra: ExtraDomain) {
        self.push_edge(src, dst, Relation::traversable(cost_m));
        for _ in 0..self.extra_edges {
            let relation = match extra {
                ExtraDomain::Symbolic => {
                    let kind = if self.extra_rng.random_bool(0.5) {
                        SymbolicKind::Adjacent
                    } else {
                        SymbolicKind::SameClass
                    };
                    Relation::Symbolic { kind }
                }
                ExtraDomain::Observational { distance_m } => Relation::Observational {
                    confidence: self.extra_rng.random_range(0.0..=1.0),
                    distance: distance_m,
                },
            };
            self.push_edge(src, dst, relation);
        }
    }

    fn pick_class(&mut self) -> usize {
        let total: u32 = TARGET_CLASSES.iter().map(|class| class.weight).sum();
        let mut roll = self.rng.random_range(0..total.max(1));
        for (index, class) in TARGET_CLASSES.iter().enumerate() {
            if roll < class.weight {
                return index;
            }
            roll -= class.weight;
        }
        TARGET_CLASSES.len() - 1
    }

    /// One target with its levels, poses and features, at grid cell `(col, row)`.
    fn target(&mut self, cell: (usize, usize)) -> PlacedTarget {
        let class_index = self.pick_class();
        let class = &TARGET_CLASSES[class_index];
        self.class_counters[class_index] += 1;
        let name = format!("{}-{}", class.name, self.class_counters[class_index]);
        let centre = [
            cell.0 as f64 * BLOCK_SPACING_M + self.rng.random_range(-JITTER_M..=JITTER_M),
            cell.1 as f64 * BLOCK_SPACING_M + self.rng.random_range(-JITTER_M..=JITTER_M),
            0.0,
        ];
        let levels = self
            .rng
            .random_range(class.levels.0..=class.levels.1)
            .max(1);
        let radius_m = self
            .rng
            .random_range(class.ring_radius_m.0..=class.ring_radius_m.1);
        // Pose-0 of every level sits at the same bearing: that is where the stairs are.
        let phase_rad = self.rng.random_range(0.0..TAU);

        let target_id = self.next_node_id();
        // Level-0 is generated right after its target.
        let level0_id = NodeId(target_id.0 + 1);
        let fields = LayerFields::Target {
            inspection: InspectionStatus::Pending,
            transition_level: Some(level0_id),
        };
        let target = Node::with_fields(target_id, None, &name, class.name, centre, fields);
        self.push_node(target);

        let mut ground_poses = Vec::new();
        // (level id, pose-0 id and position) of the level below the current one.
        let mut below: Option<(NodeId, NodeId, [f64; 3])> = None;
        for index in 0..levels {
            let level_z = f64::from(index) * LEVEL_HEIGHT_M;
            let level_id = self.next_node_id();
            debug_assert!(index != 0 || level_id == level0_id);
            let level_name = format!("level-{index}");
            let position = [centre[0], centre[1], level_z];
            self.push_node(Node::level(
                level_id,
                target_id,
                &level_name,
                index,
                position,
            ));
            self.parent_child(target_id, level_id);

            let poses = self.level_poses(class, level_id, centre, level_z, radius_m, phase_rad);
            if let (Some(&(pose0, pose0_at)), Some((below_level, below_pose0, below_at))) =
                (poses.first(), below)
            {
                let cost_m = distance(below_at, pose0_at) + LEVEL_CHANGE_PENALTY_M;
                self.traversable(below_pose0, pose0, cost_m, ExtraDomain::Symbolic);
                self.traversable(below_level, level_id, cost_m, ExtraDomain::Symbolic);
            }
            below = poses.first().map(|&(pose0, at)| (level_id, pose0, at));
            if index == 0 {
                ground_poses = poses;
            }
        }
        PlacedTarget {
            id: target_id,
            centre,
            cell,
            ground_poses,
        }
    }

    /// The ring of view poses of one level, their features and the level's pose graph.
    fn level_poses(
        &mut self,
        class: &TargetClass,
        level_id: NodeId,
        centre: [f64; 3],
        level_z: f64,
        radius_m: f64,
        phase_rad: f64,
    ) -> Vec<(NodeId, [f64; 3])> {
        let count = self
            .rng
            .random_range(class.poses_per_level.0..=class.poses_per_level.1);
        let mut poses = Vec::with_capacity(count);
        for index in 0..count {
            let bearing_rad = phase_rad + TAU * index as f64 / count as f64;
            let position = [
                centre[0] + radius_m * bearing_rad.cos(),
                centre[1] + radius_m * bearing_rad.sin(),
                level_z + POSE_HEIGHT_M,
            ];
            let yaw_rad = (centre[1] - position[1]).atan2(centre[0] - position[0]);
            let pose_id = self.next_node_id();
            let name = format!("pose-{index}");
            self.push_node(Node::pose(pose_id, level_id, &name, position, yaw_rad));
            self.parent_child(level_id, pose_id);
            self.pose_features(class, pose_id, position, centre, level_z);
            poses.push((pose_id, position));
        }

        let join = |builder: &mut Builder, a: usize, b: usize| {
            if let (Some(&(a_id, a_at)), Some(&(b_id, b_at))) = (poses.get(a), poses.get(b)) {
                builder.traversable(a_id, b_id, distance(a_at, b_at), ExtraDomain::Symbolic);
            }
        };
        for index in 0..count {
            join(self, index, (index + 1) % count);
        }
        // One or two chords across the ring; never a ring edge again, as `count >= 4`.
        let half = count / 2;
        if half >= 2 {
            join(self, 0, half);
            if self.rng.random_bool(0.5) {
                let start = self.rng.random_range(1..half);
                join(self, start, start + half);
            }
        }
        poses
    }

    /// The features one pose observes, between the pose and the target centre.
    fn pose_features(
        &mut self,
        class: &TargetClass,
        pose_id: NodeId,
        pose_at: [f64; 3],
        centre: [f64; 3],
        level_z: f64,
    ) {
        let count = self
            .rng
            .random_range(class.features_per_pose.0..=class.features_per_pose.1);
        let mut picked: Vec<&str> = Vec::with_capacity(count);
        for _ in 0..count {
            let pick = self.rng.random_range(0..class.feature_classes.len().max(1));
            let Some(&feature_class) = class.feature_classes.get(pick) else {
                continue;
            };
            // Names `<class>-<k>`, k counting this pose's earlier features of that class.
            let ordinal = picked.iter().filter(|&&c| c == feature_class).count();
            picked.push(feature_class);
            let towards = self.rng.random_range(0.4..=0.9);
            let position = [
                pose_at[0] + towards * (centre[0] - pose_at[0]),
                pose_at[1] + towards * (centre[1] - pose_at[1]),
                level_z + self.rng.random_range(0.3..=2.7),
            ];
            let feature_id = self.next_node_id();
            let name = format!("{feature_class}-{ordinal}");
            self.push_node(Node::feature(
                feature_id,
                pose_id,
                &name,
                feature_class,
                position,
            ));
            self.parent_child(pose_id, feature_id);
            let relation = Relation::Observational {
                confidence: self.rng.random_range(0.5..=1.0),
                distance: distance(pose_at, position),
            };
            self.push_edge(pose_id, feature_id, relation);
        }
    }

    /// Joins grid neighbours: their facing Level-0 poses, and the Target-Target edge that
    /// summarises that crossing.
    fn join_targets(&mut self, a: &PlacedTarget, b: &PlacedTarget) {
        let (Some((a_pose, a_at)), Some((b_pose, b_at))) = (
            nearest(&a.ground_poses, b.centre),
            nearest(&b.ground_poses, a.centre),
        ) else {
            return;
        };
        self.traversable(a_pose, b_pose, distance(a_at, b_at), ExtraDomain::Symbolic);
        let distance_m = distance(a.centre, b.centre);
        let extra = ExtraDomain::Observational { distance_m };
        self.traversable(a.id, b.id, distance_m, extra);
    }

    fn observe_target(&mut self, observer: &PlacedTarget, observed: &PlacedTarget) {
        let relation = Relation::Observational {
            confidence: self.rng.random_range(0.0..=1.0),
            distance: distance(observer.centre, observed.centre),
        };
        self.push_edge(observer.id, observed.id, relation);
    }
}

/// The pose of `poses` nearest to `point`.
fn nearest(poses: &[(NodeId, [f64; 3])], point: [f64; 3]) -> Option<(NodeId, [f64; 3])> {
    poses
        .iter()
        .copied()
        .min_by(|(_, a), (_, b)| distance(*a, point).total_cmp(&distance(*b, point)))
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    let [dx, dy, dz] = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (dx * dx + dy * dy + dz * dz).sqrt()
}
