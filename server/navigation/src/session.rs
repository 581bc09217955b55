//! The navigation session's API: start a goal, the robot's localisations, obstruction and clear
//! reports, and what the session knows. The replanning cascade is in [`cascade`], its status
//! writes (and the pending ones the host makes durable) in [`writes`].

mod cascade;
mod writes;

pub use self::writes::PendingDurable;

use std::collections::BTreeMap;
use std::time::Instant;

use spade_geometry::{MapConfig, OccupancyMap, Robot, SearchOptions};
use spade_model::read::{SceneRead, SceneWrite};
use spade_model::{EdgeId, NodeId, TraversalStatus};
use spade_planner::{
    Localized, PlanError, PlanOptions, Planner, Route, RoutePose, Segment, Step, Terminal,
    parse_goal, resolve,
};

use self::cascade::StoredDetour;
use self::writes::write_error;
use crate::error::{NavigationError, Result};
use crate::event::{Event, EventKind, EventTiming, micros_since};

/// How a session plans and repairs.
#[derive(Clone, Debug, PartialEq)]
pub struct NavigationConfig {
    /// The robot's shape, for collision checks and detours.
    pub robot: Robot,
    /// The options of every plan.
    pub plan: PlanOptions,
    /// The occupancy map around the robot (its window follows the robot's localisations).
    pub map: MapConfig,
    /// The detour search. Its `bounds_m`, if set, are intersected with each stretch's own:
    /// the window, and z between the stretch's two ends (a robot on the ground stays there).
    pub search: SearchOptions,
    /// The most repairs (detours and replans) one report may cause before the session gives
    /// up as Unreachable; bounds the cascade when every new route meets the obstruction again.
    pub max_repairs_per_report: usize,
}

impl NavigationConfig {
    /// Default options for this robot. Plans go one segment ahead
    /// ([`PlanOptions::eager_segments`] 1): a replan loads the local graphs of the segment the
    /// robot is on, and the next segment is planned when the robot enters its target.
    pub fn for_robot(robot: Robot) -> NavigationConfig {
        NavigationConfig {
            robot,
            plan: PlanOptions {
                eager_segments: Some(1),
                ..PlanOptions::default()
            },
            map: MapConfig::default(),
            search: SearchOptions::default(),
            max_repairs_per_report: 32,
        }
    }
}

/// What the robot perceived in the way.
#[derive(Clone, Debug, PartialEq)]
pub enum Obstruction {
    /// An axis-aligned box, metres, map frame.
    Box {
        /// Minimum corner.
        min_m: [f64; 3],
        /// Maximum corner.
        max_m: [f64; 3],
    },
    /// Occupied points, metres, map frame.
    Points(Vec<[f64; 3]>),
    /// A traversable edge known to be blocked (a closed door reported by the autonomy stack):
    /// marked Blocked as it is, without a geometric check.
    Edge(EdgeId),
}

/// How a session ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The robot was localised at the terminal pose.
    Reached {
        /// The terminal pose.
        pose: NodeId,
    },
    /// No route is left.
    Unreachable {
        /// The edges the session found blocked, by id.
        blocked_edges: Vec<EdgeId>,
        /// The planner's reason.
        reason: String,
    },
}

impl Outcome {
    fn name(&self) -> &'static str {
        match self {
            Outcome::Reached { .. } => "reached",
            Outcome::Unreachable { .. } => "unreachable",
        }
    }
}

/// An edge this session marked Blocked, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct BlockedEdge {
    /// The edge.
    pub edge_id: EdgeId,
    /// The reason written with the status.
    pub reason: String,
    /// For a pose edge blocked by the occupancy map: its two ends, metres, so that a clear can
    /// tell when the way is free again.
    pub stretch_m: Option<([f64; 3], [f64; 3])>,
    /// For a Target-Target edge: the pose edge whose blocking caused it.
    pub caused_by: Option<EdgeId>,
}

