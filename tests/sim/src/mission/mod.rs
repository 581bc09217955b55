//! Missions: a simulated robot goes to a sequence of goals through a city with hidden
//! obstructions, planning with one of two strategies, and every planning event is logged with
//! the time step it happened at.
//!
//! * [`Strategy::Spade`]: a [`Navigation`](spade_navigation::Navigation) session per goal, SPADE's local-first cascade
//!   (geometric detour, then local replan, then global replan).
//! * [`Strategy::Global`]: the decoupled baseline of existing pipelines: on any obstruction in
//!   the way, the pose edge is marked Blocked and the whole route replanned from scratch over
//!   the entire graph with a [`PlannerKind::Flat`] planner (every event exposes the flat
//!   graph's edges). Its flat graph is built once and patched in place at each status write
//!   ([`Planner::note_edge_status`]), so that a replan costs the write and the search, as
//!   spade's does, not a rebuild of the graph.
//!
//! Obstructions ([`place_obstructions`]) are axis-aligned boxes across the pose crossings of
//! the city: across the streets between targets, and across the ring edges around targets;
//! some small enough to go around, some too wide. The robot perceives one when it comes
//! within [`MissionConfig::sensor_range_m`] of it, and reports it then (once per goal: each
//! goal starts with an empty occupancy map, the Blocked edges stay in the scene).
//!
//! The robot is localised at every pose of its route it reaches; it stops there for the step.
//! When a report changes its route mid-stretch it goes back to the pose it left (the way it
//! came is free) and follows the new route from there.
//!
//! Both strategies hand the robot a replan's route as soon as it is planned, its status write
//! committed but not yet durable, and then wait for the write: an event's `micros` is the time
//! until the route was available, its `durable_micros` the time until the write was durable.
//!

mod global;
mod obstacles;
mod spade;
#[cfg(test)]
mod tests;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_geometry::{GeometryError, MapConfig, Robot};
use spade_model::read::SceneWrite;
use spade_model::{EdgeId, NodeId};
use spade_navigation::{EventKind, EventTiming, NavigationError};
use spade_planner::{PlanError, PlanOptions, Planner, PlannerKind, PoseIndex, RoutePose, Step};

use self::obstacles::pose_edges;
use crate::robot::{SAME_POINT_M, SimRobot, distance_m};

pub use self::obstacles::{HiddenObstruction, Placement, place_obstructions};

/// What a mission can fail with. No way to a goal is not an error: the goal is
/// [`GoalOutcome::Unreachable`].
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A config field is out of bounds.
    #[error("mission config {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The navigation session failed.
    #[error(transparent)]
    Navigation(#[from] NavigationError),
    /// Planning failed for another reason than no path.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The occupancy map refused an update.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// The scene could not be read or written.
    #[error("the scene failed: {what}")]
    Scene {
        /// What was being done.
        what: String,
        /// The scene's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl SimError {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> SimError {
        SimError::Config {
            field,
            reason: reason.into(),
        }
    }

    fn scene<E: std::error::Error + Send + Sync + 'static>(
        what: impl Into<String>,
    ) -> impl FnOnce(E) -> SimError {
        let what = what.into();
        move |error| SimError::Scene {
            what,
            source: Box::new(error),
        }
    }
}

/// How a mission replans.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Strategy {
    /// SPADE's local-first cascade ([`Navigation`](spade_navigation::Navigation)).
    Spade,
    /// Block the edge and replan the whole route over the entire graph (flat).
    Global,
}

impl Strategy {
    /// The name on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Strategy::Spade => "spade",
            Strategy::Global => "global",
        }
    }
}

