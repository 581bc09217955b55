//! The SPADE planner: localisation, semantic goals, and hierarchical routes over a 3DLSG.
//!
//! The planner is pure: it works over [`SceneRead`](spade_model::read::SceneRead) (the store
//! implements it; [`MemoryScene`] does in memory) and never does I/O itself. A plan:
//!
//! 1. [`PoseIndex::localize`]: the nearest pose to the robot (k-d tree), its level and target.
//! 2. [`resolve`]: the goal's terminal Target, Level and Pose ([`Goal`], [`parse_goal`]); the
//!    poses a route may end at are [`terminal_poses`], the same for every kind.
//! 3. The route, by the planner's kind ([`PlannerKind`]):
//!    * [`PlannerKind::Spade`], exact and hierarchical: the start and goal targets' pose
//!      graphs and the [`Overlay`] between them (every target a cell, its boundary poses joined
//!      by its clique and by the crossing edges; goal-directed by landmarks), the route then
//!      unpacked through only the targets on the way. Its routes are shortest routes of the
//!      traversable pose graph without Blocked edges; it finds none exactly when there is none,
//!      and says why ([`NoPathReason`]). The overlay follows the scene's changes
//!      ([`SceneRead::changes_since`](spade_model::read::SceneRead::changes_since)),
//!      customising only the cells a change touched.
//!    * [`PlannerKind::Paper`], the paper's walk: the global route on the target graph
//!      (`Scope::Global`, Dijkstra, Yen alternatives on request), then per segment the local
//!      route through the local graphs on the way, by the rules below, then down to the terminal
//!      level and pose. Heuristic: kept to reproduce the paper's figures.
//!    * [`PlannerKind::Flat`] and [`PlannerKind::FlatSubsampled`]: one Dijkstra over the pose
//!      layer (of the multi-domain graph, or its traversable edges), the baselines.
//!
//! Every [`Route`] reports per step what it touched ([`Touched`]): graphs loaded, nodes
//! settled, edges relaxed, edges exposed, microseconds.
//!
//! [`map_warnings`] and [`change_warnings`] say what about a map a planner user should know:
//! levels in pieces, levels and targets without poses, crossings without a Target-Target edge.
//!
//! # The rules of the paper's walk
//!
//! * **Transition level** of a target: its designated one (`LayerFields::Target`), else its
//!   level of index 0, else its lowest level.
//! * **Transition pose** of a level (the terminal pose of `GoTo <level> of <target>`): the pose
//!   designated by the level's [`TRANSITION_POSE_ATTRIBUTE`] attribute, else the pose named
//!   [`DEFAULT_TRANSITION_POSE_NAME`] (`pose-0`), else its lowest-id pose.
//! * **Between levels** of one target: Dijkstra on `G_L` (`Scope::Within(target)`) gives the
//!   level sequence; each step leaves through the level's transition pose when that pose has a
//!   passable crossing in `Scope::between(level, next)` and can be reached, else through the
//!   reachable pose with such a crossing whose reach plus crossing is cheapest (in a generated
//!   city both are pose-0, the stairs); the crossing taken is that pose's cheapest. A step
//!   whose crossing cannot be reached bans that Level-Level edge and replans on `G_L`.
//! * **Between targets**: the exit is the pose of the current target's transition level nearest
//!   (k-d tree) the next target among those with a passable crossing in
//!   `Scope::between(target, next)`, else the next nearest (then exits on other levels); the
//!   crossing taken from it is its cheapest, into the closest reachable pose of the next target.
//! * **Dead ends**: when the walk cannot go on from the pose a segment entered (the next
//!   segment, or the terminal walk, finds no way from it), that segment is redone with that
//!   entry pose banned, into its next choice, up to 4 other entries: the paper's "closest pose
//!   of Level-0 of the next target that can be reached", reached meaning gone on from too.
//! * **Replanning**: when no entry helps, or a segment has no exit it can reach, the
//!   Target-Target edge it could not get along is banned and the global route replanned from
//!   the current target; where no global route is left from a target (or the terminal walk
//!   failed), the walk steps back a segment and bans the edge into that target. At most
//!   `PlanOptions::max_replans` bans. When the walk gives up it reports its first failure if
//!   that was local (`NoPath` in the `Scope::Within` graph of a level or target it could not get
//!   through: a robot that cannot leave its level is told so), else `NoPath` on the target
//!   graph.
//! * **`GoTo <target>`** ends at the first pose of the target's transition level the route
//!   reaches; `Inspect` ends at the pose observing the feature.
//! * **Costs**: a route costs the sum of its pose edges, crossings included, so a level change
//!   costs its pose crossing. Target-Target and Level-Level costs only choose the sequences.
//!   The walk follows the paper's rules rather than the pose-optimal path, so its cost is at
//!   least the optimum (the planner suite reports by how much, BENCHMARKS.md).
//!
//! ```
//! use spade_model::{Edge, EdgeId, LayerFields, InspectionStatus, Node, NodeId, Relation};
//! use spade_planner::{MemoryScene, PlanOptions, Planner, PlannerKind};
//!
//! // Two kiosks, each one level of two poses; pose 4 faces pose 7 across the street.
//! let target = |id: u64, name: &str, x: f64| {
//!     let fields = LayerFields::Target {
//!         inspection: InspectionStatus::Pending,
//!         transition_level: Some(NodeId(id + 1)),
//!     };
//!     Node::with_fields(NodeId(id), None, name, "kiosk", [x, 0.0, 0.0], fields)
//! };
//! let nodes = vec![
//!     target(1, "kiosk-1", 0.0),
//!     Node::level(NodeId(2), NodeId(1), "level-0", 0, [0.0, 0.0, 0.0]),
//!     Node::pose(NodeId(3), NodeId(2), "pose-0", [-5.0, 0.0, 1.5], 0.0),
//!     Node::pose(NodeId(4), NodeId(2), "pose-1", [5.0, 0.0, 1.5], 0.0),
//!     target(5, "kiosk-2", 40.0),
//!     Node::level(NodeId(6), NodeId(5), "level-0", 0, [40.0, 0.0, 0.0]),
//!     Node::pose(NodeId(7), NodeId(6), "pose-0", [35.0, 0.0, 1.5], 0.0),
//!     Node::pose(NodeId(8), NodeId(6), "pose-1", [45.0, 0.0, 1.5], 0.0),
//! ];
//! let edge = |id: u64, a: u64, b: u64, cost: f64| {
//!     Edge::new(EdgeId(id), NodeId(a), NodeId(b), Relation::traversable(cost))
//! };
//! let edges = vec![
//!     edge(1, 3, 4, 10.0),  // inside kiosk-1
//!     edge(2, 7, 8, 10.0),  // inside kiosk-2
//!     edge(3, 4, 7, 30.0),  // the street crossing between them
//!     edge(4, 1, 5, 40.0),  // the Target-Target edge it realises
//! ];
//! let scene = MemoryScene::new(nodes, edges)?;
//!
//! let mut planner = Planner::new(&scene, PlannerKind::Spade)?;
//! let route = planner.plan(&scene, [-5.0, 0.5, 1.5, 0.0], "GoTo pose-1 of kiosk-2", &PlanOptions::default());
//! // `pose-1` is a pose, not a level: the error lists the closest level names.
//! assert!(route.unwrap_err().to_string().contains("level-0"));
//!
//! let route = planner.plan(&scene, [-5.0, 0.5, 1.5, 0.0], "Inspect #8", &PlanOptions::default())?;
//! assert_eq!(route.targets, [NodeId(1), NodeId(5)]);
//! assert_eq!(route.pose_ids(), [NodeId(3), NodeId(4), NodeId(7), NodeId(8)]);
//! assert_eq!(route.cost_m, 50.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::fmt;

