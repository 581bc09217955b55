//! The global strategy's runner: on any obstruction in the way, the pose edge is marked
//! Blocked and the whole route replanned over the entire graph with a flat planner. As spade's
//! cascade, it commits the write, plans while the store flushes it, takes the route, then
//! waits for the write to be durable.

use std::collections::BTreeSet;
use std::time::Instant;

use spade_geometry::OccupancyMap;
use spade_model::read::{SceneWrite, StatusWrite};
use spade_model::{EdgeId, TraversalStatus};
use spade_navigation::{EventKind, EventTiming};
use spade_planner::{
    Localized, PlanError, PlanOptions, Planner, RoutePose, Terminal, parse_goal, resolve,
};

use super::{GoalOutcome, Mission, SimError};

/// Microseconds since `started`, for an event's [`EventTiming`] part or its `micros`.
fn micros_since(started: Instant) -> u64 {
    u64::try_from(started.elapsed().as_micros()).unwrap_or(u64::MAX)
}

impl Mission<'_> {
    /// Goes to `goal` on routes planned over the whole graph, marking each pose edge an
    /// obstruction blocks and replanning the route; returns how the goal ended and the planner
    /// back.
    pub(super) fn global_goal<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        mut planner: Planner,
        goal_index: usize,
        goal: &str,
    ) -> Result<(GoalOutcome, Planner), SimError> {
        let options = PlanOptions::default();
        let [x, y, z] = self.robot.position_m();
        let mut at = self
            .index
            .localize([x, y, z, 0.0], options.max_distance_m)?;
        let parsed = parse_goal(goal).map_err(PlanError::from)?;
        let terminal = resolve(&*scene, &self.index, &parsed, at.position)?;
        let mut map = OccupancyMap::new(self.config.map, at.position)?;
        let mut run = GlobalRun {
            goal_index,
            terminal,
            poses: Vec::new(),
            progress: 0,
            blocked_here: Vec::new(),
            spent: EventTiming::default(),
            unflushed: None,
        };
        self.robot.anchor();
        let started = Instant::now();
        let kind = EventKind::Plan {
            from_target: at.target,
            to_target: run.terminal.target,
        };
        if !self.global_plan(scene, &mut planner, &mut run, &at, kind, started)? {
            return Ok((GoalOutcome::Unreachable, planner));
        }
        if run.is_done() {
            self.push_reached(goal_index, &run);
            return Ok((GoalOutcome::Reached, planner));
        }
        let mut seen = BTreeSet::new();
        let mut steps = 0;
        let mut waypoints = run.waypoints();
        self.robot.follow(&waypoints);
        loop {
            if steps >= self.config.max_steps_per_goal {
                return Ok((GoalOutcome::StepLimit, planner));
            }
            let next = run.poses.get(run.progress + 1).copied();
            let arrived = self.move_robot(next.map(|pose| pose.position));
            steps += 1;
            if let Some(pose) = next.filter(|_| arrived) {
                self.traversed(pose.via_edge);
                run.progress += 1;
                at = self
                    .index
                    .localize(self.pose4(&pose), options.max_distance_m)?;
                map.recentre(at.position)?;
                self.robot.anchor();
                seen.clear();
                if run.is_done() {
                    self.push_reached(goal_index, &run);
                    return Ok((GoalOutcome::Reached, planner));
                }
            }
            let seen_now = self.newly_seen(&mut seen);
            if seen_now.is_empty() {
                continue;
            }
            for obstruction in &seen_now {
                map.insert_box(obstruction.min_m, obstruction.max_m)?;
            }
            if !self.global_repair(scene, &mut planner, &mut run, &map, &at)? {
                return Ok((GoalOutcome::Unreachable, planner));
            }
            let current = run.waypoints();
            if current != waypoints {
                self.robot.follow(&current);
                waypoints = current;
            }
            if run.is_done() {
                self.push_reached(goal_index, &run);
                return Ok((GoalOutcome::Reached, planner));
            }
        }
    }

    /// Repairs until the route is free of what the robot knows (`map`), at most 32 times: the
    /// pose edge of the first blocked stretch is marked Blocked and the whole route replanned.
    /// False when no route is left (its Unreachable event logged).
    fn global_repair<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        planner: &mut Planner,
        run: &mut GlobalRun,
        map: &OccupancyMap,
        at: &Localized,
    ) -> Result<bool, SimError> {
        for _ in 0..32 {
            let started = Instant::now();
            let check = map.check_route(&self.config.robot, &run.waypoints())?;
            let Some(blocked) = check.blocked else {
                break;
            };
            let Some(edge_id) = run
                .poses
                .get(run.progress + 1 + blocked.segment_index)
                .and_then(|pose| pose.via_edge)
            else {
                break;
            };
            self.global_block(scene, planner, run, edge_id)?;
            let kind = EventKind::GlobalReplan {
                blocked_pose_edge: Some(edge_id),
                blocked_target_edge: None,
            };
            if !self.global_plan(scene, planner, run, at, kind, started)? {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Marks `edge_id` Blocked: committed, its flush waited for after the replan
    /// ([`GlobalRun::unflushed`]), and patched into the planner's graph; the commit's time is
    /// the run's.
    fn global_block<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        planner: &mut Planner,
        run: &mut GlobalRun,
        edge_id: EdgeId,
    ) -> Result<(), SimError> {
        let reason = format!("global strategy: obstruction blocks pose edge {edge_id}");
        let write_started = Instant::now();
        let before = scene
            .revision()
            .map_err(SimError::scene("reading the revision"))?;
        // Committed, then flushed while the replan runs (as spade's cascade does).
        let after = scene
            .commit_edge_statuses(&[StatusWrite {
                edge_id,
                status: TraversalStatus::Blocked,
                reason: &reason,
            }])
            .map_err(SimError::scene(format!("blocking edge {edge_id}")))?;
        // The flat planner patches its graph rather than rebuild it.
        planner.note_edge_status(edge_id, TraversalStatus::Blocked, before, after);
        run.spent.write_micros += micros_since(write_started);
        run.unflushed = Some(after);
        self.blocked.insert(edge_id);
        run.blocked_here.push(edge_id);
        Ok(())
    }

    /// Plans from `at` over the whole graph, while the store flushes the run's status write
    /// ([`GlobalRun::unflushed`]); logs `kind` (with the run's time spent so far and the
    /// plan's: the route is available), or Unreachable (returning false); then waits for that
    /// flush, the event's time until durable.
    fn global_plan<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        planner: &mut Planner,
        run: &mut GlobalRun,
        at: &Localized,
        kind: EventKind,
        started: Instant,
    ) -> Result<bool, SimError> {
        let goal_index = run.goal_index;
        let mut spent = std::mem::take(&mut run.spent);
        let plan_started = Instant::now();
        let planned = planner.plan_from(&*scene, at, &run.terminal, &PlanOptions::default());
        spent.plan_micros += micros_since(plan_started);
        let edges_exposed = planner.last_touched().edges_exposed;
        let reached = match planned {
            Ok(route) => {
                run.poses = route.poses();
                run.poses.dedup_by_key(|pose| pose.pose);
                run.progress = 0;
                let micros = micros_since(started);
                let steps = route.steps.iter().map(|step| step.step).collect();
                self.push(goal_index, kind, edges_exposed, micros, spent, steps);
                true
            }
            Err(error @ PlanError::NoPath { .. }) => {
                let micros = micros_since(started);
                let mut blocked_edges = run.blocked_here.clone();
                blocked_edges.sort_unstable();
                blocked_edges.dedup();
                let kind = EventKind::Unreachable {
                    blocked_edges,
                    reason: error.to_string(),
                };
                self.push(goal_index, kind, edges_exposed, micros, spent, Vec::new());
                false
            }
            Err(error) => return Err(error.into()),
        };
        if let Some(revision) = run.unflushed.take() {
            scene
                .wait_flushed(revision)
                .map_err(SimError::scene(format!("flushing revision {revision}")))?;
            if let Some(event) = self.report.events.last_mut() {
                event.durable_micros = Some(micros_since(started));
            }
        }
        Ok(reached)
    }

    fn push_reached(&mut self, goal_index: usize, run: &GlobalRun) {
        if let Some(last) = run.poses.last() {
            let pose = last.pose;
            let timing = EventTiming::default();
            self.push(
                goal_index,
                EventKind::Reached { pose },
                0,
                0,
                timing,
                Vec::new(),
            );
        }
    }
}

/// The global strategy's route and where the robot is on it.
struct GlobalRun {
    /// Which goal of the mission this run serves.
    goal_index: usize,
    /// Where it ends.
    terminal: Terminal,
    poses: Vec<RoutePose>,
    progress: usize,
    blocked_here: Vec<EdgeId>,
    /// Where the time of the event being decided went so far.
    spent: EventTiming,
    /// The revision of the event's status write, committed and flushing while the replan
    /// runs: waited for once the event is logged.
    unflushed: Option<u64>,
}

impl GlobalRun {
    fn waypoints(&self) -> Vec<[f64; 3]> {
        self.poses
            .get(self.progress..)
            .unwrap_or(&[])
            .iter()
            .map(|pose| pose.position)
            .collect()
    }

    fn is_done(&self) -> bool {
        self.progress + 1 >= self.poses.len()
    }
}
