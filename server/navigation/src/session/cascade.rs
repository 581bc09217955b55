//! The replanning cascade of DESIGN.md step 7: a geometric detour, else a local replan, else a
//! global replan, each decision's write committed before the robot is given the new route and
//! made durable beside it.

use std::time::Instant;

use spade_geometry::{Bounds, DetourOutcome, SearchOptions};
use spade_model::read::SceneWrite;
use spade_model::{EdgeId, NodeId, Scope, TaskMode};
use spade_planner::{PlanError, PlannerKind, Route, RoutePose};

use super::{BlockedEdge, Navigation};
use crate::error::{NavigationError, Result};
use crate::event::{EventKind, micros_since};

/// A detour of one pose edge: waypoints from `from` to `to`.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct StoredDetour {
    from: NodeId,
    to: NodeId,
    waypoints_m: Vec<[f64; 3]>,
}

impl Navigation {
    /// The cascade of DESIGN.md step 7 on the current segment, until it is free, the session
    /// ends, or the repair budget is spent.
    pub(super) fn repair<S: SceneWrite>(&mut self, scene: &mut S) -> Result<()> {
        for _ in 0..self.config.max_repairs_per_report {
            if self.outcome.is_some() {
                return Ok(());
            }
            let started = Instant::now();
            self.begin_event();
            let (points, owners) = self.polyline();
            if points.len() < 2 {
                return Ok(());
            }
            let check = self.map.check_route(&self.config.robot, &points)?;
            let Some(blocked) = check.blocked else {
                return Ok(());
            };
            let (from, to, edge_id) = self.blocked_stretch(&owners, blocked.segment_index)?;
            // 1. Around it in the local voxel map.
            let options = self.search_options(from.position, to.position);
            let detour_started = Instant::now();
            let outcome =
                self.map
                    .find_detour(&self.config.robot, from.position, to.position, &options)?;
            self.spent.detour_micros += micros_since(detour_started);
            let no_detour = match outcome {
                DetourOutcome::Found(detour) => {
                    let length_m = detour.length_m;
                    self.detours.insert(
                        edge_id,
                        StoredDetour {
                            from: from.pose,
                            to: to.pose,
                            waypoints_m: detour.waypoints_m,
                        },
                    );
                    self.push(EventKind::GeometricDetour { edge_id, length_m }, 0, started);
                    continue;
                }
                DetourOutcome::NotFound(none) => none.reason,
            };
            // 2. Mark the pose edge Blocked and replan in the local layer graphs.
            let [vx, vy, vz] = blocked.contact_m;
            let reason = format!(
                "obstruction at ({vx:.2}, {vy:.2}, {vz:.2}) m blocks pose edge {edge_id} \
                 (#{} -> #{}); no geometric detour: {no_detour}",
                from.pose, to.pose
            );
            self.detours.remove(&edge_id);
            let pose_edge = BlockedEdge {
                edge_id,
                reason,
                stretch_m: Some((from.position, to.position)),
                caused_by: None,
            };
            self.replan_local_then_global(scene, pose_edge, started)?;
        }
        if self.outcome.is_none() {
            let reason = format!(
                "gave up after {} repairs for one report",
                self.config.max_repairs_per_report
            );
            self.unreachable(reason, 0, Instant::now());
        }
        Ok(())
    }

    /// The poses at the ends of stretch `stretch_index` of the polyline (`owners` as
    /// [`Navigation::polyline`] gives them) and the pose edge between them.
    fn blocked_stretch(
        &self,
        owners: &[usize],
        stretch_index: usize,
    ) -> Result<(RoutePose, RoutePose, EdgeId)> {
        let (from, to) = owners
            .get(stretch_index)
            .and_then(|owner| {
                let to = self.segment.poses.get(*owner)?;
                let from = self.segment.poses.get(owner.checked_sub(1)?)?;
                Some((*from, *to))
            })
            .ok_or_else(|| NavigationError::Inconsistent {
                reason: format!(
                    "stretch {stretch_index} of the segment's polyline has no pose edge"
                ),
            })?;
        let Some(edge_id) = to.via_edge else {
            return Err(NavigationError::Inconsistent {
                reason: format!("pose #{} is reached without an edge", to.pose),
            });
        };
        Ok((from, to, edge_id))
    }