use spade_model::{EdgeId, NodeId, Scope};

mod exact;
mod flat;
mod goal;
mod index;
mod memory;
mod overlay;
mod paper;
mod planner;
mod resolve;
mod route;
mod search;
mod warnings;

pub use flat::FlatGraph;
pub use goal::{Goal, GoalParseError, MAX_GOAL_BYTES, parse_goal};
pub use index::{
    ArchivedPoseIndexParts, DEFAULT_TRANSITION_POSE_NAME, FeatureClassPart, FeatureEntry,
    FeaturePart, LevelEntry, LevelPart, Localized, POSE_INDEX_PARTS_VERSION, PoseEntry, PoseIndex,
    PoseIndexParts, PosePart, TRANSITION_POSE_ATTRIBUTE, TargetEntry, TargetPart,
};
pub use memory::{MemoryChange, MemoryScene, MemorySceneError, StatusChange};
pub use overlay::{
    Cell, CrossArc, Customised, LANDMARKS, Landmarks, NO_NODE, NodeGraph, OVERLAY_PARTS_VERSION,
    Overlay, OverlayParts,
};
pub use planner::{MAX_ALTERNATIVES, PlanOptions, Planner, PlannerKind, UnknownPlanner};
pub use resolve::{NameKind, Terminal, resolve, terminal_poses};
pub use route::{GlobalRoute, Route, RoutePose, Segment, Step, StepStats, Touched};
pub use warnings::{MapWarning, change_warnings, map_warnings};

