//! The SPADE planner proper: a global route on the target graph, then per segment a local
//! route through only the local graphs on the way (DESIGN.md, "The planner", steps 3-6).
//!
//! The rules it follows are documented in the crate docs ("The rules of the local walk").

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use spade_model::read::SceneRead;
use spade_model::{CsrGraph, EdgeId, NodeId, Scope, TaskMode};

use crate::index::{PoseIndex, distance_sq};
use crate::route::{GlobalRoute, RoutePose, Segment, Step, StepStats, Touched};
use crate::search::{Bans, Counters, Goal, Search, arc_usable, ban_between};
use crate::{Localized, PlanError, Result, Terminal, scene_error};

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

/// What the spade planner returns besides the steps.
pub(crate) struct Outcome {
    pub targets: Vec<NodeId>,
    pub global_cost_m: f64,
    pub alternatives: Vec<GlobalRoute>,
    pub segments: Vec<Segment>,
    pub final_pose: NodeId,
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
            acc: StepAcc::new(),
            steps: Vec::new(),
        }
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

    /// A local graph for path finding, loaded at most once per plan and counted when it is.
    fn graph(&mut self, scope: Scope) -> Result<Arc<CsrGraph>> {
        if let Some(graph) = self.loaded.get(&scope) {
            return Ok(graph.clone());
        }
        let graph = self
            .scene
            .local_graph(scope, TaskMode::PathFinding)
            .map_err(scene_error)?;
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
            let head = path.nodes.get(step + 1).copied().unwrap_or_default() as usize;
            let (Some(pose), Some(edge), Some(cost_m)) = (
                graph.node_at(head),
                graph.edge_at(arc),
                graph.weights.get(arc).copied(),
            ) else {
                return Ok(None);
            };
            hops.push(Hop { pose, edge, cost_m });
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

    /// From `at` in level `from` across one Level-Level step into level `to`.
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
        let Some((mut hops, exit)) = self.pose_walk(from, at, &goals)? else {
            return Ok(None);
        };
        let Some(crossing) = crossings
            .iter()
            .filter(|crossing| crossing.exit == exit)
            .min_by(|a, b| {
                a.cost_m
                    .total_cmp(&b.cost_m)
                    .then(a.entry.cmp(&b.entry))
                    .then(a.edge.cmp(&b.edge))
            })
        else {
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
    /// `to`. Returns the hops and the pose entered.
    fn segment(
        &mut self,
        from: NodeId,
        to: NodeId,
        level: NodeId,
        at: NodeId,
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        let crossings = self.crossings(
            Scope::between(from, to),
            |walk, pose| walk.target_of(pose) == Some(from),
            |walk, pose| walk.target_of(pose) == Some(to),
        )?;
        if crossings.is_empty() {
            return Ok(None);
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

        for exit in ranked {
            let Some(exit_level) = self.level_of(exit) else {
                continue;
            };
            let Some((mut hops, here)) = self.cross_levels(from, level, at, exit_level)? else {
                continue;
            };
            let Some((more, _)) = self.pose_walk(exit_level, here, &[(exit, 0.0)])? else {
                continue;
            };
            hops.extend(more);
            let Some(crossing) = crossings
                .iter()
                .filter(|crossing| crossing.exit == exit)
                .min_by(|a, b| {
                    a.cost_m
                        .total_cmp(&b.cost_m)
                        .then(a.entry.cmp(&b.entry))
                        .then(a.edge.cmp(&b.edge))
                })
            else {
                continue;
            };
            hops.push(Hop {
                pose: crossing.entry,
                edge: crossing.edge,
                cost_m: crossing.cost_m,
            });
            return Ok(Some((hops, crossing.entry)));
        }
        Ok(None)
    }

    fn route_pose(&self, pose: NodeId, via: Option<(EdgeId, f64)>) -> Result<RoutePose> {
        let entry = self.index.pose(pose).ok_or(PlanError::Inconsistent {
            node_id: pose,
            reason: "a pose missing from the planner's index (rebuild it for this revision)"
                .to_owned(),
        })?;
        Ok(RoutePose {
            pose,
            level: entry.level,
            target: entry.target,
            position: entry.position,
            via_edge: via.map(|(edge, _)| edge),
            edge_cost_m: via.map_or(0.0, |(_, cost)| cost),
        })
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

    /// Plans from `start` to `terminal`.
    pub(crate) fn plan(
        &mut self,
        start: &Localized,
        terminal: &Terminal,
        alternatives: usize,
        max_replans: usize,
    ) -> Result<Outcome> {
        let no_global_path = |from: NodeId| PlanError::NoPath {
            from,
            to: terminal.target,
            scope: Some(Scope::Global),
        };
        let mut routes = self
            .global(
                start.target,
                terminal.target,
                alternatives,
                &Bans::default(),
            )?
            .into_iter();
        let Some((mut planned, mut hop_costs)) = routes.next() else {
            return Err(no_global_path(start.target));
        };
        let alternatives: Vec<GlobalRoute> = routes
            .map(|(targets, costs)| GlobalRoute {
                targets,
                cost_m: costs.iter().sum(),
            })
            .collect();
        self.finish_step(Step::Global);

        let mut global_bans = Bans::default();
        let mut replans = 0;
        let mut segments = Vec::new();
        let mut followed = vec![start.target];
        let mut global_cost_m = 0.0;
        let (mut level, mut at) = (start.level, start.pose);
        let mut position = 0;
        while let (Some(&from), Some(&to)) = (planned.get(position), planned.get(position + 1)) {
            match self.segment(from, to, level, at)? {
                Some((hops, entry)) => {
                    segments.push(self.make_segment(from, to, at, &hops)?);
                    self.finish_step(Step::Segment {
                        index: segments.len() - 1,
                        from_target: from,
                        to_target: to,
                    });
                    global_cost_m += hop_costs.get(position).copied().unwrap_or_default();
                    followed.push(to);
                    at = entry;
                    level = self.level_of(entry).unwrap_or(level);
                    position += 1;
                }
                None => {
                    // No local way into `to`: ban that Target-Target edge, replan from here.
                    replans += 1;
                    if replans > max_replans {
                        return Err(no_global_path(from));
                    }
                    let graph = self.graph(Scope::Global)?;
                    if let (Some(a), Some(b)) = (
                        graph.index_of(from).and_then(u32_index),
                        graph.index_of(to).and_then(u32_index),
                    ) {
                        ban_between(&graph, a, b, &mut global_bans);
                    }
                    let Some((tail, tail_costs)) = self
                        .global(from, terminal.target, 0, &global_bans)?
                        .into_iter()
                        .next()
                    else {
                        return Err(no_global_path(from));
                    };
                    planned.truncate(position);
                    planned.extend(tail);
                    hop_costs.truncate(position);
                    hop_costs.extend(tail_costs);
                }
            }
        }

        let target = terminal.target;
        let walk = self.cross_levels(target, level, at, terminal.level)?;
        let (mut hops, here) = walk.ok_or(PlanError::NoPath {
            from: at,
            to: terminal.level,
            scope: Some(Scope::Within(target)),
        })?;
        let final_pose = match terminal.pose {
            None => here,
            Some(pose) => {
                let tail = self.pose_walk(terminal.level, here, &[(pose, 0.0)])?;
                let (more, reached) = tail.ok_or(PlanError::NoPath {
                    from: here,
                    to: pose,
                    scope: Some(Scope::Within(terminal.level)),
                })?;
                hops.extend(more);
                reached
            }
        };
        segments.push(self.make_segment(target, target, at, &hops)?);
        self.finish_step(Step::Terminal { target });
        Ok(Outcome {
            targets: followed,
            global_cost_m,
            alternatives,
            segments,
            final_pose,
        })
    }
}