impl fmt::Display for Strategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The error of parsing a [`Strategy`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown strategy `{0}`: expected spade or global")]
pub struct UnknownStrategy(pub String);

impl FromStr for Strategy {
    type Err = UnknownStrategy;

    fn from_str(name: &str) -> Result<Strategy, UnknownStrategy> {
        match name {
            "spade" => Ok(Strategy::Spade),
            "global" => Ok(Strategy::Global),
            other => Err(UnknownStrategy(other.chars().take(64).collect())),
        }
    }
}

/// A mission.
#[derive(Clone, Debug, PartialEq)]
pub struct MissionConfig {
    /// How many goals (`GoTo #<target>`, seeded, each another target than the last).
    pub goals: usize,
    /// How many hidden obstructions.
    pub obstructions: usize,
    /// Seed of the start, the goals and the obstructions.
    pub seed: u64,
    /// How the robot replans.
    pub strategy: Strategy,
    /// The robot's shape.
    pub robot: Robot,
    /// Speed, metres per second.
    pub speed_m_s: f64,
    /// Time step, seconds.
    pub step_s: f64,
    /// How far the robot perceives obstructions, metres. With the window's half extent it
    /// must cover the longest stretch plus this range, so that what the robot reports lands
    /// in the map (the window follows the localisations, not the robot between them).
    pub sensor_range_m: f64,
    /// The occupancy map of both strategies.
    pub map: MapConfig,
    /// The most nodes a geometric detour search may expand (spade): the local layer's budget;
    /// a way around that needs more is no detour, and the cascade goes on to replan.
    pub detour_max_expansions: u64,
    /// The most time steps per goal before the goal is given up ([`GoalOutcome::StepLimit`]).
    pub max_steps_per_goal: u64,
}

impl MissionConfig {
    /// Default robot (a 0.3 m x 1.2 m capsule), 1.5 m/s, 0.5 s steps, 12 m sensor range, an
    /// 60 m x 60 m x 40 m occupancy window at 0.2 m (a street crossing is up to 32 m long),
    /// detour searches of at most 2,000 expansions.
    ///
    /// # Errors
    /// Never in practice: the default robot shape is valid.
    pub fn new(
        goals: usize,
        obstructions: usize,
        seed: u64,
        strategy: Strategy,
    ) -> Result<MissionConfig, SimError> {
        Ok(MissionConfig {
            goals,
            obstructions,
            seed,
            strategy,
            robot: Robot::capsule(0.3, 1.2)?,
            speed_m_s: 1.5,
            step_s: 0.5,
            sensor_range_m: 12.0,
            map: MapConfig {
                half_extents_m: [30.0, 30.0, 20.0],
                ..MapConfig::default()
            },
            detour_max_expansions: 2_000,
            max_steps_per_goal: 50_000,
        })
    }
}

/// One planning event of a mission.
#[derive(Clone, Debug, PartialEq)]
pub struct MissionEvent {
    /// The goal it belongs to, from 0.
    pub goal_index: usize,
    /// The time step it happened at, from 0 over the whole mission.
    pub step: u64,
    /// What happened.
    pub kind: EventKind,
    /// Edges of the graphs the event's plans were given.
    pub edges_exposed: u64,
    /// Wall time of the decision until its route was available to the robot, microseconds (not
    /// deterministic).
    pub micros: u64,
    /// Where `micros` went: detour searches, status writes (their commits), plans (not
    /// deterministic).
    pub timing: EventTiming,
    /// Wall time from the decision's start until its status write was durable, microseconds,
    /// as the runner saw it (it waits once the call that logged the event returns); `None` when
    /// the event left no write to flush (not deterministic).
    pub durable_micros: Option<u64>,
    /// The planner steps of the event's plans that returned a route: a plan that reused the
    /// rest of the previous route has no search step ([`is_search`]).
    pub plan_steps: Vec<Step>,
}

/// Whether a planner step searched a graph (rather than customise, unpack, localise or resolve):
/// a plan without one reused the rest of the previous route.
pub fn is_search(step: &Step) -> bool {
    match step {
        Step::Global
        | Step::Segment { .. }
        | Step::Terminal { .. }
        | Step::Flat
        | Step::Cells
        | Step::Overlay => true,
        Step::Localize | Step::Resolve | Step::Customise | Step::Unpack => false,
    }
}

/// How a goal ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GoalOutcome {
    /// The robot reached it.
    Reached,
    /// No route was left.
    Unreachable,
    /// [`MissionConfig::max_steps_per_goal`] ran out (a bug if it happens).
    StepLimit,
}