/// What planning can fail with.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The map has no pose to localise the robot at.
    #[error("the map has no pose to localise the robot at")]
    EmptyMap,
    /// A coordinate of the robot's start is NaN or infinite.
    #[error("start.{field} is not finite")]
    NonFiniteStart {
        /// `x`, `y`, `z` or `yaw`.
        field: &'static str,
    },
    /// A [`PlanOptions`] field is out of bounds.
    #[error("PlanOptions.{field}: {reason}")]
    InvalidOption {
        /// The field: `max_distance_m` or `alternatives`.
        field: &'static str,
        /// The bound it breaks and the value given.
        reason: String,
    },
    /// The robot is farther than allowed from every pose.
    #[error(
        "the robot is {distance_m:.2} m from the nearest pose (#{nearest_pose}), farther than \
         the allowed {max_distance_m} m"
    )]
    TooFarFromMap {
        /// Distance to the nearest pose, metres.
        distance_m: f64,
        /// The allowed distance, metres.
        max_distance_m: f64,
        /// The nearest pose.
        nearest_pose: NodeId,
    },
    /// The goal does not parse.
    #[error(transparent)]
    Parse(#[from] GoalParseError),
    /// A name in the goal names nothing.
    #[error("unknown {kind} `{name}`{}{}", in_text(.within), closest_text(.candidates))]
    UnknownName {
        /// What the name should have named.
        kind: NameKind,
        /// The name as given, cut to [`MAX_SHOWN_NAME_CHARS`] characters.
        name: String,
        /// Where it was looked up (`level-1 of building-2`), if not the whole map.
        within: Option<String>,
        /// The closest names by edit distance, closest first (none for a name longer than
        /// [`MAX_SHOWN_NAME_CHARS`] characters, which is not compared).
        candidates: Vec<String>,
    },
    /// A name in the goal names several nodes.
    #[error("ambiguous {kind} `{name}`: it names {}; use `#<id>`", .candidates.join(", "))]
    AmbiguousName {
        /// What the name names.
        kind: NameKind,
        /// The name as given, cut to [`MAX_SHOWN_NAME_CHARS`] characters.
        name: String,
        /// What it names, each with its id.
        candidates: Vec<String>,
    },
    /// No node has this id.
    #[error("no node #{node_id} in the map")]
    UnknownNode {
        /// The id asked for.
        node_id: NodeId,
    },
    /// The node cannot be planned to.
    #[error("cannot plan to #{node_id}: {reason}")]
    NotPlannable {
        /// The node.
        node_id: NodeId,
        /// Why.
        reason: NotPlannableReason,
    },
    /// No route to the goal without Blocked edges.
    #[error("no path from pose #{from} to {to}: {reason}")]
    NoPath {
        /// The pose the route had to start from.
        from: NodeId,
        /// What it had to reach.
        to: Destination,
        /// Why there is none.
        reason: NoPathReason,
    },
    /// The map contradicts itself, or the planner's index is of another revision.
    #[error("inconsistent map at #{node_id}: {reason}")]
    Inconsistent {
        /// The node.
        node_id: NodeId,
        /// What is wrong.
        reason: String,
    },
    /// The scene could not be read. The reader's error is the [`std::error::Error::source`],
    /// not part of the message, so that a chain printer (`{:#}` of anyhow) shows it once.
    #[error("reading the scene failed")]
    Scene {
        /// The reader's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// Why a node cannot be planned to ([`PlanError::NotPlannable`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum NotPlannableReason {
    /// A target with no level.
    TargetWithoutLevels,
    /// A level with no pose (the goal was that level).
    LevelWithoutPoses,
    /// A target whose transition level (its Level-0) has no pose to arrive at.
    TransitionLevelWithoutPoses {
        /// That level.
        level: NodeId,
    },
}

impl fmt::Display for NotPlannableReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NotPlannableReason::TargetWithoutLevels => f.write_str("the target has no level"),
            NotPlannableReason::LevelWithoutPoses => f.write_str("the level has no pose"),
            NotPlannableReason::TransitionLevelWithoutPoses { level } => write!(
                f,
                "the target's transition level #{level} has no pose to arrive at"
            ),
        }
    }
}