/// One navigation: a goal, the current segment's route, obstruction reports, and the event log.
///
/// The session owns a [`Planner`] and the local [`OccupancyMap`]; the scene is passed to every
/// call, so that the caller keeps it (a store, a [`spade_planner::MemoryScene`]) and every
/// status change goes through [`SceneWrite`]. After each call that may write, the host takes
/// the writes still to be made durable ([`Navigation::take_pending_durable`]). Deterministic: the
/// same scene, calls and reports give the same log (but for `micros`).
#[derive(Debug)]
pub struct Navigation {
    planner: Planner,
    config: NavigationConfig,
    terminal: Terminal,
    map: OccupancyMap,
    segment: Segment,
    /// The global route of the last plan (targets from its start on) and its cost.
    route_targets: Vec<NodeId>,
    route_cost_m: f64,
    progress: usize,
    at: Localized,
    detours: BTreeMap<EdgeId, StoredDetour>,
    blocked: BTreeMap<EdgeId, BlockedEdge>,
    events: Vec<Event>,
    outcome: Option<Outcome>,
    /// Where the time of the event being decided went so far.
    spent: EventTiming,
    /// The planner steps of the event being decided so far.
    steps: Vec<Step>,
    /// Writes committed for the event being decided, handed to it when it is logged.
    uncarried: Vec<PendingDurable>,
    /// Writes committed and carried by an event, not yet taken by the host.
    pending: Vec<PendingDurable>,
}

impl Navigation {
    /// Starts navigating from the robot at `start` (`[x, y, z, yaw]`: metres, map frame, z up,
    /// yaw in radians) to `goal` (the planner's goal grammar): plans the first segment (a
    /// [`EventKind::Plan`] event) and checks it against the empty occupancy map. When no route
    /// exists the session has ended at once, [`Outcome::Unreachable`].
    ///
    /// # Errors
    /// [`NavigationError::Plan`] for a goal that does not parse or resolve, a robot too far from
    /// the map, bad options or a failed read; [`NavigationError::Geometry`] for a bad map
    /// configuration.
    pub fn start<S: SceneWrite>(
        scene: &mut S,
        planner: Planner,
        config: NavigationConfig,
        goal: &str,
        start: [f64; 4],
    ) -> Result<Navigation> {
        let started = Instant::now();
        config.plan.validate()?;
        let goal = parse_goal(goal).map_err(PlanError::from)?;
        let at = planner
            .index()
            .localize(start, config.plan.max_distance_m)?;
        let terminal = resolve(&*scene, planner.index(), &goal, at.position)?;
        let map = OccupancyMap::new(config.map, at.position)?;
        let first_pose = RoutePose {
            pose: at.pose,
            level: at.level,
            target: at.target,
            position: at.position,
            via_edge: None,
            edge_cost_m: 0.0,
        };
        let mut navigation = Navigation {
            planner,
            config,
            terminal,
            map,
            segment: Segment {
                from_target: at.target,
                to_target: at.target,
                levels: vec![at.level],
                poses: vec![first_pose],
            },
            route_targets: vec![at.target],
            route_cost_m: 0.0,
            progress: 0,
            at,
            detours: BTreeMap::new(),
            blocked: BTreeMap::new(),
            events: Vec::new(),
            outcome: None,
            spent: EventTiming::default(),
            steps: Vec::new(),
            uncarried: Vec::new(),
            pending: Vec::new(),
        };
        let planned = navigation.plan_to(&*scene, &terminal);
        let edges_exposed = navigation.planner.last_touched().edges_exposed;
        match planned {
            Ok(route) => {
                navigation.take_route(&route)?;
                navigation.push_plan(edges_exposed, started);
                navigation.after_plan(scene)?;
            }
            Err(error @ PlanError::NoPath { .. }) => {
                navigation.unreachable(error.to_string(), edges_exposed, started);
            }
            Err(error) => return Err(error.into()),
        }
        Ok(navigation)
    }

    /// The current segment's route: its poses from where the robot was last localised on.
    pub fn segment(&self) -> &Segment {
        &self.segment
    }

    /// The poses of the current segment still ahead, the robot's first.
    pub fn remaining_poses(&self) -> &[RoutePose] {
        self.segment.poses.get(self.progress..).unwrap_or(&[])
    }

