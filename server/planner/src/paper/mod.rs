//! The paper's walk (planner kind `paper`): a global route on the target graph, then per
//! segment a local route through only the local graphs on the way (DESIGN.md, "The planner",
//! steps 3-6), by the rules documented in the crate docs ("The rules of the paper's walk").
//! Its rules are heuristics that assume connected, convex Level-0s; it stays so that the
//! paper's figures and the earlier benchmarks can be reproduced.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::Instant;

use spade_model::read::SceneRead;
use spade_model::{CsrGraph, EdgeId, NodeId, STATUS_BLOCKED, Scope, TaskMode};

use crate::index::PoseIndex;
use crate::route::{GlobalRoute, RoutePose, Segment, Step, StepStats, Touched};
use crate::search::{Bans, Counters, Search};
mod local;

use crate::{Destination, Localized, NoPathReason, PlanError, Result, Terminal, scene_error};

/// One move of a local route: the pose arrived at and the edge taken.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Hop {
    pose: NodeId,
    edge: EdgeId,
    cost_m: f64,
}

/// A crossing arc out of a local graph: `exit` on this side, `entry` on the other.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Crossing {
    exit: NodeId,
    entry: NodeId,
    edge: EdgeId,
    cost_m: f64,
}

/// A local search the walk could not complete: a `NoPath` in a local graph (`Scope::Within`
/// a level or a target) or across one (`Scope::Between` two targets: no passable crossing).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct NoWay {
    from: NodeId,
    to: NodeId,
    scope: Scope,
}

impl NoWay {
    /// The walk's failure; [`crate::Planner`] names the start pose and the destination, and
    /// says whether a route exists at all.
    fn error(self) -> PlanError {
        gave_up(self.from, self.to, self.scope)
    }
}

fn gave_up(from: NodeId, to: NodeId, scope: Scope) -> PlanError {
    PlanError::NoPath {
        from,
        to: Destination::Pose(to),
        reason: NoPathReason::WalkGaveUp { scope },
    }
}

/// The local route of one global segment, and where it started (to redo it into another
/// entry pose).
#[derive(Clone, Debug)]
struct Leg {
    from_target: NodeId,
    to_target: NodeId,
    start_level: NodeId,
    start: NodeId,
    hops: Vec<Hop>,
    entry: NodeId,
    entry_level: NodeId,
    /// The cost of the Target-Target edge the segment realises.
    global_cost_m: f64,
}

/// One move of the walk: into the next target, or to the terminal pose.
enum Advance {
    Into { hops: Vec<Hop>, entry: NodeId },
    Arrived { hops: Vec<Hop>, final_pose: NodeId },
}

/// Where the terminal walk started, its hops, and the pose it arrived at.
struct Arrival {
    start: NodeId,
    hops: Vec<Hop>,
    final_pose: NodeId,
}

/// The global route the walk follows: targets, and the cost of each Target-Target hop.
struct Planned {
    targets: Vec<NodeId>,
    hop_costs: Vec<f64>,
}

/// How many other entry poses a segment is redone into when the walk cannot go on from the one
/// it chose, before the walk bans a Target-Target edge instead.
const MAX_ENTRY_ATTEMPTS: usize = 4;

/// What the spade planner returns besides the steps.
pub(crate) struct Outcome {
    pub targets: Vec<NodeId>,
    pub global_cost_m: f64,
    pub alternatives: Vec<GlobalRoute>,
    pub segments: Vec<Segment>,
    /// The terminal pose; `None` when the plan stopped at its eager segments.
    pub final_pose: Option<NodeId>,
}

struct StepAcc {
    counters: Counters,
    graphs: u64,
    exposed: u64,
    scopes: Vec<Scope>,
    started: Instant,
}

impl StepAcc {
    fn new() -> StepAcc {
        StepAcc {
            counters: Counters::default(),
            graphs: 0,
            exposed: 0,
            scopes: Vec::new(),
            started: Instant::now(),
        }
    }
}