    /// The polyline of the remaining segment, and for each of its stretches the index in
    /// `segment.poses` of the pose that stretch leads to.
    pub(super) fn polyline(&self) -> (Vec<[f64; 3]>, Vec<usize>) {
        let mut points = Vec::new();
        let mut owners = Vec::new();
        let remaining = self.remaining_poses();
        let Some(first) = remaining.first() else {
            return (points, owners);
        };
        points.push(first.position);
        for (offset, pair) in remaining.windows(2).enumerate() {
            let [from, to] = pair else { continue };
            let owner = self.progress + offset + 1;
            let detour = to
                .via_edge
                .and_then(|edge_id| self.detours.get(&edge_id))
                .and_then(|detour| {
                    if detour.from == from.pose && detour.to == to.pose {
                        Some(detour.waypoints_m.clone())
                    } else if detour.from == to.pose && detour.to == from.pose {
                        Some(detour.waypoints_m.iter().rev().copied().collect())
                    } else {
                        None
                    }
                });
            match detour {
                Some(waypoints) => {
                    for point in waypoints.into_iter().skip(1) {
                        points.push(point);
                        owners.push(owner);
                    }
                }
                None => {
                    points.push(to.position);
                    owners.push(owner);
                }
            }
        }
        (points, owners)
    }

    /// The detour search for the stretch from `from_m` to `to_m`: the configured one, inside
    /// the window and between the stretch's two heights.
    fn search_options(&self, from_m: [f64; 3], to_m: [f64; 3]) -> SearchOptions {
        let mut options = self.config.search;
        let mut bounds = self.map.window();
        bounds.min_m[2] = from_m[2].min(to_m[2]);
        bounds.max_m[2] = from_m[2].max(to_m[2]);
        let bounds = match &options.bounds_m {
            Some(given) => given.intersection(&bounds),
            None => Some(bounds),
        };
        // Disjoint bounds: an empty box at the start, where the search finds nothing.
        options.bounds_m = Some(bounds.unwrap_or(Bounds {
            min_m: from_m,
            max_m: from_m,
        }));
        options
    }