/// One goal and how it ended.
#[derive(Clone, Debug, PartialEq)]
pub struct GoalReport {
    /// The goal, in the goal grammar.
    pub goal: String,
    /// The pose the robot was localised at when the goal began.
    pub start_pose: NodeId,
    /// How it ended.
    pub outcome: GoalOutcome,
}

/// What a mission did.
#[derive(Clone, Debug, PartialEq)]
pub struct MissionReport {
    /// The strategy.
    pub strategy: Strategy,
    /// The goals, in order.
    pub goals: Vec<GoalReport>,
    /// Every event, in order.
    pub events: Vec<MissionEvent>,
    /// The hidden obstructions.
    pub obstructions: Vec<HiddenObstruction>,
    /// Time steps.
    pub steps: u64,
    /// Points of the robot's path (sampled every 5 cm) inside an occupied voxel of a true
    /// obstruction (its box grown by one voxel): 0 when the robot never hit one.
    pub collisions: u64,
    /// Pose edges the robot followed while they were Blocked: 0 when it never did.
    pub blocked_traversals: u64,
    /// Every edge marked Blocked during the mission, by id.
    pub blocked_edges: Vec<EdgeId>,
}

/// The event kinds in the order summaries list them.
pub const EVENT_KINDS: [&str; 6] = [
    "plan",
    "geometric-detour",
    "local-replan",
    "global-replan",
    "reached",
    "unreachable",
];

/// A mission's figures.
#[derive(Clone, Debug, PartialEq)]
pub struct MissionSummary {
    /// Goals.
    pub goals: usize,
    /// Goals reached.
    pub reached: usize,
    /// Goals unreachable.
    pub unreachable: usize,
    /// Goals given up at the step limit.
    pub step_limit: usize,
    /// Events per kind, every kind of [`EVENT_KINDS`] present.
    pub counts: BTreeMap<&'static str, u64>,
    /// Planning time of every event, microseconds (each until its route was available).
    pub planning_micros: u64,
    /// Plan events (a segment planned at the start or on entering the next target, or off the
    /// route).
    pub plans: u64,
    /// Plan events whose plan searched; the rest reused the previous route.
    pub plans_searched: u64,
    /// Median edges exposed over the replanning events (local and global replans; a
    /// geometric detour exposes none), `None` without any.
    pub median_edges_exposed_per_replan: Option<u64>,
    /// Median microseconds of the replanning events.
    pub median_micros_per_replan: Option<u64>,
}

fn median(mut values: Vec<u64>) -> Option<u64> {
    values.sort_unstable();
    values.get(values.len() / 2).copied()
}

impl MissionReport {
    /// The mission's figures.
    pub fn summary(&self) -> MissionSummary {
        let count = |outcome: GoalOutcome| {
            self.goals
                .iter()
                .filter(|goal| goal.outcome == outcome)
                .count()
        };
        let mut counts: BTreeMap<&'static str, u64> =
            EVENT_KINDS.iter().map(|kind| (*kind, 0)).collect();
        for event in &self.events {
            *counts.entry(event.kind.name()).or_default() += 1;
        }
        let replans: Vec<&MissionEvent> = self
            .events
            .iter()
            .filter(|event| {
                matches!(
                    event.kind,
                    EventKind::LocalReplan { .. } | EventKind::GlobalReplan { .. }
                )
            })
            .collect();
        let plans: Vec<&MissionEvent> = self
            .events
            .iter()
            .filter(|event| matches!(event.kind, EventKind::Plan { .. }))
            .collect();
        MissionSummary {
            goals: self.goals.len(),
            reached: count(GoalOutcome::Reached),
            unreachable: count(GoalOutcome::Unreachable),
            step_limit: count(GoalOutcome::StepLimit),
            counts,
            planning_micros: self.events.iter().map(|event| event.micros).sum(),
            plans: plans.len() as u64,
            plans_searched: plans
                .iter()
                .filter(|event| event.plan_steps.iter().any(is_search))
                .count() as u64,
            median_edges_exposed_per_replan: median(
                replans.iter().map(|event| event.edges_exposed).collect(),
            ),
            median_micros_per_replan: median(replans.iter().map(|event| event.micros).collect()),
        }
    }