pub(crate) struct Walk<'a, S: SceneRead> {
    scene: &'a S,
    index: &'a PoseIndex,
    search: &'a mut Search,
    loaded: HashMap<Scope, Arc<CsrGraph>>,
    /// `(pose, level)` pairs `cross_levels` found no way between in this plan (the scene does
    /// not change during one), so replans that meet them again do not search again.
    no_level_way: HashSet<(NodeId, NodeId)>,
    /// Edges the plan treats as Blocked whatever the scene says ([`Walk::avoiding`]).
    avoid: &'a [EdgeId],
    acc: StepAcc,
    steps: Vec<StepStats>,
}

fn u32_index(index: usize) -> Option<u32> {
    u32::try_from(index).ok()
}

impl<'a, S: SceneRead> Walk<'a, S> {
    pub(crate) fn new(scene: &'a S, index: &'a PoseIndex, search: &'a mut Search) -> Self {
        Walk {
            scene,
            index,
            search,
            loaded: HashMap::new(),
            no_level_way: HashSet::new(),
            avoid: &[],
            acc: StepAcc::new(),
            steps: Vec::new(),
        }
    }

    /// The walk with `avoid` treated as Blocked: every local graph holding one of them is
    /// searched as a copy with their arcs Blocked (the scene's graph is not touched).
    pub(crate) fn avoiding(mut self, avoid: &'a [EdgeId]) -> Self {
        self.avoid = avoid;
        self
    }

    fn finish_step(&mut self, step: Step) {
        let acc = std::mem::replace(&mut self.acc, StepAcc::new());
        let mut scopes = acc.scopes;
        scopes.sort_unstable();
        self.steps.push(StepStats {
            step,
            touched: Touched {
                graphs_loaded: acc.graphs,
                nodes_settled: acc.counters.settled,
                edges_relaxed: acc.counters.relaxed,
                edges_exposed: acc.exposed,
                micros: u64::try_from(acc.started.elapsed().as_micros()).unwrap_or(u64::MAX),
            },
            scopes_loaded: scopes,
        });
    }

    pub(crate) fn into_steps(self) -> Vec<StepStats> {
        self.steps
    }

    /// Everything the walk touched so far, its finished steps and the one in progress (a
    /// failed plan's work is in the latter); micros are left to the caller.
    pub(crate) fn total(&self) -> Touched {
        let mut total = Touched::default();
        for step in &self.steps {
            total.add(&step.touched);
        }
        total.add(&Touched {
            graphs_loaded: self.acc.graphs,
            nodes_settled: self.acc.counters.settled,
            edges_relaxed: self.acc.counters.relaxed,
            edges_exposed: self.acc.exposed,
            micros: 0,
        });
        total.micros = 0;
        total
    }

    /// The local route of the one segment from `start` into `to`, without a global route.
    pub(crate) fn segment_only(&mut self, start: &Localized, to: NodeId) -> Result<Segment> {
        let from = start.target;
        let (hops, _) = self
            .segment(from, to, start.level, start.pose, &[])?
            .map_err(NoWay::error)?;
        let segment = self.make_segment(from, to, start.pose, &hops)?;
        self.finish_step(Step::Segment {
            index: 0,
            from_target: from,
            to_target: to,
        });
        Ok(segment)
    }

