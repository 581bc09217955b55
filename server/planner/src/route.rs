//! What a plan returns: the route and what planning it touched.

use std::fmt;

use spade_model::{EdgeId, NodeId, Scope};

use crate::{Localized, PlannerKind, Terminal};

/// What one planning step touched: the numbers the benchmarks report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Touched {
    /// Local graphs loaded (distinct per plan: a graph loaded again is not counted again).
    pub graphs_loaded: u64,
    /// Nodes settled by the searches.
    pub nodes_settled: u64,
    /// Arcs looked at from settled nodes, including those skipped as not traversable or
    /// Blocked (so a planner over a multi-domain graph pays for the other domains here).
    pub edges_relaxed: u64,
    /// Edges of the graphs loaded (arcs / 2): the graph size exposed to the planner.
    pub edges_exposed: u64,
    /// Wall time, microseconds.
    pub micros: u64,
}

impl Touched {
    pub(crate) fn add(&mut self, other: &Touched) {
        self.graphs_loaded += other.graphs_loaded;
        self.nodes_settled += other.nodes_settled;
        self.edges_relaxed += other.edges_relaxed;
        self.edges_exposed += other.edges_exposed;
        self.micros += other.micros;
    }
}

/// A planning step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// Finding the robot's pose (k-d tree).
    Localize,
    /// Resolving the goal to its terminal nodes.
    Resolve,
    /// The global route on the target graph (and its alternatives).
    Global,
    /// The local route of one global segment, from one target into the next. A segment the
    /// walk redid (into another entry pose, or after a replan) has a step per attempt, each
    /// with the index it was planned at.
    Segment {
        /// Index of the segment in [`Route::segments`].
        index: usize,
        /// The target the segment leaves.
        from_target: NodeId,
        /// The target it enters.
        to_target: NodeId,
    },
    /// Inside the terminal target, down to the terminal level and pose.
    Terminal {
        /// The terminal target.
        target: NodeId,
    },
    /// A flat baseline's one search over the pose layer.
    Flat,
    /// Bringing the exact planner's overlay up to the scene's revision (customising the cells
    /// a write touched).
    Customise,
    /// The exact planner's searches inside the start and the goal targets.
    Cells,
    /// The exact planner's search over the overlay between them.
    Overlay,
    /// Unpacking the exact route through the targets on the way.
    Unpack,
}

impl fmt::Display for Step {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Step::Localize => f.write_str("localize"),
            Step::Resolve => f.write_str("resolve"),
            Step::Global => f.write_str("global"),
            Step::Segment {
                index,
                from_target,
                to_target,
            } => write!(f, "segment {index} ({from_target} -> {to_target})"),
            Step::Terminal { target } => write!(f, "terminal ({target})"),
            Step::Flat => f.write_str("flat"),
            Step::Customise => f.write_str("customise"),
            Step::Cells => f.write_str("cells"),
            Step::Overlay => f.write_str("overlay"),
            Step::Unpack => f.write_str("unpack"),
        }
    }
}

/// One step and what it touched.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StepStats {
    /// The step.
    pub step: Step,
    /// What it touched.
    pub touched: Touched,
    /// The local graphs it loaded first, sorted.
    pub scopes_loaded: Vec<Scope>,
}

/// A pose of a route.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoutePose {
    /// The pose.
    pub pose: NodeId,
    /// Its level.
    pub level: NodeId,
    /// Its target.
    pub target: NodeId,
    /// Position, metres, map frame.
    pub position: [f64; 3],
    /// The traversable edge the route arrives by; `None` for the first pose of a segment.
    pub via_edge: Option<EdgeId>,
    /// That edge's cost (0 without one).
    pub edge_cost_m: f64,
}

/// The local route of one global segment: from where the robot is in `from_target` into
/// `to_target` (equal for the terminal segment).
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// The target the segment starts in.
    pub from_target: NodeId,
    /// The target it ends in.
    pub to_target: NodeId,
    /// The levels it passes, in order, without immediate repeats.
    pub levels: Vec<NodeId>,
    /// Its poses, the segment's start first (the previous segment's last pose).
    pub poses: Vec<RoutePose>,
}

impl Segment {
    /// The cost of the segment's edges.
    pub fn cost_m(&self) -> f64 {
        self.poses.iter().map(|pose| pose.edge_cost_m).sum()
    }
}

/// A global route on the target graph.
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalRoute {
    /// Target ids, the current target first.
    pub targets: Vec<NodeId>,
    /// Sum of the Target-Target edge costs.
    pub cost_m: f64,
}

/// A planned route.
#[derive(Clone, Debug, PartialEq)]
pub struct Route {
    /// The planner that made it.
    pub planner: PlannerKind,
    /// Where the robot was localised.
    pub start: Localized,
    /// The goal's terminal nodes; `terminal.pose` is filled in with where the route ends.
    pub terminal: Terminal,
    /// Whether `segments` go all the way to the terminal pose. A plan cut at
    /// [`crate::PlanOptions::eager_segments`], or a [`crate::Planner::plan_segment`], is not
    /// complete: its segments cover the start of `targets` only, and `terminal.pose` is the
    /// goal's own (`None` for `GoTo <target>`) or, for a segment plan, the pose it enters.
    pub complete: bool,
    /// The global target sequence the route follows (for a route that is not complete, the
    /// whole planned sequence, beyond its last segment).
    pub targets: Vec<NodeId>,
    /// Cost of the global route on the target graph (the flat planners: 0).
    pub global_cost_m: f64,
    /// The next-best loopless global routes, when asked for (`PlanOptions::alternatives`).
    pub alternatives: Vec<GlobalRoute>,
    /// One local route per target of `targets`: a segment into each next target, then the
    /// terminal segment inside the last one (when [`Route::complete`]; else the first ones).
    pub segments: Vec<Segment>,
    /// Sum of the costs of the route's pose edges.
    pub cost_m: f64,
    /// What each step touched, in order.
    pub steps: Vec<StepStats>,
    /// Wall time of the whole plan, microseconds.
    pub micros: u64,
}

impl Route {
    /// A segment route into the next target `to_target` (incomplete: no global route), arriving
    /// at `entry` on `level`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn into_next_target(
        planner: PlannerKind,
        start: &Localized,
        to_target: NodeId,
        level: NodeId,
        entry: Option<NodeId>,
        cost_m: f64,
        segments: Vec<Segment>,
        steps: Vec<StepStats>,
    ) -> Route {
        Route {
            planner,
            start: *start,
            terminal: Terminal {
                target: to_target,
                level,
                pose: entry,
                feature: None,
            },
            complete: false,
            targets: vec![start.target, to_target],
            global_cost_m: 0.0,
            alternatives: Vec::new(),
            cost_m,
            segments,
            steps,
            micros: 0,
        }
    }

    /// The route's full pose sequence: the segments joined at their shared ends.
    pub fn poses(&self) -> Vec<RoutePose> {
        let mut poses: Vec<RoutePose> = Vec::new();
        for segment in &self.segments {
            let skip = usize::from(!poses.is_empty() && !segment.poses.is_empty());
            poses.extend(segment.poses.iter().skip(skip).copied());
        }
        poses
    }

    /// The ids of [`Route::poses`].
    pub fn pose_ids(&self) -> Vec<NodeId> {
        self.poses().into_iter().map(|pose| pose.pose).collect()
    }

    /// What the whole plan touched: the steps summed (micros: the whole plan's wall time).
    pub fn touched(&self) -> Touched {
        let mut total = Touched::default();
        for step in &self.steps {
            total.add(&step.touched);
        }
        total.micros = self.micros;
        total
    }
}