    /// The current segment's waypoints from the robot on, metres: its poses, with the
    /// geometric detours in place of the stretches they go around.
    pub fn waypoints_m(&self) -> Vec<[f64; 3]> {
        self.polyline().0
    }

    /// The current global route: its targets from the current segment's on, and the cost of the
    /// whole route as last planned.
    pub fn global_route(&self) -> (&[NodeId], f64) {
        let from = self
            .route_targets
            .iter()
            .position(|target| *target == self.segment.from_target)
            .unwrap_or(0);
        (
            self.route_targets.get(from..).unwrap_or(&[]),
            self.route_cost_m,
        )
    }

    /// The straight-line length of the global route after the current segment, metres: from
    /// the segment's next target through the remaining targets' positions (a lower bound of what
    /// is left to drive beyond the current waypoints).
    pub fn global_cost_after_segment_m(&self) -> f64 {
        let (targets, _) = self.global_route();
        let positions: Vec<[f64; 3]> = targets
            .iter()
            .skip_while(|target| **target != self.segment.to_target)
            .filter_map(|target| {
                self.planner
                    .index()
                    .target(*target)
                    .map(|entry| entry.position)
            })
            .collect();
        positions
            .windows(2)
            .map(|pair| match pair {
                [a, b] => {
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                }
                _ => 0.0,
            })
            .sum()
    }

    /// Where the robot was last localised.
    pub fn at(&self) -> &Localized {
        &self.at
    }

    /// The log, oldest first.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// How the session ended; `None` while it navigates.
    pub fn outcome(&self) -> Option<&Outcome> {
        self.outcome.as_ref()
    }

    /// The goal's terminal nodes as resolved at the start (for `GoTo <target>` the pose is
    /// `None`: each plan ends at the first pose of the target it reaches).
    pub fn terminal(&self) -> &Terminal {
        &self.terminal
    }

    /// The local occupancy map.
    pub fn map(&self) -> &OccupancyMap {
        &self.map
    }

    /// The edges this session has marked Blocked and not cleared, by id.
    pub fn blocked_edges(&self) -> Vec<EdgeId> {
        self.blocked.keys().copied().collect()
    }

    /// What the session wrote about each edge it has marked Blocked and not cleared, by id.
    pub fn blocked(&self) -> impl Iterator<Item = &BlockedEdge> {
        self.blocked.values()
    }

    /// The planner, for the next session.
    pub fn into_planner(self) -> Planner {
        self.planner
    }

    /// The planner the session plans with (its overlay is the newest the session brought up to
    /// date).
    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// The robot reports where it is (`[x, y, z, yaw]`). On its route, the session advances:
    /// into the next target it plans the next segment ([`EventKind::Plan`]); at the terminal
    /// pose it has [`Outcome::Reached`]. Off its route it replans from where it is. The map's
    /// window is recentred on the robot.
    ///
    /// # Errors
    /// [`NavigationError::Ended`] after the session ended; [`NavigationError::Plan`] for a pose
    /// too far from the map or a failed read; [`NavigationError::Geometry`] for a pose the map
    /// cannot centre on; [`NavigationError::Write`] if a repair's status write fails.
    pub fn robot_localised<S: SceneWrite>(&mut self, scene: &mut S, pose: [f64; 4]) -> Result<()> {
        self.ensure_navigating()?;
        let started = Instant::now();
        self.begin_event();
        let at = self
            .planner
            .index()
            .localize(pose, self.config.plan.max_distance_m)?;
        self.map.recentre(at.position)?;
        let on_route = self
            .segment
            .poses
            .iter()
            .position(|route_pose| route_pose.pose == at.pose);
        let entered_next = self.segment.from_target != self.segment.to_target
            && at.target == self.segment.to_target;
        self.at = at;
        if !entered_next && let Some(index) = on_route {
            self.progress = index;
            self.check_reached(started);
            return Ok(());
        }
        // Into the next target (the paper's "localised within the local layers of T_i+1"),
        // or off the route: plan on from here.
        self.replan_from_here(scene, started)
    }

