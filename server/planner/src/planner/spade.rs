//! The exact planner's side of [`Planner`]: plans over the overlay, the reuse of the last route,
//! and why there is no route when there is none.

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Instant;

use spade_model::read::SceneRead;
use spade_model::{EdgeId, NodeId, Scope, TaskMode};

use super::{Planner, micros_since, split_by_target};
use crate::exact::{Found, Hop, Piece, Query, QueryCounters, targets_of};
use crate::overlay::Overlay;
use crate::overlay::search::Weights;
use crate::paper::route_pose;
use crate::resolve::terminal_poses;
use crate::route::{GlobalRoute, Route, RoutePose, Step, StepStats, Touched};
use crate::search::{Bans, Counters};
use crate::{
    Destination, Localized, MAX_BLOCKED_LISTED, NoPathReason, PlanError, PlanOptions, Result,
    Terminal, scene_error,
};

/// The last exact route a planner found, with the overlay it was found on: while the overlay
/// is the same (no write since), a plan from a pose on it to the same goal is its rest (the
/// rest of a shortest route is a shortest route).
#[derive(Clone, Debug)]
pub(crate) struct Memo {
    overlay: Arc<Overlay>,
    terminal: Terminal,
    found: Found,
}

impl Memo {
    /// The rest of the memorised route from `pose`, if it passes there (at its start, at a pose
    /// of a piece already unpacked, where a crossing enters a target or where a way through a
    /// target comes out).
    fn rest_from(&self, pose: NodeId) -> Option<Found> {
        let found = &self.found;
        if found.start == pose {
            return Some(found.clone());
        }
        let mut spent = 0.0;
        for (index, piece) in found.pieces.iter().enumerate() {
            let rest = |first: Vec<Piece>, spent: f64| Found {
                start: pose,
                pieces: first
                    .into_iter()
                    .chain(found.pieces.iter().skip(index + 1).cloned())
                    .collect(),
                cost_m: (found.cost_m - spent).max(0.0),
                weights: found.weights,
            };
            match piece {
                Piece::Hops(hops) => {
                    for (at, hop) in hops.iter().enumerate() {
                        spent += hop.cost_m;
                        if hop.pose == pose {
                            let tail = hops.get(at + 1..).unwrap_or(&[]).to_vec();
                            return Some(rest(vec![Piece::Hops(tail)], spent));
                        }
                    }
                }
                Piece::Cross(hop) => {
                    spent += hop.cost_m;
                    if hop.pose == pose {
                        return Some(rest(Vec::new(), spent));
                    }
                }
                Piece::Clique {
                    cell, to, cost_m, ..
                } => {
                    spent += cost_m;
                    let end = self
                        .overlay
                        .cell(*cell)
                        .and_then(|cell| cell.graph.node_ids.get(*to as usize));
                    if end == Some(&pose.0) {
                        return Some(rest(Vec::new(), spent));
                    }
                }
            }
        }
        None
    }
}

