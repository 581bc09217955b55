//! The one planning interface, over SPADE and the two flat baselines.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;
use std::time::Instant;

use spade_model::read::SceneRead;
use spade_model::{EdgeId, NodeId, TraversalStatus};

use crate::flat::FlatGraph;
use crate::index::PoseIndex;
use crate::resolve::resolve;
use crate::route::{Route, RoutePose, Segment, Step, StepStats, Touched};
use crate::search::{Counters, Search};
use crate::spade::Walk;
use crate::{Goal, Localized, PlanError, Result, Terminal, parse_goal, scene_error, shown};

/// Which planner answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PlannerKind {
    /// Hierarchical: global on the target graph, local layer graphs only on the way.
    Spade,
    /// Dijkstra over the whole pose layer of the multi-domain graph, filtering on the fly.
    Flat,
    /// Dijkstra over the traversable pose subgraph.
    FlatSubsampled,
}

impl PlannerKind {
    /// Every kind.
    pub const ALL: [PlannerKind; 3] = [
        PlannerKind::Spade,
        PlannerKind::Flat,
        PlannerKind::FlatSubsampled,
    ];

    /// The name used on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            PlannerKind::Spade => "spade",
            PlannerKind::Flat => "flat",
            PlannerKind::FlatSubsampled => "flat-subsampled",
        }
    }
}

impl fmt::Display for PlannerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The error of parsing a [`PlannerKind`]: the name given (cut to
/// [`crate::MAX_SHOWN_NAME_CHARS`] characters).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown planner `{0}`: expected spade, flat or flat-subsampled")]
pub struct UnknownPlanner(pub String);

impl FromStr for PlannerKind {
    type Err = UnknownPlanner;

    fn from_str(name: &str) -> std::result::Result<PlannerKind, UnknownPlanner> {
        PlannerKind::ALL
            .into_iter()
            .find(|kind| kind.as_str() == name)
            .ok_or_else(|| UnknownPlanner(shown(name)))
    }
}

/// The most next-best global routes a plan may ask for ([`PlanOptions::alternatives`]).
pub const MAX_ALTERNATIVES: usize = 8;

/// Options of one plan.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOptions {
    /// The farthest the robot may be from every pose and still be localised, metres; finite
    /// and `> 0`.
    pub max_distance_m: f64,
    /// How many next-best loopless global routes to report besides the best (Yen); spade only;
    /// at most [`MAX_ALTERNATIVES`].
    ///
    /// They are not free: each one is a Yen iteration, a spur search over the target graph from
    /// every target of the previous route, so it costs about as many global searches as the
    /// route has targets. On a cross-city query of the 10,000-target city that is about 220 ms
    /// per alternative (a review measurement), against under 5 ms for the plan without any.
    pub alternatives: usize,
    /// How many times a plan may ban a Target-Target edge whose segment has no local route and
    /// replan globally before it gives up.
    pub max_replans: usize,
    /// Spade only: plan the local routes of at most this many segments of the global route
    /// (`None`: all of them, down to the terminal pose). A navigation session plans one: the
    /// later segments' local graphs are loaded as the robot advances, not when it replans
    /// (the route is then not [`Route::complete`]). At least 1.
    pub eager_segments: Option<usize>,
}

impl Default for PlanOptions {
    fn default() -> PlanOptions {
        PlanOptions {
            max_distance_m: 10.0,
            alternatives: 0,
            max_replans: 16,
            eager_segments: None,
        }
    }
}