    /// The robot perceived an obstruction: the map is updated (or the edge marked Blocked) and
    /// the current segment repaired by the cascade of DESIGN.md step 7. Returns the events it
    /// logged (none when the route is not in the way).
    ///
    /// # Errors
    /// [`NavigationError::Ended`] after the session ended; [`NavigationError::Geometry`] for a
    /// box or point the map refuses; [`NavigationError::Write`] when a status write fails
    /// (an explicit edge that is not traversable included); [`NavigationError::Plan`] when a
    /// replan fails for another reason than no path.
    pub fn report_obstruction<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        obstruction: &Obstruction,
    ) -> Result<&[Event]> {
        self.ensure_navigating()?;
        self.begin_event();
        let first_new = self.events.len();
        match obstruction {
            Obstruction::Box { min_m, max_m } => {
                self.map.insert_box(*min_m, *max_m)?;
            }
            Obstruction::Points(points_m) => {
                self.map.insert_points(points_m)?;
            }
            Obstruction::Edge(edge_id) => self.report_edge(scene, *edge_id)?,
        }
        if self.outcome.is_none() {
            self.repair(scene)?;
        }
        Ok(self.events.get(first_new..).unwrap_or(&[]))
    }

    /// The robot sees a box free again: its voxels are cleared, and every edge this session
    /// blocked because of the map whose stretch is now free is set Traversable again (with the
    /// Target-Target edges its blocking caused). Returns the cleared edges, by id. The route is
    /// not replanned: the next plan (the next segment) may use them.
    ///
    /// # Errors
    /// [`NavigationError::Geometry`] for a bad box; [`NavigationError::Write`] when a status
    /// write fails.
    pub fn report_clear<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        min_m: [f64; 3],
        max_m: [f64; 3],
    ) -> Result<Vec<EdgeId>> {
        self.map.clear_box(min_m, max_m)?;
        let mut free = Vec::new();
        for blocked in self.blocked.values() {
            if let Some((from_m, to_m)) = blocked.stretch_m
                && self
                    .map
                    .check_route(&self.config.robot, &[from_m, to_m])?
                    .is_free()
            {
                free.push(blocked.edge_id);
            }
        }
        let caused: Vec<EdgeId> = self
            .blocked
            .values()
            .filter(|blocked| blocked.caused_by.is_some_and(|cause| free.contains(&cause)))
            .map(|blocked| blocked.edge_id)
            .collect();
        free.extend(caused);
        free.sort_unstable();
        free.dedup();
        for edge_id in &free {
            self.clear_edge(scene, *edge_id, "obstruction gone: the way is free again")?;
        }
        Ok(free)
    }

    /// Sets an edge Traversable again (the autonomy stack saw a door open), with `reason`.
    ///
    /// # Errors
    /// [`NavigationError::Write`] when the status write fails.
    pub fn clear_edge<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        edge_id: EdgeId,
        reason: &str,
    ) -> Result<()> {
        scene
            .set_edge_status(edge_id, TraversalStatus::Traversable, reason)
            .map_err(write_error(edge_id))?;
        self.blocked.remove(&edge_id);
        Ok(())
    }

    fn ensure_navigating(&self) -> Result<()> {
        match &self.outcome {
            None => Ok(()),
            Some(outcome) => Err(NavigationError::Ended {
                outcome: outcome.name(),
            }),
        }
    }

    /// Starts deciding a new event: nothing spent, no steps yet; writes of a decision that
    /// failed before logging its event stay pending without one.
    fn begin_event(&mut self) {
        self.spent = EventTiming::default();
        self.steps.clear();
        self.release_uncarried();
    }

    fn push(&mut self, kind: EventKind, edges_exposed: u64, started: Instant) {
        let step = self.events.len() as u64;
        let pending_durable = self.carry_commits(step, started);
        self.events.push(Event {
            step,
            kind,
            edges_exposed,
            micros: micros_since(started),
            timing: std::mem::take(&mut self.spent),
            pending_durable,
            plan_steps: std::mem::take(&mut self.steps),
        });
    }

    /// Counts the steps of a plan that returned a route in the event being decided.
    fn note_steps(&mut self, planned: &spade_planner::Result<Route>) {
        if let Ok(route) = planned {
            self.steps.extend(route.steps.iter().map(|step| step.step));
        }
    }

    /// Plans from the robot to `terminal` with the session's options, timed.
    fn plan_to<S: SceneRead>(
        &mut self,
        scene: &S,
        terminal: &Terminal,
    ) -> spade_planner::Result<Route> {
        let started = Instant::now();
        let planned = self
            .planner
            .plan_from(scene, &self.at, terminal, &self.config.plan);
        self.spent.plan_micros += micros_since(started);
        self.note_steps(&planned);
        planned
    }

    /// Plans only the current segment's local route from the robot into `to_target`, as if
    /// `avoid_edges` were Blocked, timed.
    fn plan_into<S: SceneRead>(
        &mut self,
        scene: &S,
        to_target: NodeId,
        avoid_edges: &[EdgeId],
    ) -> spade_planner::Result<Route> {
        let started = Instant::now();
        let planned = self
            .planner
            .plan_segment_avoiding(scene, &self.at, to_target, avoid_edges);
        self.spent.plan_micros += micros_since(started);
        self.note_steps(&planned);
        planned
    }

    fn push_plan(&mut self, edges_exposed: u64, started: Instant) {
        let kind = EventKind::Plan {
            from_target: self.segment.from_target,
            to_target: self.segment.to_target,
        };
        self.push(kind, edges_exposed, started);
    }

    /// Ends the session: the robot stays where it is, so its segment is that pose alone.
    fn unreachable(&mut self, reason: String, edges_exposed: u64, started: Instant) {
        self.segment = Segment {
            from_target: self.at.target,
            to_target: self.at.target,
            levels: vec![self.at.level],
            poses: vec![RoutePose {
                pose: self.at.pose,
                level: self.at.level,
                target: self.at.target,
                position: self.at.position,
                via_edge: None,
                edge_cost_m: 0.0,
            }],
        };
        self.progress = 0;
        let blocked_edges = self.blocked_edges();
        self.outcome = Some(Outcome::Unreachable {
            blocked_edges: blocked_edges.clone(),
            reason: reason.clone(),
        });
        self.push(
            EventKind::Unreachable {
                blocked_edges,
                reason,
            },
            edges_exposed,
            started,
        );
    }

    fn is_terminal_segment(&self) -> bool {
        self.segment.from_target == self.segment.to_target
    }

    /// Reached when the robot stands at the terminal segment's last pose.
    fn check_reached(&mut self, started: Instant) {
        if !self.is_terminal_segment() || self.progress + 1 < self.segment.poses.len() {
            return;
        }
        let Some(last) = self.segment.poses.last() else {
            return;
        };
        let pose = last.pose;
        self.outcome = Some(Outcome::Reached { pose });
        self.push(EventKind::Reached { pose }, 0, started);
    }

    /// Makes the route's first segment the current one, from the robot's pose.
    fn take_route(&mut self, route: &Route) -> Result<()> {
        let Some(segment) = route.segments.first() else {
            return Err(NavigationError::Inconsistent {
                reason: "a route without segments".to_owned(),
            });
        };
        self.segment = segment.clone();
        self.route_targets.clone_from(&route.targets);
        self.route_cost_m = route.global_cost_m;
        self.progress = 0;
        Ok(())
    }

    /// After a plan: reached already (a goal where the robot stands), else repair the new
    /// segment against what the map already knows.
    fn after_plan<S: SceneWrite>(&mut self, scene: &mut S) -> Result<()> {
        self.check_reached(Instant::now());
        if self.outcome.is_none() {
            self.repair(scene)?;
        }
        Ok(())
    }

    fn replan_from_here<S: SceneWrite>(&mut self, scene: &mut S, started: Instant) -> Result<()> {
        let terminal = self.terminal;
        let planned = self.plan_to(&*scene, &terminal);
        let edges_exposed = self.planner.last_touched().edges_exposed;
        match planned {
            Ok(route) => {
                self.take_route(&route)?;
                self.push_plan(edges_exposed, started);
                self.after_plan(scene)
            }
            Err(error @ PlanError::NoPath { .. }) => {
                self.unreachable(error.to_string(), edges_exposed, started);
                Ok(())
            }
            Err(error) => Err(error.into()),
        }
    }
}