impl Planner {
    /// The exact route from `start` to `terminal`.
    pub(super) fn plan_exact<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        terminal: &Terminal,
        options: &PlanOptions,
    ) -> Result<Route> {
        let started = Instant::now();
        let overlay = self.current_overlay(scene)?;
        let mut steps = Vec::new();
        if self.customised.cells > 0 || self.customised.landmarks {
            steps.push(step(Step::Customise, Touched::default(), started));
        }
        let goals = terminal_poses(&self.index, terminal)?;
        let reused = self
            .memo
            .as_ref()
            .filter(|memo| Arc::ptr_eq(&memo.overlay, &overlay) && memo.terminal == *terminal)
            .and_then(|memo| memo.rest_from(start.pose));
        let found = match reused {
            Some(found) => found,
            None => {
                let searched = Instant::now();
                let mut counters = QueryCounters::default();
                let found = self.exact.find(
                    &overlay,
                    &Query {
                        start_target: start.target,
                        start: start.pose,
                        goal_target: terminal.target,
                        goals: &goals,
                        weights: Weights::Current,
                    },
                    &mut counters,
                );
                self.last = search_touched(&counters);
                steps.extend(search_steps(&counters, searched));
                match found? {
                    Some(found) => found,
                    None => return Err(self.explain_exact(&overlay, start, terminal, &goals)?),
                }
            }
        };
        let unpacked = Instant::now();
        let mut counters = Counters::default();
        let mut cells = HashSet::new();
        let (hops, complete) = self.exact.unpack(
            &overlay,
            &found,
            options.eager_segments,
            &mut counters,
            &mut cells,
        )?;
        let exposed = cells
            .iter()
            .filter_map(|cell| overlay.cell(*cell))
            .map(|cell| (cell.graph.arc_count() / 2) as u64)
            .sum();
        let unpack = Touched {
            graphs_loaded: cells.len() as u64,
            nodes_settled: counters.settled,
            edges_relaxed: counters.relaxed,
            edges_exposed: exposed,
            micros: 0,
        };
        self.last.add(&unpack);
        steps.push(step(Step::Unpack, unpack, unpacked));
        let alternatives = self.global_alternatives(scene, start, terminal, options)?;
        let route = self.exact_route(
            start,
            terminal,
            &found,
            &hops,
            complete,
            alternatives,
            steps,
        )?;
        self.memo = Some(Memo {
            overlay,
            terminal: *terminal,
            found,
        });
        Ok(route)
    }

    /// The route of `hops` from `start`, cut into segments.
    #[allow(clippy::too_many_arguments)]
    fn exact_route(
        &self,
        start: &Localized,
        terminal: &Terminal,
        found: &Found,
        hops: &[Hop],
        complete: bool,
        alternatives: Vec<GlobalRoute>,
        steps: Vec<StepStats>,
    ) -> Result<Route> {
        let poses = self.route_poses(start.pose, hops)?;
        let cost_m = poses.iter().map(|pose| pose.edge_cost_m).sum();
        let final_pose = poses.last().map(|pose| pose.pose);
        let segments = split_by_target(&poses, terminal.target, complete);
        let index = &self.index;
        let targets = targets_of(found, start.target, |pose| {
            index.pose(pose).map(|entry| entry.target)
        });
        Ok(Route {
            planner: self.kind,
            start: *start,
            terminal: Terminal {
                pose: if complete { final_pose } else { terminal.pose },
                ..*terminal
            },
            complete,
            targets,
            global_cost_m: found.cost_m,
            alternatives,
            segments,
            cost_m,
            steps,
            micros: 0,
        })
    }

    fn route_poses(&self, start: NodeId, hops: &[Hop]) -> Result<Vec<RoutePose>> {
        let mut poses = Vec::with_capacity(hops.len() + 1);
        poses.push(route_pose(&self.index, start, None)?);
        for hop in hops {
            poses.push(route_pose(
                &self.index,
                hop.pose,
                Some((hop.edge, hop.cost_m)),
            )?);
        }
        Ok(poses)
    }

    /// The exact route of one segment into `to_target` (see [`Planner::plan_segment`]).
    pub(super) fn segment_exact<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        to_target: NodeId,
        avoid_edges: &[EdgeId],
    ) -> Result<Route> {
        let started = Instant::now();
        let overlay = self.current_overlay(scene)?;
        let mut counters = QueryCounters::default();
        let hops = self.exact.segment_into(
            &overlay,
            start.target,
            start.pose,
            to_target,
            avoid_edges,
            &mut counters,
        );
        self.last = search_touched(&counters);
        let Some(hops) = hops? else {
            return Err(PlanError::NoPath {
                from: start.pose,
                to: Destination::Level {
                    level: self
                        .index
                        .target(to_target)
                        .and_then(|target| target.transition_level)
                        .unwrap_or(to_target),
                    target: to_target,
                },
                reason: NoPathReason::NoSegment { into: to_target },
            });
        };
        let poses = self.route_poses(start.pose, &hops)?;
        let entry = poses.last().map(|pose| pose.pose);
        let mut segments = split_by_target(&poses, to_target, false);
        segments.truncate(1);
        let cost_m = poses.iter().map(|pose| pose.edge_cost_m).sum();
        let level = entry
            .and_then(|pose| self.index.pose(pose))
            .map_or(start.level, |pose| pose.level);
        Ok(Route::into_next_target(
            self.kind,
            start,
            to_target,
            level,
            entry,
            cost_m,
            segments,
            vec![step(Step::Cells, self.last, started)],
        ))
    }

    /// Why the exact planner found no route from `start` to `goals`: the Blocked edges on the
    /// shortest route with statuses ignored, or none such route at all.
    ///
    /// # Errors
    /// [`PlanError::Inconsistent`] when the overlay does not hold the start or the goal.
    pub(super) fn explain_exact(
        &mut self,
        overlay: &Overlay,
        start: &Localized,
        terminal: &Terminal,
        goals: &[NodeId],
    ) -> Result<PlanError> {
        let mut counters = QueryCounters::default();
        let found = self.exact.find(
            overlay,
            &Query {
                start_target: start.target,
                start: start.pose,
                goal_target: terminal.target,
                goals,
                weights: Weights::Base,
            },
            &mut counters,
        )?;
        let reason = match found {
            None => NoPathReason::Disconnected,
            Some(found) => {
                let (hops, _) = self.exact.unpack(
                    overlay,
                    &found,
                    None,
                    &mut Counters::default(),
                    &mut HashSet::new(),
                )?;
                let mut edges: Vec<EdgeId> = Vec::new();
                for hop in hops.iter().filter(|hop| !hop.passable) {
                    if !edges.contains(&hop.edge) {
                        edges.push(hop.edge);
                    }
                }
                edges.truncate(MAX_BLOCKED_LISTED);
                NoPathReason::Blocked { edges }
            }
        };
        Ok(PlanError::NoPath {
            from: start.pose,
            to: Destination::of(terminal),
            reason,
        })
    }

    /// The next-best `options.alternatives` loopless routes on the target graph after its best
    /// one (Yen), cheapest first: what a robot can fall back to when a way between two targets
    /// closes (the exact route's own targets are [`Route::targets`]).
    fn global_alternatives<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        terminal: &Terminal,
        options: &PlanOptions,
    ) -> Result<Vec<GlobalRoute>> {
        if options.alternatives == 0 || start.target == terminal.target {
            return Ok(Vec::new());
        }
        let graph = scene
            .local_graph(Scope::Global, TaskMode::PathFinding)
            .map_err(scene_error)?;
        let slot = |node: NodeId| {
            graph
                .index_of(node)
                .and_then(|index| u32::try_from(index).ok())
        };
        let (Some(source), Some(goal)) = (slot(start.target), slot(terminal.target)) else {
            return Ok(Vec::new());
        };
        let paths = self.search.k_shortest(
            &graph,
            source,
            goal,
            options.alternatives + 1,
            &Bans::default(),
            &mut Counters::default(),
        );
        Ok(paths
            .into_iter()
            .map(|path| GlobalRoute {
                targets: path
                    .nodes
                    .iter()
                    .filter_map(|slot| graph.node_at(*slot as usize))
                    .collect(),
                cost_m: path.cost,
            })
            .skip(1)
            .collect())
    }
}