    /// The log without its wall times: what must be equal across runs of one seed.
    pub fn deterministic_log(&self) -> Vec<(usize, u64, EventKind, u64)> {
        self.events
            .iter()
            .map(|event| {
                (
                    event.goal_index,
                    event.step,
                    event.kind.clone(),
                    event.edges_exposed,
                )
            })
            .collect()
    }
}

/// The targets of the index a robot can arrive at (a transition level with a pose), by id: a
/// map may hold others (an irregular city, a real scan), which a mission does not go to.
fn target_ids(index: &PoseIndex) -> Vec<NodeId> {
    let arrivable = |target: &NodeId| {
        index
            .target(*target)
            .and_then(|target| target.transition_level)
            .and_then(|level| index.level(level))
            .is_some_and(|level| !level.poses.is_empty())
    };
    let mut ids: Vec<NodeId> = index
        .target_names()
        .flat_map(|name| index.targets_named(name).iter().copied())
        .filter(arrivable)
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// Runs a mission over `scene`: places the obstructions, starts the robot at the first pose
/// of a seeded target's transition level, and goes to `config.goals` seeded targets in order.
/// Status changes go through [`SceneWrite`]: on a store they are durable.
///
/// # Errors
/// [`SimError::Config`] for a bad config or a map without targets; the navigation's, the
/// planner's and the scene's errors otherwise.
pub fn run_mission<S: SceneWrite>(
    scene: &mut S,
    config: &MissionConfig,
) -> Result<MissionReport, SimError> {
    if !(config.sensor_range_m.is_finite() && config.sensor_range_m > 0.0) {
        return Err(SimError::config("sensor_range_m", "must be finite and > 0"));
    }
    let kind = match config.strategy {
        Strategy::Spade => PlannerKind::Spade,
        Strategy::Global => PlannerKind::Flat,
    };
    let planner = Planner::new(&*scene, kind)?;
    let index = planner.index().clone();
    let obstructions = place_obstructions(&*scene, &index, config.obstructions, config.seed)?;
    let (_, initially_blocked) = pose_edges(&*scene, &index)?;
    let targets = target_ids(&index);
    if targets.is_empty() {
        return Err(SimError::config("scene", "the map has no target"));
    }
    let (start_target, goals) = seeded_goals(&targets, config.goals, config.seed)?;
    let start_m = start_position(&index, start_target)?;
    let robot = SimRobot::new(start_m, config.speed_m_s, config.step_s)?;
    let mut mission = Mission {
        config,
        index,
        obstructions,
        robot,
        blocked: initially_blocked,
        report: MissionReport {
            strategy: config.strategy,
            goals: Vec::new(),
            events: Vec::new(),
            obstructions: Vec::new(),
            steps: 0,
            collisions: 0,
            blocked_traversals: 0,
            blocked_edges: Vec::new(),
        },
    };
    let mut planner = planner;
    for (goal_index, goal) in goals.iter().enumerate() {
        let [x, y, z] = mission.robot.position_m();
        let start_pose = mission
            .index
            .localize([x, y, z, 0.0], PlanOptions::default().max_distance_m)?
            .pose;
        let (outcome, back) = match config.strategy {
            Strategy::Spade => mission.spade_goal(scene, planner, goal_index, goal)?,
            Strategy::Global => mission.global_goal(scene, planner, goal_index, goal)?,
        };
        planner = back;
        mission.report.goals.push(GoalReport {
            goal: goal.clone(),
            start_pose,
            outcome,
        });
    }
    mission.report.obstructions = mission.obstructions.clone();
    mission.report.blocked_edges = mission.blocked.iter().copied().collect();
    Ok(mission.report)
}

/// The seeded start target of a mission and its goals (`GoTo #<target>`), each another target
/// than the last when the map has more than one.
fn seeded_goals(
    targets: &[NodeId],
    count: usize,
    seed: u64,
) -> Result<(NodeId, Vec<String>), SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pick = |rng: &mut ChaCha8Rng| targets.get(rng.random_range(0..targets.len())).copied();
    let start_target = pick(&mut rng).ok_or_else(|| SimError::config("scene", "no target"))?;
    let mut goals = Vec::with_capacity(count);
    let mut last = start_target;
    for _ in 0..count {
        let mut goal = last;
        if targets.len() > 1 {
            while goal == last {
                goal = pick(&mut rng).unwrap_or(last);
            }
        }
        goals.push(format!("GoTo #{goal}"));
        last = goal;
    }
    Ok((start_target, goals))
}