    /// A local graph for path finding, loaded at most once per plan and counted when it is.
    fn graph(&mut self, scope: Scope) -> Result<Arc<CsrGraph>> {
        if let Some(graph) = self.loaded.get(&scope) {
            return Ok(graph.clone());
        }
        let mut graph = self
            .scene
            .local_graph(scope, TaskMode::PathFinding)
            .map_err(scene_error)?;
        if !self.avoid.is_empty() {
            let avoided: Vec<usize> = graph
                .edge_ids
                .iter()
                .enumerate()
                .filter(|(_, edge_id)| self.avoid.contains(&EdgeId(**edge_id)))
                .map(|(arc, _)| arc)
                .collect();
            if !avoided.is_empty() {
                let patched = Arc::make_mut(&mut graph);
                for arc in avoided {
                    if let Some(status) = patched.status.get_mut(arc) {
                        *status = STATUS_BLOCKED;
                    }
                }
            }
        }
        self.acc.graphs += 1;
        self.acc.exposed += (graph.arc_count() / 2) as u64;
        self.acc.scopes.push(scope);
        self.loaded.insert(scope, graph.clone());
        Ok(graph)
    }

    fn level_of(&self, pose: NodeId) -> Option<NodeId> {
        self.index.pose(pose).map(|entry| entry.level)
    }

    fn target_of(&self, pose: NodeId) -> Option<NodeId> {
        self.index.pose(pose).map(|entry| entry.target)
    }

    fn level_of_pose(&self, pose: NodeId) -> Result<NodeId> {
        self.level_of(pose).ok_or_else(|| missing_pose(pose))
    }

    fn route_pose(&self, pose: NodeId, via: Option<(EdgeId, f64)>) -> Result<RoutePose> {
        route_pose(self.index, pose, via)
    }

    fn make_segment(
        &self,
        from_target: NodeId,
        to_target: NodeId,
        start: NodeId,
        hops: &[Hop],
    ) -> Result<Segment> {
        let mut poses = Vec::with_capacity(hops.len() + 1);
        poses.push(self.route_pose(start, None)?);
        for hop in hops {
            poses.push(self.route_pose(hop.pose, Some((hop.edge, hop.cost_m)))?);
        }
        let mut levels: Vec<NodeId> = poses.iter().map(|pose| pose.level).collect();
        levels.dedup();
        Ok(Segment {
            from_target,
            to_target,
            levels,
            poses,
        })
    }

    /// Global routes from `from` to `to` on the target graph: the best, then up to
    /// `alternatives` more (Yen), avoiding `bans`.
    fn global(
        &mut self,
        from: NodeId,
        to: NodeId,
        alternatives: usize,
        bans: &Bans,
    ) -> Result<Vec<(Vec<NodeId>, Vec<f64>)>> {
        if from == to {
            return Ok(vec![(vec![from], Vec::new())]);
        }
        let graph = self.graph(Scope::Global)?;
        let (Some(source), Some(goal)) = (
            graph.index_of(from).and_then(u32_index),
            graph.index_of(to).and_then(u32_index),
        ) else {
            return Ok(Vec::new());
        };
        let paths = self.search.k_shortest(
            &graph,
            source,
            goal,
            alternatives.saturating_add(1),
            bans,
            &mut self.acc.counters,
        );
        Ok(paths
            .into_iter()
            .map(|path| {
                let targets = path
                    .nodes
                    .iter()
                    .filter_map(|slot| graph.node_at(*slot as usize))
                    .collect();
                let costs = path
                    .arcs
                    .iter()
                    .filter_map(|arc| graph.weights.get(*arc as usize).copied())
                    .collect();
                (targets, costs)
            })
            .collect())
    }

    /// A segment's leg, once its local route is found, and its step closed.
    fn push_leg(&mut self, legs: &mut Vec<Leg>, leg: Leg) {
        self.finish_step(Step::Segment {
            index: legs.len(),
            from_target: leg.from_target,
            to_target: leg.to_target,
        });
        legs.push(leg);
    }

    /// Plans from `start` to `terminal`.
    /// Plans from `start` to `terminal`: the global route (DESIGN.md's steps 3-4), the local
    /// route of each segment along it (step 5, repairing it where the walk cannot go on), then
    /// the walk down to the terminal pose (step 6).
    pub(crate) fn plan(
        &mut self,
        start: &Localized,
        terminal: &Terminal,
        alternatives: usize,
        max_replans: usize,
        eager_segments: Option<usize>,
    ) -> Result<Outcome> {
        let (mut planned, alternatives) = self.global_route(start, terminal, alternatives)?;
        let (legs, arrived) =
            self.walk_segments(&mut planned, start, terminal, max_replans, eager_segments)?;
        self.outcome(start, terminal, planned, alternatives, &legs, arrived)
    }