impl PlanOptions {
    /// Checks the options' bounds.
    ///
    /// # Errors
    /// [`PlanError::InvalidOption`] naming the field: `max_distance_m` not finite or not
    /// `> 0`, `alternatives` above [`MAX_ALTERNATIVES`].
    pub fn validate(&self) -> Result<()> {
        if !(self.max_distance_m.is_finite() && self.max_distance_m > 0.0) {
            return Err(PlanError::InvalidOption {
                field: "max_distance_m",
                reason: format!("must be finite and > 0 metres, got {}", self.max_distance_m),
            });
        }
        if self.alternatives > MAX_ALTERNATIVES {
            return Err(PlanError::InvalidOption {
                field: "alternatives",
                reason: format!("at most {MAX_ALTERNATIVES}, got {}", self.alternatives),
            });
        }
        if self.eager_segments == Some(0) {
            return Err(PlanError::InvalidOption {
                field: "eager_segments",
                reason: "at least 1 segment, got 0".to_owned(),
            });
        }
        Ok(())
    }
}

/// A planner over one map: the index built once, a flat baseline's graph built once per scene
/// revision (rebuilt by the first plan after [`SceneRead::revision`] moves, so a status change
/// is seen), and search state reused across queries. Clones share the index and graph and
/// start with fresh search state, so each thread can hold its own.
///
/// The index holds the nodes: build a new planner when nodes are added or removed.
#[derive(Debug)]
pub struct Planner {
    kind: PlannerKind,
    index: Arc<PoseIndex>,
    flat: Option<Arc<FlatGraph>>,
    search: Search,
    last: Touched,
}

impl Clone for Planner {
    fn clone(&self) -> Planner {
        Planner {
            kind: self.kind,
            index: self.index.clone(),
            flat: self.flat.clone(),
            search: Search::default(),
            last: Touched::default(),
        }
    }
}

fn micros_since(started: Instant) -> u64 {
    u64::try_from(started.elapsed().as_micros()).unwrap_or(u64::MAX)
}

impl Planner {
    /// A planner of `kind` over `scene`: builds its [`PoseIndex`] and, for a flat baseline, its
    /// pose-layer graph.
    ///
    /// # Errors
    /// As [`PoseIndex::build`] and [`FlatGraph::build`].
    pub fn new<S: SceneRead>(scene: &S, kind: PlannerKind) -> Result<Planner> {
        let index = Arc::new(PoseIndex::build(scene)?);
        Planner::with_index(scene, index, kind)
    }

    /// A planner sharing an index already built for this revision (planners of several kinds
    /// over one map).
    ///
    /// # Errors
    /// As [`FlatGraph::build`].
    pub fn with_index<S: SceneRead>(
        scene: &S,
        index: Arc<PoseIndex>,
        kind: PlannerKind,
    ) -> Result<Planner> {
        let flat = match kind {
            PlannerKind::Spade => None,
            PlannerKind::Flat => Some(Arc::new(FlatGraph::build(scene, &index, false)?)),
            PlannerKind::FlatSubsampled => Some(Arc::new(FlatGraph::build(scene, &index, true)?)),
        };
        Ok(Planner {
            kind,
            index,
            flat,
            search: Search::default(),
            last: Touched::default(),
        })
    }

    /// What the last [`Planner::plan_from`] or [`Planner::plan_segment`] touched, whether it
    /// returned a route or failed: a failed search did its work too, and a replanning event
    /// counts it (a route's own [`Route::touched`] says the same for a success).
    pub fn last_touched(&self) -> Touched {
        self.last
    }

    /// Tells a flat baseline of one status write it did not make through the planner: when its
    /// graph reflects `revision_before` (the scene's revision just before the write), the
    /// edge's arcs are patched in place and the graph restamped with `revision_after` (what
    /// the write returned), so the next plan searches at once instead of rebuilding the whole
    /// graph. Otherwise (another change came between) nothing is patched and the next plan
    /// rebuilds. Spade does nothing: it reads the scene's local graphs at each plan.
    pub fn note_edge_status(
        &mut self,
        edge_id: EdgeId,
        status: TraversalStatus,
        revision_before: u64,
        revision_after: u64,
    ) {
        let Some(flat) = self.flat.as_mut() else {
            return;
        };
        if flat.revision() != revision_before {
            return;
        }
        Arc::make_mut(flat).patch_status(edge_id, status, revision_after);
    }