fn step(step: Step, touched: Touched, started: Instant) -> StepStats {
    StepStats {
        step,
        touched: Touched {
            micros: micros_since(started),
            ..touched
        },
        scopes_loaded: Vec::new(),
    }
}

/// What a query's searches touched, the start and goal cells and the overlay together.
fn search_touched(counters: &QueryCounters) -> Touched {
    Touched {
        graphs_loaded: 2,
        nodes_settled: counters.cells.settled + counters.overlay.settled,
        edges_relaxed: counters.cells.relaxed + counters.overlay.relaxed,
        edges_exposed: counters.cell_edges + counters.overlay.relaxed,
        micros: 0,
    }
}

/// The steps of one search: the start and goal cells, and the overlay between them.
fn search_steps(counters: &QueryCounters, started: Instant) -> [StepStats; 2] {
    let cells = Touched {
        graphs_loaded: 2,
        nodes_settled: counters.cells.settled,
        edges_relaxed: counters.cells.relaxed,
        edges_exposed: counters.cell_edges,
        micros: 0,
    };
    let overlay = Touched {
        graphs_loaded: 1,
        nodes_settled: counters.overlay.settled,
        edges_relaxed: counters.overlay.relaxed,
        edges_exposed: counters.overlay.relaxed,
        micros: 0,
    };
    [
        step(Step::Cells, cells, started),
        step(Step::Overlay, overlay, started),
    ]
}