    /// Steps 3-4: the best global route and its alternatives.
    fn global_route(
        &mut self,
        start: &Localized,
        terminal: &Terminal,
        alternatives: usize,
    ) -> Result<(Planned, Vec<GlobalRoute>)> {
        let mut routes = self
            .global(
                start.target,
                terminal.target,
                alternatives,
                &Bans::default(),
            )?
            .into_iter();
        let Some((targets, hop_costs)) = routes.next() else {
            return Err(gave_up(start.target, terminal.target, Scope::Global));
        };
        let alternatives: Vec<GlobalRoute> = routes
            .map(|(targets, costs)| GlobalRoute {
                targets,
                cost_m: costs.iter().sum(),
            })
            .collect();
        self.finish_step(Step::Global);
        Ok((Planned { targets, hop_costs }, alternatives))
    }

    /// Step 5: the segments' local routes along `planned`, into another entry or a replanned
    /// global route where the walk cannot go on, until the terminal walk arrives (its start,
    /// hops and final pose) or `eager_segments` are planned (`None`).
    fn walk_segments(
        &mut self,
        planned: &mut Planned,
        start: &Localized,
        terminal: &Terminal,
        max_replans: usize,
        eager_segments: Option<usize>,
    ) -> Result<(Vec<Leg>, Option<Arrival>)> {
        let mut global_bans = Bans::default();
        let mut replans = 0;
        let mut legs: Vec<Leg> = Vec::new();
        let mut first_failure: Option<NoWay> = None;
        // Where the robot is after the legs walked so far: (level, pose).
        let here = |legs: &[Leg]| {
            legs.last().map_or((start.level, start.pose), |leg| {
                (leg.entry_level, leg.entry)
            })
        };
        loop {
            let (level, at) = here(&legs);
            let next = match self.advance(planned, legs.len(), level, at, terminal, &[])? {
                Ok(next) => next,
                Err(failure) => {
                    first_failure.get_or_insert(failure);
                    // Another entry into this target first: the closest pose of it that can
                    // be reached *and* gone on from.
                    let Some((leg, next)) = self.other_entry(planned, &legs, terminal)? else {
                        let gave_up = self.replan(
                            planned,
                            &mut legs,
                            &mut global_bans,
                            &mut replans,
                            max_replans,
                            terminal.target,
                        )?;
                        if let Some(at_target) = gave_up {
                            return Err(give_up_error(first_failure, at_target, terminal));
                        }
                        continue;
                    };
                    legs.pop();
                    self.push_leg(&mut legs, leg);
                    next
                }
            };
            // Another entry may have moved the robot: from here on, where the move starts.
            let (level, at) = here(&legs);
            match next {
                Advance::Into { hops, entry } => {
                    let leg =
                        self.leg_into(planned, legs.len(), level, at, hops, entry, terminal)?;
                    self.push_leg(&mut legs, leg);
                    if eager_segments.is_some_and(|eager| legs.len() >= eager) {
                        // The later segments are planned as the robot advances.
                        return Ok((legs, None));
                    }
                }
                Advance::Arrived { hops, final_pose } => {
                    return Ok((
                        legs,
                        Some(Arrival {
                            start: at,
                            hops,
                            final_pose,
                        }),
                    ));
                }
            }
        }
    }