    /// The planner's kind.
    pub fn kind(&self) -> PlannerKind {
        self.kind
    }

    /// The index it plans with.
    pub fn index(&self) -> &Arc<PoseIndex> {
        &self.index
    }

    /// The flat baseline's graph; `None` for spade.
    pub fn flat_graph(&self) -> Option<&FlatGraph> {
        self.flat.as_deref()
    }

    /// Plans from the robot at `start` (`[x, y, z, yaw]`: metres, map frame, z up, yaw in
    /// radians) to the goal written in the goal grammar ([`parse_goal`]).
    ///
    /// # Errors
    /// [`PlanError::InvalidOption`] for options out of bounds ([`PlanOptions::validate`]);
    /// [`PlanError::Parse`] for a goal that does not parse (one longer than
    /// [`crate::MAX_GOAL_BYTES`] included); as [`Planner::plan_goal`] otherwise.
    pub fn plan<S: SceneRead>(
        &mut self,
        scene: &S,
        start: [f64; 4],
        goal: &str,
        options: &PlanOptions,
    ) -> Result<Route> {
        options.validate()?;
        let goal = parse_goal(goal)?;
        self.plan_goal(scene, start, &goal, options)
    }

    /// Plans from the robot at `start` to a parsed goal.
    ///
    /// # Errors
    /// [`PlanError::InvalidOption`] for options out of bounds; localisation errors
    /// ([`PlanError::EmptyMap`], [`PlanError::TooFarFromMap`],
    /// [`PlanError::NonFiniteStart`]), resolution errors ([`PlanError::UnknownName`],
    /// [`PlanError::AmbiguousName`], [`PlanError::UnknownNode`], [`PlanError::NotPlannable`]),
    /// [`PlanError::NoPath`] when the terminal pose cannot be reached without Blocked edges,
    /// and [`PlanError::Scene`] when a read fails.
    pub fn plan_goal<S: SceneRead>(
        &mut self,
        scene: &S,
        start: [f64; 4],
        goal: &Goal,
        options: &PlanOptions,
    ) -> Result<Route> {
        let started = Instant::now();
        options.validate()?;
        let localized = self.index.localize(start, options.max_distance_m)?;
        let localize_step = StepStats {
            step: Step::Localize,
            touched: Touched {
                micros: micros_since(started),
                ..Touched::default()
            },
            scopes_loaded: Vec::new(),
        };
        let resolve_started = Instant::now();
        let terminal = resolve(scene, &self.index, goal, localized.position)?;
        let resolve_step = StepStats {
            step: Step::Resolve,
            touched: Touched {
                micros: micros_since(resolve_started),
                ..Touched::default()
            },
            scopes_loaded: Vec::new(),
        };
        let mut route = self.plan_from(scene, &localized, &terminal, options)?;
        route.steps.insert(0, resolve_step);
        route.steps.insert(0, localize_step);
        route.micros = micros_since(started);
        Ok(route)
    }