/// What a route had to reach ([`PlanError::NoPath`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Destination {
    /// One pose.
    Pose(NodeId),
    /// Any pose of a level (`GoTo <target>`: its transition level).
    Level {
        /// The level.
        level: NodeId,
        /// Its target.
        target: NodeId,
    },
}

impl Destination {
    /// The destination of terminal nodes: their pose, else their level.
    pub fn of(terminal: &Terminal) -> Destination {
        match terminal.pose {
            Some(pose) => Destination::Pose(pose),
            None => Destination::Level {
                level: terminal.level,
                target: terminal.target,
            },
        }
    }
}

impl fmt::Display for Destination {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Destination::Pose(pose) => write!(f, "pose #{pose}"),
            Destination::Level { level, target } => {
                write!(f, "any pose of level #{level} of target #{target}")
            }
        }
    }
}

/// The most Blocked edges a [`NoPathReason::Blocked`] lists.
pub const MAX_BLOCKED_LISTED: usize = 32;

/// Why there is no route ([`PlanError::NoPath`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum NoPathReason {
    /// The start and the goal are in different pieces of the map: no route joins them, Blocked
    /// edges or not. Waiting will not help; a map edit (a missing edge) would.
    Disconnected,
    /// Only Blocked edges stand between them: `edges` are the Blocked edges on the shortest
    /// route with statuses ignored (at most [`MAX_BLOCKED_LISTED`], in route order). Clearing
    /// them opens that route.
    Blocked {
        /// The Blocked edges.
        edges: Vec<EdgeId>,
    },
    /// The paper's walk found no route although one exists: its rules are heuristics (exits
    /// nearest the next target, Target-Target costs as a summary). `scope` is where it gave up.
    WalkGaveUp {
        /// The graph it could not get through.
        scope: Scope,
    },
    /// A segment plan ([`Planner::plan_segment`]) found no way into the next target through the
    /// local graphs of that segment (the current target's and the crossings into the next).
    NoSegment {
        /// The next target.
        into: NodeId,
    },
}

impl fmt::Display for NoPathReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NoPathReason::Disconnected => f.write_str(
                "they are in different pieces of the map (no route with or without Blocked edges)",
            ),
            NoPathReason::Blocked { edges } => {
                let listed: Vec<String> = edges.iter().map(|edge| format!("#{edge}")).collect();
                write!(
                    f,
                    "only Blocked edges stand between them; the best way is blocked at edge{} {}",
                    if edges.len() == 1 { "" } else { "s" },
                    listed.join(", ")
                )
            }
            NoPathReason::WalkGaveUp { scope } => write!(
                f,
                "the paper's walk gave up in {scope} although a route exists (plan with `spade`)"
            ),
            NoPathReason::NoSegment { into } => {
                write!(
                    f,
                    "no way into target #{into} through this segment's local graphs"
                )
            }
        }
    }
}

/// The planner's result type.
pub type Result<T, E = PlanError> = std::result::Result<T, E>;

/// The most characters of a name (a goal's, a planner's) that an error repeats; longer ones
/// are cut and end in `…`, and are not compared against the map's names.
pub const MAX_SHOWN_NAME_CHARS: usize = 64;

/// `name` as errors show it: at most [`MAX_SHOWN_NAME_CHARS`] characters, then `…`.
pub(crate) fn shown(name: &str) -> String {
    match name.char_indices().nth(MAX_SHOWN_NAME_CHARS) {
        None => name.to_owned(),
        Some((cut, _)) => format!("{}…", name.get(..cut).unwrap_or_default()),
    }
}

pub(crate) fn scene_error<E: std::error::Error + Send + Sync + 'static>(error: E) -> PlanError {
    PlanError::Scene {
        source: Box::new(error),
    }
}

fn in_text(within: &Option<String>) -> String {
    within
        .as_ref()
        .map_or_else(String::new, |within| format!(" in {within}"))
}

fn closest_text(candidates: &[String]) -> String {
    if candidates.is_empty() {
        String::new()
    } else {
        format!("; closest: {}", candidates.join(", "))
    }
}
