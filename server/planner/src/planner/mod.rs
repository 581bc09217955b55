//! The one planning interface, over the exact hierarchical planner (`spade`), the paper's walk
//! (`paper`) and the two flat baselines.

mod baselines;
mod spade;

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;
use std::time::Instant;

use spade_model::read::SceneRead;
use spade_model::{EdgeId, NodeId, TraversalStatus};

use crate::exact::ExactState;
use crate::flat::FlatGraph;
use crate::index::PoseIndex;
use crate::overlay::{Customised, Overlay};
use crate::resolve::resolve;
use crate::route::{Route, RoutePose, Segment, Step, StepStats, Touched};
use crate::search::Search;
use crate::{Goal, Localized, PlanError, Result, Terminal, parse_goal, scene_error, shown};

use spade::Memo;

/// Which planner answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PlannerKind {
    /// Exact and hierarchical: the start and goal targets' pose graphs and the overlay of every
    /// target's boundary between them ([`Overlay`]), then the route unpacked through only the
    /// targets on the way. The default.
    Spade,
    /// The paper's walk: a global route on the target graph, then per segment the local layer
    /// graphs by the paper's rules (heuristics: its routes can cost more than the optimum, and
    /// it can miss a route on maps whose Level-0s come in pieces).
    Paper,
    /// Dijkstra over the whole pose layer of the multi-domain graph, filtering on the fly.
    Flat,
    /// Dijkstra over the traversable pose subgraph.
    FlatSubsampled,
}

impl PlannerKind {
    /// Every kind.
    pub const ALL: [PlannerKind; 4] = [
        PlannerKind::Spade,
        PlannerKind::Paper,
        PlannerKind::Flat,
        PlannerKind::FlatSubsampled,
    ];