    /// An explicit blocked edge: marked, and if the current segment uses it ahead, replanned
    /// (locally for a pose edge, globally for the segment's Target-Target edge). An edge off
    /// the route is durable before the call returns: no route follows from it.
    pub(super) fn report_edge<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        edge_id: EdgeId,
    ) -> Result<()> {
        let started = Instant::now();
        let target_edge = self.target_edge(scene)?;
        self.detours.remove(&edge_id);
        let reported = BlockedEdge {
            edge_id,
            reason: format!("edge {edge_id} reported blocked"),
            stretch_m: None,
            caused_by: None,
        };
        let ahead = self
            .remaining_poses()
            .iter()
            .skip(1)
            .any(|pose| pose.via_edge == Some(edge_id));
        if ahead {
            return self.replan_local_then_global(scene, reported, started);
        }
        if target_edge == Some(edge_id) {
            self.commit_blocked(scene, vec![reported])?;
            self.replan_global(scene, None, Some(edge_id), 0, started)
        } else {
            self.block_durably(scene, reported)
        }
    }

    /// The passable Target-Target edge of the current segment (the lowest id of several).
    fn target_edge<S: SceneWrite>(&self, scene: &S) -> Result<Option<EdgeId>> {
        if self.is_terminal_segment() {
            return Ok(None);
        }
        let graph = scene
            .local_graph(Scope::Global, TaskMode::PathFinding)
            .map_err(|error| PlanError::Scene {
                source: Box::new(error),
            })?;
        let Some(from) = graph.index_of(self.segment.from_target) else {
            return Ok(None);
        };
        let to = self.segment.to_target;
        Ok(graph
            .arcs(from)
            .filter(|arc| graph.is_passable(*arc))
            .filter(|arc| {
                graph
                    .targets
                    .get(*arc)
                    .and_then(|index| graph.node_at(*index as usize))
                    == Some(to)
            })
            .filter_map(|arc| graph.edge_at(arc))
            .min())
    }

    /// Whether a global replan marks the segment's Target-Target edge Blocked with its pose
    /// edge: only for a planner that routes on the target graph (the paper's walk). The exact
    /// planner and the flat baselines route on pose edges alone, and the two targets may still
    /// be joined by other crossings (another piece of a Level-0): marking the edge Blocked
    /// would state what is not known, and cost a read of the target graph.
    fn blocks_target_edges(&self) -> bool {
        match self.planner.kind() {
            PlannerKind::Paper => true,
            PlannerKind::Spade | PlannerKind::Flat | PlannerKind::FlatSubsampled => false,
        }
    }

    /// Replans the current segment into the same next target around the pose edge
    /// `pose_edge` (only its local layer graphs, no global route:
    /// [`Planner::plan_segment_avoiding`](spade_planner::Planner::plan_segment_avoiding), the
    /// edge treated as Blocked in memory); when they have no way around, replans the whole
    /// route from the robot. A failed local plan's work is counted in the global replan's
    /// event.
    ///
    /// One write per decision, committed before the new route is taken (every read sees it)
    /// and made durable beside it ([`Navigation::take_pending_durable`]): the pose edge alone,
    /// or for the paper's walk, when the local plan fails, the pose edge and the Target-Target
    /// edge together (one batch, one revision, each with its reason). The terminal segment has
    /// no next target to replan into: its pose edge is written first and the plan goes to the
    /// goal, a local replan if it stays inside the target.
    fn replan_local_then_global<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        pose_edge: BlockedEdge,
        started: Instant,
    ) -> Result<()> {
        let (from_target, to_target) = (self.segment.from_target, self.segment.to_target);
        let pose_edge_id = pose_edge.edge_id;
        if self.is_terminal_segment() {
            self.commit_blocked(scene, vec![pose_edge])?;
            let terminal = self.terminal;
            let planned = self.plan_to(&*scene, &terminal);
            let edges_exposed = self.planner.last_touched().edges_exposed;
            if let Ok(route) = &planned
                && route.targets == [from_target]
            {
                return self.take_local(route, pose_edge_id, edges_exposed, started);
            }
            let replan = GlobalReplan {
                pose_edge: Some(pose_edge_id),
                target_edge: None,
                edges_exposed,
                started,
            };
            return self.take_global(planned, &replan);
        }
        let planned = self.plan_into(&*scene, to_target, &[pose_edge_id]);
        let edges_exposed = self.planner.last_touched().edges_exposed;
        match planned {
            Ok(route) if route.targets == [from_target, to_target] => {
                self.commit_blocked(scene, vec![pose_edge])?;
                return self.take_local(&route, pose_edge_id, edges_exposed, started);
            }
            Ok(_) | Err(PlanError::NoPath { .. }) => {}
            Err(PlanError::UnknownNode { node_id }) => {
                return Err(NavigationError::Inconsistent {
                    reason: format!("target #{node_id} has no transition level"),
                });
            }
            Err(error) => return Err(error.into()),
        }
        // 3. The local layers have no way around.
        let target_edge = if self.blocks_target_edges() {
            self.target_edge(scene)?
        } else {
            None
        };
        let mut writes = vec![pose_edge];
        if let Some(target_edge) = target_edge {
            writes.push(BlockedEdge {
                edge_id: target_edge,
                reason: format!(
                    "pose edge {pose_edge_id} of segment #{from_target} -> #{to_target} is \
                     blocked and the local layers have no way around"
                ),
                stretch_m: None,
                caused_by: Some(pose_edge_id),
            });
        }
        self.commit_blocked(scene, writes)?;
        self.replan_global(
            scene,
            Some(pose_edge_id),
            target_edge,
            edges_exposed,
            started,
        )
    }

    /// Takes `route`, the segment replanned around `pose_edge` (already written), as a
    /// [`EventKind::LocalReplan`].
    fn take_local(
        &mut self,
        route: &Route,
        pose_edge: EdgeId,
        edges_exposed: u64,
        started: Instant,
    ) -> Result<()> {
        self.take_route(route)?;
        self.push(
            EventKind::LocalReplan {
                blocked_edge: pose_edge,
            },
            edges_exposed,
            started,
        );
        self.check_reached(started);
        Ok(())
    }

    /// Replans the whole route from the robot on the statuses just committed (the store
    /// flushes them meanwhile; the host waits for that beside the robot acting on the route).
    fn replan_global<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        pose_edge: Option<EdgeId>,
        target_edge: Option<EdgeId>,
        edges_exposed: u64,
        started: Instant,
    ) -> Result<()> {
        let terminal = self.terminal;
        let planned = self.plan_to(&*scene, &terminal);
        let replan = GlobalReplan {
            pose_edge,
            target_edge,
            edges_exposed: edges_exposed + self.planner.last_touched().edges_exposed,
            started,
        };
        self.take_global(planned, &replan)
    }

    /// Takes the route of a global replan as a [`EventKind::GlobalReplan`], or ends the
    /// session Unreachable when there is none.
    fn take_global(
        &mut self,
        planned: spade_planner::Result<Route>,
        replan: &GlobalReplan,
    ) -> Result<()> {
        match planned {
            Ok(route) => {
                self.take_route(&route)?;
                self.push(
                    EventKind::GlobalReplan {
                        blocked_pose_edge: replan.pose_edge,
                        blocked_target_edge: replan.target_edge,
                    },
                    replan.edges_exposed,
                    replan.started,
                );
                self.check_reached(replan.started);
                Ok(())
            }
            Err(error @ PlanError::NoPath { .. }) => {
                self.unreachable(error.to_string(), replan.edges_exposed, replan.started);
                Ok(())
            }
            Err(error) => Err(error.into()),
        }
    }
}

/// What a global replan's event says besides its route.
struct GlobalReplan {
    pose_edge: Option<EdgeId>,
    target_edge: Option<EdgeId>,
    /// Edges exposed by every plan of the event, failed ones included.
    edges_exposed: u64,
    started: Instant,
}
