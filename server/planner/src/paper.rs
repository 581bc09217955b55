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

use crate::index::{PoseIndex, distance_sq};
use crate::route::{GlobalRoute, RoutePose, Segment, Step, StepStats, Touched};
use crate::search::{Bans, Counters, Goal, Search, arc_usable, ban_between};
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

    /// The cheapest way inside `level` from `from` to one of `goals` (pose, finish cost).
    fn pose_walk(
        &mut self,
        level: NodeId,
        from: NodeId,
        goals: &[(NodeId, f64)],
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        let graph = self.graph(Scope::Within(level))?;
        let Some(source) = graph.index_of(from).and_then(u32_index) else {
            // A pose without edges in its level: it can only be its own goal.
            let stays = goals.iter().any(|(goal, _)| *goal == from);
            return Ok(stays.then(|| (Vec::new(), from)));
        };
        let goal_slots: Vec<Goal> = goals
            .iter()
            .filter_map(|(goal, finish_cost)| {
                let node = graph.index_of(*goal).and_then(u32_index)?;
                Some(Goal {
                    node,
                    finish_cost: *finish_cost,
                })
            })
            .collect();
        let Some(path) =
            self.search
                .shortest(&graph, source, &goal_slots, None, &mut self.acc.counters)
        else {
            return Ok(None);
        };
        let mut hops = Vec::with_capacity(path.arcs.len());
        for (step, arc) in path.arcs.iter().enumerate() {
            let arc = *arc as usize;
            let hop = path.nodes.get(step + 1).and_then(|head| {
                Some(Hop {
                    pose: graph.node_at(*head as usize)?,
                    edge: graph.edge_at(arc)?,
                    cost_m: graph.weights.get(arc).copied()?,
                })
            });
            let Some(hop) = hop else {
                return Err(PlanError::Inconsistent {
                    node_id: level,
                    reason: "a search path that leaves its level's graph".to_owned(),
                });
            };
            hops.push(hop);
        }
        let reached = hops.last().map_or(from, |hop| hop.pose);
        Ok(Some((hops, reached)))
    }

    /// The passable crossings of `scope` from a pose that `leaves` accepts to one that `enters`
    /// accepts.
    fn crossings(
        &mut self,
        scope: Scope,
        leaves: impl Fn(&Self, NodeId) -> bool,
        enters: impl Fn(&Self, NodeId) -> bool,
    ) -> Result<Vec<Crossing>> {
        let graph = self.graph(scope)?;
        let mut found = Vec::new();
        for slot in 0..graph.node_count() {
            let Some(exit) = graph.node_at(slot) else {
                continue;
            };
            if !leaves(self, exit) {
                continue;
            }
            for arc in graph.arcs(slot) {
                if !arc_usable(&graph, arc) {
                    continue;
                }
                let head = graph.targets.get(arc).copied().unwrap_or(u32::MAX) as usize;
                let (Some(entry), Some(edge), Some(cost_m)) = (
                    graph.node_at(head),
                    graph.edge_at(arc),
                    graph.weights.get(arc).copied(),
                ) else {
                    continue;
                };
                if enters(self, entry) {
                    found.push(Crossing {
                        exit,
                        entry,
                        edge,
                        cost_m,
                    });
                }
            }
        }
        Ok(found)
    }

    /// From `at` in level `from` across one Level-Level step into level `to`: out through the
    /// level's transition pose if it has a passable crossing into `to` and can be reached, else
    /// through the reachable exit whose reach plus crossing is cheapest.
    fn cross_level(
        &mut self,
        from: NodeId,
        at: NodeId,
        to: NodeId,
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        let crossings = self.crossings(
            Scope::between(from, to),
            |walk, pose| walk.level_of(pose) == Some(from),
            |walk, pose| walk.level_of(pose) == Some(to),
        )?;
        let mut goals: Vec<(NodeId, f64)> = Vec::new();
        for crossing in &crossings {
            match goals.iter_mut().find(|(exit, _)| *exit == crossing.exit) {
                Some((_, cost)) => *cost = cost.min(crossing.cost_m),
                None => goals.push((crossing.exit, crossing.cost_m)),
            }
        }
        let transition = self
            .index
            .level(from)
            .and_then(|level| level.transition_pose)
            .and_then(|pose| goals.iter().find(|(exit, _)| *exit == pose).copied());
        let through_transition = match transition {
            Some(goal) => self.pose_walk(from, at, &[goal])?,
            None => None,
        };
        let walked = match through_transition {
            Some(walked) => Some(walked),
            None => self.pose_walk(from, at, &goals)?,
        };
        let Some((mut hops, exit)) = walked else {
            return Ok(None);
        };
        let Some(crossing) = cheapest_from(&crossings, exit) else {
            return Ok(None);
        };
        hops.push(Hop {
            pose: crossing.entry,
            edge: crossing.edge,
            cost_m: crossing.cost_m,
        });
        Ok(Some((hops, crossing.entry)))
    }

    /// Inside `target`, from `at` in level `from` to level `to` along `G_L`, repairing the level
    /// sequence when a crossing cannot be reached. Returns the hops and the pose arrived at.
    fn cross_levels(
        &mut self,
        target: NodeId,
        from: NodeId,
        at: NodeId,
        to: NodeId,
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        if from == to {
            return Ok(Some((Vec::new(), at)));
        }
        if self.no_level_way.contains(&(at, to)) {
            return Ok(None);
        }
        let found = self.level_route(target, from, at, to)?;
        if found.is_none() {
            self.no_level_way.insert((at, to));
        }
        Ok(found)
    }

    /// [`Walk::cross_levels`] without the memo.
    fn level_route(
        &mut self,
        target: NodeId,
        from: NodeId,
        at: NodeId,
        to: NodeId,
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        let levels = self.graph(Scope::Within(target))?;
        let (Some(source), Some(goal)) = (
            levels.index_of(from).and_then(u32_index),
            levels.index_of(to).and_then(u32_index),
        ) else {
            return Ok(None);
        };
        let goal = [Goal {
            node: goal,
            finish_cost: 0.0,
        }];
        let mut bans = Bans::default();
        // Every failed attempt bans at least one more Level-Level edge.
        for _ in 0..=levels.arc_count() / 2 {
            let Some(path) =
                self.search
                    .shortest(&levels, source, &goal, Some(&bans), &mut self.acc.counters)
            else {
                return Ok(None);
            };
            let sequence: Vec<NodeId> = path
                .nodes
                .iter()
                .filter_map(|slot| levels.node_at(*slot as usize))
                .collect();
            let mut hops = Vec::new();
            let mut here = at;
            let mut failed = None;
            for (step, pair) in sequence.windows(2).enumerate() {
                let [level, next] = pair else {
                    continue;
                };
                match self.cross_level(*level, here, *next)? {
                    Some((more, arrived)) => {
                        hops.extend(more);
                        here = arrived;
                    }
                    None => {
                        failed = Some(step);
                        break;
                    }
                }
            }
            let Some(step) = failed else {
                return Ok(Some((hops, here)));
            };
            let (Some(&a), Some(&b)) = (path.nodes.get(step), path.nodes.get(step + 1)) else {
                return Ok(None);
            };
            ban_between(&levels, a, b, &mut bans);
        }
        Ok(None)
    }

    /// The local route of the segment `(from, to)`, from `at` in level `level` of `from` into
    /// `to`, not entering any of `banned_entries`. Returns the hops and the pose entered, or the
    /// first local search that failed (the one toward the preferred exit).
    fn segment(
        &mut self,
        from: NodeId,
        to: NodeId,
        level: NodeId,
        at: NodeId,
        banned_entries: &[NodeId],
    ) -> Result<Result<(Vec<Hop>, NodeId), NoWay>> {
        let mut crossings = self.crossings(
            Scope::between(from, to),
            |walk, pose| walk.target_of(pose) == Some(from),
            |walk, pose| walk.target_of(pose) == Some(to),
        )?;
        crossings.retain(|crossing| !banned_entries.contains(&crossing.entry));
        if crossings.is_empty() {
            return Ok(Err(NoWay {
                from: at,
                to,
                scope: Scope::between(from, to),
            }));
        }
        let next_at = self
            .index
            .target(to)
            .map_or([f64::NAN; 3], |target| target.position);
        let transition = self
            .index
            .target(from)
            .and_then(|target| target.transition_level);
        let is_exit = |pose: &NodeId| crossings.iter().any(|crossing| crossing.exit == *pose);
        // Exits of the transition level nearest the next target first (k-d tree), then any
        // other level's exits by distance.
        let mut ranked: Vec<NodeId> = transition
            .map(|level| self.index.level_poses_by_distance(level, next_at))
            .unwrap_or_default()
            .into_iter()
            .filter(is_exit)
            .collect();
        let mut others: Vec<(f64, NodeId)> = crossings
            .iter()
            .map(|crossing| crossing.exit)
            .filter(|exit| !ranked.contains(exit))
            .map(|exit| {
                let position = self.index.pose(exit).map(|pose| pose.position);
                let distance = position.map_or(f64::INFINITY, |at| distance_sq(at, next_at));
                (distance, exit)
            })
            .collect();
        others.sort_by(|(da, a), (db, b)| da.total_cmp(db).then(a.cmp(b)));
        others.dedup_by_key(|(_, exit)| *exit);
        ranked.extend(others.into_iter().map(|(_, exit)| exit));

        let mut first_failure = None;
        for exit in ranked {
            let exit_level = self.level_of_pose(exit)?;
            let Some((mut hops, here)) = self.cross_levels(from, level, at, exit_level)? else {
                first_failure.get_or_insert(NoWay {
                    from: at,
                    to: exit_level,
                    scope: Scope::Within(from),
                });
                continue;
            };
            let Some((more, _)) = self.pose_walk(exit_level, here, &[(exit, 0.0)])? else {
                first_failure.get_or_insert(NoWay {
                    from: here,
                    to: exit,
                    scope: Scope::Within(exit_level),
                });
                continue;
            };
            hops.extend(more);
            let Some(crossing) = cheapest_from(&crossings, exit) else {
                continue;
            };
            hops.push(Hop {
                pose: crossing.entry,
                edge: crossing.edge,
                cost_m: crossing.cost_m,
            });
            return Ok(Ok((hops, crossing.entry)));
        }
        Ok(Err(first_failure.unwrap_or(NoWay {
            from: at,
            to,
            scope: Scope::between(from, to),
        })))
    }

    /// Inside the terminal target, from `at` in `level` down to the terminal level and pose.
    fn terminal_walk(
        &mut self,
        terminal: &Terminal,
        level: NodeId,
        at: NodeId,
    ) -> Result<Result<(Vec<Hop>, NodeId), NoWay>> {
        let target = terminal.target;
        let Some((mut hops, here)) = self.cross_levels(target, level, at, terminal.level)? else {
            return Ok(Err(NoWay {
                from: at,
                to: terminal.level,
                scope: Scope::Within(target),
            }));
        };
        let Some(pose) = terminal.pose else {
            return Ok(Ok((hops, here)));
        };
        let Some((more, reached)) = self.pose_walk(terminal.level, here, &[(pose, 0.0)])? else {
            return Ok(Err(NoWay {
                from: here,
                to: pose,
                scope: Scope::Within(terminal.level),
            }));
        };
        hops.extend(more);
        Ok(Ok((hops, reached)))
    }

    /// The walk's next move from `at` (in `level`) at `position` of the global route: the
    /// segment into the next target, or the terminal walk in the last one.
    fn advance(
        &mut self,
        planned: &Planned,
        position: usize,
        level: NodeId,
        at: NodeId,
        terminal: &Terminal,
        banned_entries: &[NodeId],
    ) -> Result<Result<Advance, NoWay>> {
        let (Some(&from), next) = (
            planned.targets.get(position),
            planned.targets.get(position + 1),
        ) else {
            return Err(PlanError::Inconsistent {
                node_id: terminal.target,
                reason: "a walk past the end of its global route".to_owned(),
            });
        };
        Ok(match next {
            Some(&to) => self
                .segment(from, to, level, at, banned_entries)?
                .map(|(hops, entry)| Advance::Into { hops, entry }),
            None => self
                .terminal_walk(terminal, level, at)?
                .map(|(hops, final_pose)| Advance::Arrived { hops, final_pose }),
        })
    }

    /// The walk could not go on from the entry pose the last segment chose: redoes that segment
    /// into its other entry poses (at most [`MAX_ENTRY_ATTEMPTS`]) until one lets the walk go
    /// on. Returns the redone segment and the move it allows.
    fn other_entry(
        &mut self,
        planned: &Planned,
        legs: &[Leg],
        terminal: &Terminal,
    ) -> Result<Option<(Leg, Advance)>> {
        let Some(previous) = legs.last() else {
            return Ok(None);
        };
        let mut banned = vec![previous.entry];
        for _ in 0..MAX_ENTRY_ATTEMPTS {
            let redone = self.segment(
                previous.from_target,
                previous.to_target,
                previous.start_level,
                previous.start,
                &banned,
            )?;
            let Ok((hops, entry)) = redone else {
                return Ok(None);
            };
            let entry_level = self.level_of_pose(entry)?;
            if let Ok(next) =
                self.advance(planned, legs.len(), entry_level, entry, terminal, &[])?
            {
                let leg = Leg {
                    hops,
                    entry,
                    entry_level,
                    ..previous.clone()
                };
                return Ok(Some((leg, next)));
            }
            banned.push(entry);
        }
        Ok(None)
    }

    /// Bans the Target-Target edge the walk could not get along (for a failed terminal walk,
    /// the edge into the terminal target) and replans the rest of the global route from its
    /// first target. Where no route is left from there, steps back a segment and bans the edge
    /// into that target. Every ban counts against `max_replans`. Returns the target it gave up
    /// at, if it did.
    fn replan(
        &mut self,
        planned: &mut Planned,
        legs: &mut Vec<Leg>,
        bans: &mut Bans,
        replans: &mut usize,
        max_replans: usize,
        terminal_target: NodeId,
    ) -> Result<Option<NodeId>> {
        let mut position = legs.len();
        if planned.targets.get(position + 1).is_none() {
            let Some(previous) = position.checked_sub(1) else {
                return Ok(planned.targets.get(position).copied());
            };
            position = previous;
        }
        loop {
            let (Some(&from), Some(&to)) = (
                planned.targets.get(position),
                planned.targets.get(position + 1),
            ) else {
                return Ok(Some(terminal_target));
            };
            *replans += 1;
            if *replans > max_replans {
                return Ok(Some(from));
            }
            let graph = self.graph(Scope::Global)?;
            if let (Some(a), Some(b)) = (
                graph.index_of(from).and_then(u32_index),
                graph.index_of(to).and_then(u32_index),
            ) {
                ban_between(&graph, a, b, bans);
            }
            if let Some((tail, tail_costs)) = self
                .global(from, terminal_target, 0, bans)?
                .into_iter()
                .next()
            {
                planned.targets.truncate(position);
                planned.targets.extend(tail);
                planned.hop_costs.truncate(position);
                planned.hop_costs.extend(tail_costs);
                legs.truncate(position);
                return Ok(None);
            }
            let Some(previous) = position.checked_sub(1) else {
                return Ok(Some(from));
            };
            position = previous;
        }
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
    pub(crate) fn plan(
        &mut self,
        start: &Localized,
        terminal: &Terminal,
        alternatives: usize,
        max_replans: usize,
        eager_segments: Option<usize>,
    ) -> Result<Outcome> {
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
        let mut planned = Planned { targets, hop_costs };
        let alternatives: Vec<GlobalRoute> = routes
            .map(|(targets, costs)| GlobalRoute {
                targets,
                cost_m: costs.iter().sum(),
            })
            .collect();
        self.finish_step(Step::Global);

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
        let arrived = loop {
            let (level, at) = here(&legs);
            let next = match self.advance(&planned, legs.len(), level, at, terminal, &[])? {
                Ok(next) => next,
                Err(failure) => {
                    first_failure.get_or_insert(failure);
                    // Another entry into this target first: the closest pose of it that can
                    // be reached *and* gone on from.
                    let Some((leg, next)) = self.other_entry(&planned, &legs, terminal)? else {
                        let gave_up = self.replan(
                            &mut planned,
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
            let (position, (level, at)) = (legs.len(), here(&legs));
            match next {
                Advance::Into { hops, entry } => {
                    let (Some(&from_target), Some(&to_target)) = (
                        planned.targets.get(position),
                        planned.targets.get(position + 1),
                    ) else {
                        return Err(PlanError::Inconsistent {
                            node_id: terminal.target,
                            reason: "a segment past the end of its global route".to_owned(),
                        });
                    };
                    let leg = Leg {
                        from_target,
                        to_target,
                        start_level: level,
                        start: at,
                        hops,
                        entry,
                        entry_level: self.level_of_pose(entry)?,
                        global_cost_m: planned.hop_costs.get(position).copied().unwrap_or(0.0),
                    };
                    self.push_leg(&mut legs, leg);
                    if eager_segments.is_some_and(|eager| legs.len() >= eager) {
                        // The later segments are planned as the robot advances.
                        break None;
                    }
                }
                Advance::Arrived { hops, final_pose } => break Some((at, hops, final_pose)),
            }
        };

        let target = terminal.target;
        let mut segments = Vec::with_capacity(legs.len() + 1);
        for leg in &legs {
            segments.push(self.make_segment(
                leg.from_target,
                leg.to_target,
                leg.start,
                &leg.hops,
            )?);
        }
        let Some((at, hops, final_pose)) = arrived else {
            return Ok(Outcome {
                global_cost_m: planned.hop_costs.iter().sum(),
                targets: planned.targets,
                alternatives,
                segments,
                final_pose: None,
            });
        };
        segments.push(self.make_segment(target, target, at, &hops)?);
        self.finish_step(Step::Terminal { target });
        let mut followed = vec![start.target];
        followed.extend(legs.iter().map(|leg| leg.to_target));
        Ok(Outcome {
            targets: followed,
            global_cost_m: legs.iter().map(|leg| leg.global_cost_m).sum(),
            alternatives,
            segments,
            final_pose: Some(final_pose),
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