    /// The name used on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            PlannerKind::Spade => "spade",
            PlannerKind::Paper => "paper",
            PlannerKind::Flat => "flat",
            PlannerKind::FlatSubsampled => "flat-subsampled",
        }
    }

    /// Whether this kind plans on the target graph and reports its global route's
    /// alternatives and eager segments (spade and paper).
    pub fn is_hierarchical(self) -> bool {
        match self {
            PlannerKind::Spade | PlannerKind::Paper => true,
            PlannerKind::Flat | PlannerKind::FlatSubsampled => false,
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
#[error("unknown planner `{0}`: expected spade, paper, flat or flat-subsampled")]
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
    /// How many next-best loopless global routes to report besides the best (Yen on the target
    /// graph); spade and paper only; at most [`MAX_ALTERNATIVES`].
    ///
    /// They are not free: each one is a Yen iteration, a spur search over the target graph from
    /// every target of the previous route, so it costs about as many global searches as the
    /// route has targets (the planner suite measures them).
    pub alternatives: usize,
    /// Paper only: how many times a plan may ban a Target-Target edge whose segment has no
    /// local route and replan globally before it gives up.
    pub max_replans: usize,
    /// Spade and paper only: unpack the local routes of at most this many segments of the
    /// route (`None`: all of them, down to the terminal pose). A navigation session unpacks one:
    /// the later segments' local graphs are read as the robot advances, not when it replans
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

/// A planner over one map: the index built once; the exact planner's overlay, brought up to
/// date from the scene's changes by the first plan after [`SceneRead::revision`] moves; a flat
/// baseline's graph, rebuilt then (so a status change is seen); and search state reused across
/// queries. Clones share the index, the overlay and the graph and start with fresh search state,
/// so each thread can hold its own.
///
/// The index holds the nodes: build a new planner when nodes are added or removed.
#[derive(Debug)]
pub struct Planner {
    kind: PlannerKind,
    index: Arc<PoseIndex>,
    /// Spade's overlay; the paper walk's too once a failure needed it.
    overlay: Option<Arc<Overlay>>,
    flat: Option<Arc<FlatGraph>>,
    search: Search,
    exact: ExactState,
    /// The last exact route, to answer the next plan from a pose on it without searching.
    memo: Option<Memo>,
    customised: Customised,
    last: Touched,
}

impl Clone for Planner {
    fn clone(&self) -> Planner {
        Planner {
            kind: self.kind,
            index: self.index.clone(),
            overlay: self.overlay.clone(),
            flat: self.flat.clone(),
            search: Search::default(),
            exact: ExactState::default(),
            memo: None,
            customised: Customised::default(),
            last: Touched::default(),
        }
    }
}

fn micros_since(started: Instant) -> u64 {
    u64::try_from(started.elapsed().as_micros()).unwrap_or(u64::MAX)
}

impl Planner {
    /// A planner of `kind` over `scene`: builds its [`PoseIndex`] and, for spade its
    /// [`Overlay`], for a flat baseline its pose-layer graph.
    ///
    /// # Errors
    /// As [`PoseIndex::build`], [`Overlay::build`] and [`FlatGraph::build`].
    pub fn new<S: SceneRead>(scene: &S, kind: PlannerKind) -> Result<Planner> {
        let index = Arc::new(PoseIndex::build(scene)?);
        Planner::with_index(scene, index, kind)
    }

    /// A planner sharing an index already built for this revision (planners of several kinds
    /// over one map); spade builds its overlay.
    ///
    /// # Errors
    /// As [`Overlay::build`] and [`FlatGraph::build`].
    pub fn with_index<S: SceneRead>(
        scene: &S,
        index: Arc<PoseIndex>,
        kind: PlannerKind,
    ) -> Result<Planner> {
        let overlay = match kind {
            PlannerKind::Spade => Some(Arc::new(Overlay::build(scene)?.0)),
            PlannerKind::Paper | PlannerKind::Flat | PlannerKind::FlatSubsampled => None,
        };
        Planner::with_parts(scene, index, overlay, kind)
    }

    /// A planner sharing an index and an overlay already built (a server's planners share
    /// both); an overlay of an older revision is brought up to date by the first plan.
    ///
    /// # Errors
    /// As [`FlatGraph::build`] for a flat baseline; as [`Overlay::build`] for spade when
    /// `overlay` is `None`.
    pub fn with_parts<S: SceneRead>(
        scene: &S,
        index: Arc<PoseIndex>,
        overlay: Option<Arc<Overlay>>,
        kind: PlannerKind,
    ) -> Result<Planner> {
        let flat = match kind {
            PlannerKind::Spade | PlannerKind::Paper => None,
            PlannerKind::Flat => Some(Arc::new(FlatGraph::build(scene, &index, false)?)),
            PlannerKind::FlatSubsampled => Some(Arc::new(FlatGraph::build(scene, &index, true)?)),
        };
        let overlay = match (kind, overlay) {
            (PlannerKind::Spade, None) => Some(Arc::new(Overlay::build(scene)?.0)),
            (_, overlay) => overlay,
        };
        Ok(Planner {
            kind,
            index,
            overlay,
            flat,
            search: Search::default(),
            exact: ExactState::default(),
            memo: None,
            customised: Customised::default(),
            last: Touched::default(),
        })
    }

    /// What the last [`Planner::plan_from`] or [`Planner::plan_segment`] touched, whether it
    /// returned a route or failed: a failed search did its work too, and a replanning event
    /// counts it (a route's own [`Route::touched`] says the same for a success).
    pub fn last_touched(&self) -> Touched {
        self.last
    }

    /// What bringing the overlay up to date customised in the last plan (nothing when it was
    /// current).
    pub fn last_customised(&self) -> Customised {
        self.customised
    }

    /// Tells a flat baseline of one status write it did not make through the planner: when its
    /// graph reflects `revision_before` (the scene's revision just before the write), the
    /// edge's arcs are patched in place and the graph restamped with `revision_after` (what
    /// the write returned), so the next plan searches at once instead of rebuilding the whole
    /// graph. Otherwise (another change came between) nothing is patched and the next plan
    /// rebuilds. Spade and paper do nothing: spade's overlay follows the scene's changes, and
    /// the paper walk reads the scene's local graphs at each plan.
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

    /// Forgets the last exact route, so that the next plan searches again even from a pose of
    /// it to the same goal (a benchmark timing the search does this before each plan).
    pub fn forget_last_route(&mut self) {
        self.memo = None;
    }

    /// Plans on `overlay` from now on if it is newer than the planner's own (another planner
    /// brought it up to date first), so that a write is customised once.
    pub fn adopt_overlay(&mut self, overlay: &Arc<Overlay>) {
        let older = self
            .overlay
            .as_ref()
            .is_none_or(|own| own.revision() < overlay.revision());
        if older {
            self.overlay = Some(overlay.clone());
        }
    }

    /// Spade's overlay (the revision it reflects is [`Overlay::revision`]); `None` for the other
    /// kinds unless the paper walk needed one to explain a failure.
    pub fn overlay(&self) -> Option<&Arc<Overlay>> {
        self.overlay.as_ref()
    }

    /// The flat baseline's graph; `None` for spade and paper.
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
        let localize_step = instant_step(Step::Localize, started);
        let resolve_started = Instant::now();
        let terminal = resolve(scene, &self.index, goal, localized.position)?;
        let resolve_step = instant_step(Step::Resolve, resolve_started);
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
    /// [`PlanError::InvalidOption`], [`PlanError::NotPlannable`] for a terminal level without
    /// poses, [`PlanError::NoPath`] (with its reason: the same for every kind, but that the
    /// paper walk can give up where a route exists), [`PlanError::Inconsistent`] or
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
        self.customised = Customised::default();
        options.validate()?;
        let planned = match self.kind {
            PlannerKind::Spade => self.plan_exact(scene, start, terminal, options),
            PlannerKind::Paper => self.plan_paper(scene, start, terminal, options),
            PlannerKind::Flat | PlannerKind::FlatSubsampled => {
                self.plan_flat(scene, start, terminal, &[])
            }
        };
        self.last.micros = micros_since(started);
        let mut route = planned?;
        route.micros = micros_since(started);
        Ok(route)
    }

    /// Plans only the local route of the segment from an already localised robot into the
    /// next target `to_target`, without the global route: what a local replan needs when the
    /// segment's pose edge is blocked and the target sequence stays. Spade and paper search the
    /// current target's pose graph and its crossings into `to_target`, ending at the pose the
    /// crossing enters (paper: by its walk's rules); a flat baseline searches its whole graph
    /// to the poses of `to_target`'s transition level. The route has that one segment and is not
    /// [`Route::complete`].
    ///
    /// # Errors
    /// [`PlanError::NoPath`] (reason [`crate::NoPathReason::NoSegment`]) when no local route
    /// leads into `to_target`; [`PlanError::UnknownNode`] for a `to_target` that is not a
    /// target; [`PlanError::Inconsistent`] or [`PlanError::Scene`].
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
    /// decision costs one durable write. The route never uses an avoided edge.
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
        self.customised = Customised::default();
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
        let planned = match self.kind {
            PlannerKind::Spade => self.segment_exact(scene, start, to_target, avoid_edges),
            PlannerKind::Paper => self.segment_paper(scene, start, to_target, avoid_edges),
            PlannerKind::Flat | PlannerKind::FlatSubsampled => {
                self.plan_flat(scene, start, &terminal, avoid_edges)
            }
        };
        self.last.micros = micros_since(started);
        let mut route = planned.map_err(|error| {
            if let PlanError::NoPath { from, to, .. } = &error {
                PlanError::NoPath {
                    from: *from,
                    to: *to,
                    reason: crate::NoPathReason::NoSegment { into: to_target },
                }
            } else {
                error
            }
        })?;
        route.micros = micros_since(started);
        Ok(route)
    }

    /// The overlay for the scene's current revision, brought up to date first if the scene
    /// moved on since it was built (built if the planner has none).
    fn current_overlay<S: SceneRead>(&mut self, scene: &S) -> Result<Arc<Overlay>> {
        let revision = scene.revision().map_err(scene_error)?;
        let (overlay, customised) = match &self.overlay {
            Some(overlay) if overlay.revision() == revision => return Ok(overlay.clone()),
            Some(overlay) => overlay.updated(scene)?,
            None => Overlay::build(scene)?,
        };
        let overlay = Arc::new(overlay);
        self.customised = customised;
        self.overlay = Some(overlay.clone());
        Ok(overlay)
    }
}

/// A step that searched nothing (localisation, goal resolution), timed from `started`.
fn instant_step(step: Step, started: Instant) -> StepStats {
    StepStats {
        step,
        touched: Touched {
            micros: micros_since(started),
            ..Touched::default()
        },
        scopes_loaded: Vec::new(),
    }
}

/// A pose sequence cut into segments where it crosses from one target into another, the last
/// one inside the final target (as the walk's terminal segment); a route cut at its eager
/// segments (`complete` false) ends with the segment into its last target instead.
fn split_by_target(poses: &[RoutePose], terminal_target: NodeId, complete: bool) -> Vec<Segment> {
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
    if complete || segments.is_empty() {
        let target = current.last().map_or(terminal_target, |pose| pose.target);
        segments.push(segment_of(target, target, current));
    }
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