    /// Plans from an already localised robot to already resolved terminal nodes (the
    /// navigation stream replans this way).
    ///
    /// # Errors
    /// [`PlanError::InvalidOption`], [`PlanError::NoPath`], [`PlanError::Inconsistent`] or
    /// [`PlanError::Scene`].
    pub fn plan_from<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        terminal: &Terminal,
        options: &PlanOptions,
    ) -> Result<Route> {
        let started = Instant::now();
        self.last = Touched::default();
        options.validate()?;
        let flat = self.current_flat(scene)?;
        let mut route = match flat {
            None => {
                let mut walk = Walk::new(scene, &self.index, &mut self.search);
                let planned = walk.plan(
                    start,
                    terminal,
                    options.alternatives,
                    options.max_replans,
                    options.eager_segments,
                );
                self.last = walk.total();
                self.last.micros = micros_since(started);
                let outcome = planned?;
                let cost_m = outcome.segments.iter().map(Segment::cost_m).sum();
                Route {
                    planner: self.kind,
                    start: *start,
                    terminal: Terminal {
                        pose: outcome.final_pose.or(terminal.pose),
                        ..*terminal
                    },
                    complete: outcome.final_pose.is_some(),
                    targets: outcome.targets,
                    global_cost_m: outcome.global_cost_m,
                    alternatives: outcome.alternatives,
                    segments: outcome.segments,
                    cost_m,
                    steps: walk.into_steps(),
                    micros: 0,
                }
            }
            Some(flat) => {
                let planned = self.plan_flat(&flat, start, terminal, &[]);
                self.last.micros = micros_since(started);
                planned?
            }
        };
        route.micros = micros_since(started);
        Ok(route)
    }

    /// Plans only the local route of the segment from an already localised robot into the
    /// next target `to_target` (its closest reachable pose), without the global route: what a
    /// local replan needs when the segment's pose edge is blocked and the target sequence
    /// stays. The route has that one segment and is not [`Route::complete`]. A flat baseline
    /// searches its whole graph to the poses of `to_target`'s transition level.
    ///
    /// # Errors
    /// [`PlanError::NoPath`] when no local route leads into `to_target` (scope: the local
    /// graph the walk could not get through); [`PlanError::UnknownNode`] for a `to_target`
    /// that is not a target; [`PlanError::Inconsistent`] or [`PlanError::Scene`].
    pub fn plan_segment<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        to_target: NodeId,
    ) -> Result<Route> {
        self.plan_segment_avoiding(scene, start, to_target, &[])
    }

    /// [`Planner::plan_segment`] as if the edges `avoid_edges` were Blocked, without a write:
    /// a navigation session tries the local replan around a pose edge before it knows whether
    /// the edge alone or also its Target-Target edge must be marked Blocked, so that the
    /// decision costs one durable write. The route never uses an avoided edge; the graphs'
    /// sizes (and so [`Planner::last_touched`]) are those of the plan over the written scene.
    ///
    /// # Errors
    /// As [`Planner::plan_segment`].
    pub fn plan_segment_avoiding<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        to_target: NodeId,
        avoid_edges: &[EdgeId],
    ) -> Result<Route> {
        let started = Instant::now();
        self.last = Touched::default();
        let Some(level) = self
            .index
            .target(to_target)
            .and_then(|target| target.transition_level)
        else {
            return Err(PlanError::UnknownNode { node_id: to_target });
        };
        let terminal = Terminal {
            target: to_target,
            level,
            pose: None,
            feature: None,
        };
        let flat = self.current_flat(scene)?;
        let mut route = match flat {
            None => {
                let mut walk =
                    Walk::new(scene, &self.index, &mut self.search).avoiding(avoid_edges);
                let planned = walk.segment_only(start, to_target);
                self.last = walk.total();
                self.last.micros = micros_since(started);
                let segment = planned?;
                let entry = segment.poses.last().map(|pose| pose.pose);
                Route {
                    planner: self.kind,
                    start: *start,
                    terminal: Terminal {
                        pose: entry,
                        ..terminal
                    },
                    complete: false,
                    targets: vec![start.target, to_target],
                    global_cost_m: 0.0,
                    alternatives: Vec::new(),
                    cost_m: segment.cost_m(),
                    segments: vec![segment],
                    steps: walk.into_steps(),
                    micros: 0,
                }
            }
            Some(flat) => {
                let planned = self.plan_flat(&flat, start, &terminal, avoid_edges);
                self.last.micros = micros_since(started);
                planned?
            }
        };
        route.micros = micros_since(started);
        Ok(route)
    }

    /// A flat baseline's graph for the scene's current revision, rebuilt if the scene moved on
    /// since it was built; `None` for spade.
    fn current_flat<S: SceneRead>(&mut self, scene: &S) -> Result<Option<Arc<FlatGraph>>> {
        let Some(flat) = &self.flat else {
            return Ok(None);
        };
        let revision = scene.revision().map_err(scene_error)?;
        if flat.revision() == revision {
            return Ok(Some(flat.clone()));
        }
        let rebuilt = Arc::new(FlatGraph::build(scene, &self.index, flat.is_subsampled())?);
        self.flat = Some(rebuilt.clone());
        Ok(Some(rebuilt))
    }

    fn plan_flat(
        &mut self,
        flat: &FlatGraph,
        start: &Localized,
        terminal: &Terminal,
        avoid_edges: &[EdgeId],
    ) -> Result<Route> {
        let started = Instant::now();
        let goals: Vec<NodeId> = match terminal.pose {
            Some(pose) => vec![pose],
            None => self
                .index
                .level(terminal.level)
                .map(|level| level.poses.clone())
                .unwrap_or_default(),
        };
        let mut counters = Counters::default();
        let found = flat.shortest(
            &mut self.search,
            start.pose,
            &goals,
            avoid_edges,
            &mut counters,
        );
        self.last = Touched {
            graphs_loaded: 1,
            nodes_settled: counters.settled,
            edges_relaxed: counters.relaxed,
            edges_exposed: flat.edge_count() as u64,
            micros: micros_since(started),
        };
        let path = found.ok_or(PlanError::NoPath {
            from: start.pose,
            to: terminal.pose.unwrap_or(terminal.level),
            scope: None,
        })?;
        let mut poses = Vec::with_capacity(path.poses.len());
        for (pose, via) in path.poses {
            poses.push(crate::spade::route_pose(&self.index, pose, via)?);
        }
        let final_pose = poses.last().map_or(start.pose, |pose| pose.pose);
        let cost_m = poses.iter().map(|pose| pose.edge_cost_m).sum();
        let segments = split_by_target(&poses, terminal.target);
        let targets = segments.iter().map(|segment| segment.from_target).collect();
        let step = StepStats {
            step: Step::Flat,
            touched: Touched {
                graphs_loaded: 1,
                nodes_settled: counters.settled,
                edges_relaxed: counters.relaxed,
                edges_exposed: flat.edge_count() as u64,
                micros: micros_since(started),
            },
            scopes_loaded: Vec::new(),
        };
        Ok(Route {
            planner: self.kind,
            start: *start,
            terminal: Terminal {
                pose: Some(final_pose),
                ..*terminal
            },
            complete: true,
            targets,
            global_cost_m: 0.0,
            alternatives: Vec::new(),
            segments,
            cost_m,
            steps: vec![step],
            micros: 0,
        })
    }
}

/// A flat pose sequence cut into segments where it crosses from one target into another, the
/// last one inside the final target (as spade's terminal segment).
fn split_by_target(poses: &[RoutePose], terminal_target: NodeId) -> Vec<Segment> {
    let mut segments: Vec<Segment> = Vec::new();
    let mut current: Vec<RoutePose> = Vec::new();
    for pose in poses {
        if let Some(last) = current.last().copied()
            && last.target != pose.target
        {
            current.push(*pose);
            segments.push(segment_of(last.target, pose.target, current));
            current = vec![RoutePose {
                via_edge: None,
                edge_cost_m: 0.0,
                ..*pose
            }];
            continue;
        }
        current.push(*pose);
    }
    let target = current.last().map_or(terminal_target, |pose| pose.target);
    segments.push(segment_of(target, target, current));
    segments
}

fn segment_of(from_target: NodeId, to_target: NodeId, poses: Vec<RoutePose>) -> Segment {
    let mut levels: Vec<NodeId> = poses.iter().map(|pose| pose.level).collect();
    levels.dedup();
    Segment {
        from_target,
        to_target,
        levels,
        poses,
    }
}