/// Where the robot starts: the first pose of the start target's transition level, metres.
fn start_position(index: &PoseIndex, start_target: NodeId) -> Result<[f64; 3], SimError> {
    index
        .target(start_target)
        .and_then(|target| target.transition_level)
        .and_then(|level| index.level(level))
        .and_then(|level| level.poses.first())
        .and_then(|pose| index.pose(*pose))
        .map(|pose| pose.position)
        .ok_or_else(|| SimError::config("scene", "the start target has no pose"))
}

/// One mission under way: what both strategies' runners share.
struct Mission<'a> {
    config: &'a MissionConfig,
    index: std::sync::Arc<PoseIndex>,
    obstructions: Vec<HiddenObstruction>,
    robot: SimRobot,
    /// Every edge Blocked now (no strategy clears one), by id.
    blocked: BTreeSet<EdgeId>,
    report: MissionReport,
}

/// The voxel edge of the default map: a true box grown by it covers its occupied voxels.
const VOXEL_M: f64 = 0.2;

impl Mission<'_> {
    /// A route pose as the robot reports it: `[x, y, z, yaw]`, the yaw the index gives it.
    fn pose4(&self, pose: &RoutePose) -> [f64; 4] {
        let yaw = self
            .index
            .pose(pose.pose)
            .map_or(0.0, |entry| entry.yaw_rad);
        let [x, y, z] = pose.position;
        [x, y, z, yaw]
    }

    /// One time step of the robot: moves, counts collisions with the true boxes, returns
    /// whether it stopped at `stop`.
    fn move_robot(&mut self, stop: Option<[f64; 3]>) -> bool {
        let swept = self.robot.step(stop);
        for pair in swept.windows(2) {
            let [from, to] = pair else { continue };
            let samples = (distance_m(*from, *to) / 0.05).ceil().max(1.0) as u64;
            for sample in 0..=samples {
                let t = sample as f64 / samples as f64;
                let point = [
                    from[0] + t * (to[0] - from[0]),
                    from[1] + t * (to[1] - from[1]),
                    from[2] + t * (to[2] - from[2]),
                ];
                if self
                    .obstructions
                    .iter()
                    .any(|obstruction| obstruction.distance_m(point) <= VOXEL_M)
                {
                    self.report.collisions += 1;
                }
            }
        }
        self.report.steps += 1;
        stop.is_some_and(|stop| distance_m(stop, self.robot.position_m()) <= SAME_POINT_M)
    }

    /// Obstructions newly within sensor range, by index.
    fn newly_seen(&self, seen: &mut BTreeSet<usize>) -> Vec<HiddenObstruction> {
        let position = self.robot.position_m();
        let mut found = Vec::new();
        for (slot, obstruction) in self.obstructions.iter().enumerate() {
            if !seen.contains(&slot)
                && obstruction.distance_m(position) <= self.config.sensor_range_m
            {
                seen.insert(slot);
                found.push(*obstruction);
            }
        }
        found
    }

    /// Counts a pose edge the robot followed while it was Blocked.
    fn traversed(&mut self, via_edge: Option<EdgeId>) {
        if via_edge.is_some_and(|edge_id| self.blocked.contains(&edge_id)) {
            self.report.blocked_traversals += 1;
        }
    }

    /// Logs an event at the current time step; its durability, if it wrote, is set once waited
    /// for.
    fn push(
        &mut self,
        goal_index: usize,
        kind: EventKind,
        edges_exposed: u64,
        micros: u64,
        timing: EventTiming,
        plan_steps: Vec<Step>,
    ) {
        self.report.events.push(MissionEvent {
            goal_index,
            step: self.report.steps,
            kind,
            edges_exposed,
            micros,
            timing,
            durable_micros: None,
            plan_steps,
        });
    }
}