    /// The leg of segment `position` of `planned`, from `at` in `level` through `hops` into
    /// `entry`.
    #[allow(clippy::too_many_arguments)]
    fn leg_into(
        &self,
        planned: &Planned,
        position: usize,
        level: NodeId,
        at: NodeId,
        hops: Vec<Hop>,
        entry: NodeId,
        terminal: &Terminal,
    ) -> Result<Leg> {
        let (Some(&from_target), Some(&to_target)) = (
            planned.targets.get(position),
            planned.targets.get(position + 1),
        ) else {
            return Err(PlanError::Inconsistent {
                node_id: terminal.target,
                reason: "a segment past the end of its global route".to_owned(),
            });
        };
        Ok(Leg {
            from_target,
            to_target,
            start_level: level,
            start: at,
            hops,
            entry,
            entry_level: self.level_of_pose(entry)?,
            global_cost_m: planned.hop_costs.get(position).copied().unwrap_or(0.0),
        })
    }

    /// Step 6 and the route: the legs' segments, then the terminal walk's, when it arrived.
    fn outcome(
        &mut self,
        start: &Localized,
        terminal: &Terminal,
        planned: Planned,
        alternatives: Vec<GlobalRoute>,
        legs: &[Leg],
        arrived: Option<Arrival>,
    ) -> Result<Outcome> {
        let target = terminal.target;
        let mut segments = Vec::with_capacity(legs.len() + 1);
        for leg in legs {
            segments.push(self.make_segment(
                leg.from_target,
                leg.to_target,
                leg.start,
                &leg.hops,
            )?);
        }
        let Some(arrival) = arrived else {
            return Ok(Outcome {
                global_cost_m: planned.hop_costs.iter().sum(),
                targets: planned.targets,
                alternatives,
                segments,
                final_pose: None,
            });
        };
        segments.push(self.make_segment(target, target, arrival.start, &arrival.hops)?);
        self.finish_step(Step::Terminal { target });
        let mut followed = vec![start.target];
        followed.extend(legs.iter().map(|leg| leg.to_target));
        Ok(Outcome {
            targets: followed,
            global_cost_m: legs.iter().map(|leg| leg.global_cost_m).sum(),
            alternatives,
            segments,
            final_pose: Some(arrival.final_pose),
        })
    }
}

/// A pose of the route, with where it is and the edge that reached it.
pub(crate) fn route_pose(
    index: &PoseIndex,
    pose: NodeId,
    via: Option<(EdgeId, f64)>,
) -> Result<RoutePose> {
    let entry = index.pose(pose).ok_or_else(|| missing_pose(pose))?;
    Ok(RoutePose {
        pose,
        level: entry.level,
        target: entry.target,
        position: entry.position,
        via_edge: via.map(|(edge, _)| edge),
        edge_cost_m: via.map_or(0.0, |(_, cost)| cost),
    })
}

/// The cheapest crossing leaving from `exit` (ties: lower entry id, then lower edge id).
fn cheapest_from(crossings: &[Crossing], exit: NodeId) -> Option<&Crossing> {
    crossings
        .iter()
        .filter(|crossing| crossing.exit == exit)
        .min_by(|a, b| {
            a.cost_m
                .total_cmp(&b.cost_m)
                .then(a.entry.cmp(&b.entry))
                .then(a.edge.cmp(&b.edge))
        })
}

pub(crate) fn missing_pose(pose: NodeId) -> PlanError {
    PlanError::Inconsistent {
        node_id: pose,
        reason: "a pose missing from the planner's index (rebuild it for this revision)".to_owned(),
    }
}

/// The error of a walk that gave up at `at_target`: its first failure if that was local (the
/// robot cannot get out of a level or a target, whichever target the global route tried
/// next), else `NoPath` on the target graph.
fn give_up_error(
    first_failure: Option<NoWay>,
    at_target: NodeId,
    terminal: &Terminal,
) -> PlanError {
    match first_failure {
        Some(
            failure @ NoWay {
                scope: Scope::Within(_),
                ..
            },
        ) => failure.error(),
        Some(NoWay { .. }) | None => gave_up(at_target, terminal.target, Scope::Global),
    }
}
