//! Missions: a simulated robot goes to a sequence of goals through a city with hidden
//! obstructions, planning with one of two strategies, and every planning event is logged with
//! the time step it happened at.
//!
//! * [`Strategy::Spade`]: a [`Navigation`] session per goal, SPADE's local-first cascade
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
//! Deterministic: the same scene, config and seed give the same log, but for `micros`.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_geometry::{GeometryError, MapConfig, OccupancyMap, Robot};
use spade_model::read::{SceneRead, SceneWrite, StatusWrite};
use spade_model::{EdgeId, NodeId, Relation, TraversalStatus};
use spade_navigation::{
    EventKind, EventTiming, Navigation, NavigationConfig, NavigationError, Obstruction, Outcome,
};
use spade_planner::{
    Localized, PlanError, PlanOptions, Planner, PlannerKind, PoseIndex, RoutePose, Terminal,
    parse_goal, resolve,
};

use crate::robot::{SAME_POINT_M, SimRobot, distance_m};
use crate::{LEVEL_HEIGHT_M, POSE_HEIGHT_M};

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
    /// SPADE's local-first cascade ([`Navigation`]).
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

/// Where a hidden obstruction was placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Placement {
    /// Across a street: a pose crossing between two targets.
    Street,
    /// Around a target: a ring edge of its Level-0.
    Ring,
}

/// A hidden obstruction: a box the robot perceives only within sensor range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HiddenObstruction {
    /// Minimum corner, metres, map frame.
    pub min_m: [f64; 3],
    /// Maximum corner, metres, map frame.
    pub max_m: [f64; 3],
    /// The pose edge it was placed across.
    pub edge_id: EdgeId,
    /// Where.
    pub placement: Placement,
}

impl HiddenObstruction {
    /// Distance from `point_m` to the box, metres (0 inside).
    pub fn distance_m(&self, point_m: [f64; 3]) -> f64 {
        let mut sum = 0.0;
        for ((low, high), value) in self.min_m.iter().zip(&self.max_m).zip(point_m) {
            let gap = (low - value).max(0.0).max(value - high);
            sum += gap * gap;
        }
        f64::sqrt(sum)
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
    /// Wall time of the decision, microseconds (not deterministic).
    pub micros: u64,
    /// Where `micros` went: detour searches, status writes, plans (not deterministic).
    pub timing: EventTiming,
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
    /// Planning time of every event, microseconds.
    pub planning_micros: u64,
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
        MissionSummary {
            goals: self.goals.len(),
            reached: count(GoalOutcome::Reached),
            unreachable: count(GoalOutcome::Unreachable),
            step_limit: count(GoalOutcome::StepLimit),
            counts,
            planning_micros: self.events.iter().map(|event| event.micros).sum(),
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

/// The traversable pose edges of a scene: `(edge, from, to)`, by id, and the Blocked ones.
type PoseEdges = (Vec<(EdgeId, NodeId, NodeId)>, BTreeSet<EdgeId>);

fn pose_edges<S: SceneRead>(scene: &S, index: &PoseIndex) -> Result<PoseEdges, SimError> {
    let mut edges = Vec::new();
    let mut blocked = BTreeSet::new();
    scene
        .for_each_edge(&mut |edge| {
            if let Relation::Traversable { status, .. } = edge.relation {
                if status == TraversalStatus::Blocked {
                    blocked.insert(edge.id);
                }
                if index.pose(edge.src).is_some() && index.pose(edge.dst).is_some() {
                    edges.push((edge.id, edge.src, edge.dst));
                }
            }
        })
        .map_err(SimError::scene("reading the edges"))?;
    edges.sort_unstable_by_key(|(edge_id, _, _)| *edge_id);
    Ok((edges, blocked))
}

/// Places `count` hidden boxes, seeded, across Level-0 pose edges: half (rounded up) across
/// streets (crossings between two targets), the rest across ring edges around targets. Each is
/// thin along its edge and 2 m to 16 m across it, so some can be gone around and some block
/// the edge; none comes within 1.5 m of a pose, so no pose is ever inside one. Fewer are placed
/// when the city has too few such edges.
///
/// # Errors
/// [`SimError::Scene`] when the edges cannot be read.
pub fn place_obstructions<S: SceneRead>(
    scene: &S,
    index: &PoseIndex,
    count: usize,
    seed: u64,
) -> Result<Vec<HiddenObstruction>, SimError> {
    let (edges, _) = pose_edges(scene, index)?;
    let ground = |position: [f64; 3]| position[2] < LEVEL_HEIGHT_M;
    let mut streets = Vec::new();
    let mut rings = Vec::new();
    for (edge_id, src, dst) in edges {
        let (Some(a), Some(b)) = (index.pose(src), index.pose(dst)) else {
            continue;
        };
        if !(ground(a.position) && ground(b.position)) {
            continue;
        }
        let entry = (edge_id, a.position, b.position);
        if a.target == b.target {
            rings.push(entry);
        } else {
            streets.push(entry);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(2);
    streets.shuffle(&mut rng);
    rings.shuffle(&mut rng);
    let poses: Vec<[f64; 3]> = index_positions(index);
    let wanted_streets = count.div_ceil(2);
    let mut placed = Vec::with_capacity(count);
    let mut candidates = streets
        .iter()
        .map(|entry| (*entry, Placement::Street))
        .collect::<Vec<_>>();
    for (slot, entry) in rings.iter().enumerate() {
        // Interleave so that too few streets leave room for rings and the other way round.
        let at = (slot + wanted_streets).min(candidates.len());
        candidates.insert(at, (*entry, Placement::Ring));
    }
    let mut streets_placed = 0;
    for ((edge_id, a, b), placement) in candidates {
        if placed.len() >= count {
            break;
        }
        if placement == Placement::Street && streets_placed >= wanted_streets {
            continue;
        }
        let along = [b[0] - a[0], b[1] - a[1]];
        let length = (along[0] * along[0] + along[1] * along[1]).sqrt();
        if length < 4.0 {
            continue;
        }
        let unit = [along[0] / length, along[1] / length];
        let normal = [-unit[1], unit[0]];
        let t = rng.random_range(0.35..=0.65);
        let centre = [a[0] + t * along[0], a[1] + t * along[1]];
        let half_width = if rng.random_bool(0.5) {
            rng.random_range(1.0..=2.0)
        } else {
            rng.random_range(5.0..=8.0)
        };
        let half_depth = 0.5;
        let mut min_m = [f64::INFINITY, f64::INFINITY, 0.0];
        let mut max_m = [f64::NEG_INFINITY, f64::NEG_INFINITY, POSE_HEIGHT_M + 1.5];
        for (s_along, s_across) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
            for axis in 0..2 {
                let value = centre[axis]
                    + s_along * half_depth * unit[axis]
                    + s_across * half_width * normal[axis];
                min_m[axis] = min_m[axis].min(value);
                max_m[axis] = max_m[axis].max(value);
            }
        }
        let obstruction = HiddenObstruction {
            min_m,
            max_m,
            edge_id,
            placement,
        };
        if poses.iter().any(|pose| obstruction.distance_m(*pose) < 1.5) {
            continue;
        }
        if placement == Placement::Street {
            streets_placed += 1;
        }
        placed.push(obstruction);
    }
    Ok(placed)
}

fn index_positions(index: &PoseIndex) -> Vec<[f64; 3]> {
    let mut positions = Vec::new();
    let mut target_ids: Vec<NodeId> = Vec::new();
    for name in index.target_names() {
        target_ids.extend(index.targets_named(name).iter().copied());
    }
    target_ids.sort_unstable();
    target_ids.dedup();
    for target_id in target_ids {
        let Some(target) = index.target(target_id) else {
            continue;
        };
        for level_id in &target.levels {
            let Some(level) = index.level(*level_id) else {
                continue;
            };
            for pose_id in &level.poses {
                if let Some(pose) = index.pose(*pose_id) {
                    positions.push(pose.position);
                }
            }
        }
    }
    positions
}

/// The targets of the index, by id.
fn target_ids(index: &PoseIndex) -> Vec<NodeId> {
    let mut ids: Vec<NodeId> = index
        .target_names()
        .flat_map(|name| index.targets_named(name).iter().copied())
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
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let pick = |rng: &mut ChaCha8Rng| targets.get(rng.random_range(0..targets.len())).copied();
    let start_target = pick(&mut rng).ok_or_else(|| SimError::config("scene", "no target"))?;
    let start_m = index
        .target(start_target)
        .and_then(|target| target.transition_level)
        .and_then(|level| index.level(level))
        .and_then(|level| level.poses.first())
        .and_then(|pose| index.pose(*pose))
        .map(|pose| pose.position)
        .ok_or_else(|| SimError::config("scene", "the start target has no pose"))?;
    let robot = SimRobot::new(start_m, config.speed_m_s, config.step_s)?;
    let mut goals = Vec::with_capacity(config.goals);
    let mut last = start_target;
    for _ in 0..config.goals {
        let mut goal = last;
        if targets.len() > 1 {
            while goal == last {
                goal = pick(&mut rng).unwrap_or(last);
            }
        }
        goals.push(format!("GoTo #{goal}"));
        last = goal;
    }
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

struct Mission<'a> {
    config: &'a MissionConfig,
    index: std::sync::Arc<PoseIndex>,
    obstructions: Vec<HiddenObstruction>,
    robot: SimRobot,
    /// Every edge Blocked now (no strategy clears one), by id.
    blocked: BTreeSet<EdgeId>,
    report: MissionReport,
}

fn micros_since(started: Instant) -> u64 {
    u64::try_from(started.elapsed().as_micros()).unwrap_or(u64::MAX)
}

/// The voxel edge of the default map: a true box grown by it covers its occupied voxels.
const VOXEL_M: f64 = 0.2;

impl Mission<'_> {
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

    fn traversed(&mut self, via_edge: Option<EdgeId>) {
        if via_edge.is_some_and(|edge_id| self.blocked.contains(&edge_id)) {
            self.report.blocked_traversals += 1;
        }
    }

    fn push(
        &mut self,
        goal_index: usize,
        kind: EventKind,
        edges_exposed: u64,
        micros: u64,
        timing: EventTiming,
    ) {
        self.report.events.push(MissionEvent {
            goal_index,
            step: self.report.steps,
            kind,
            edges_exposed,
            micros,
            timing,
        });
    }

    fn spade_goal<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        planner: Planner,
        goal_index: usize,
        goal: &str,
    ) -> Result<(GoalOutcome, Planner), SimError> {
        let mut nav_config = NavigationConfig::for_robot(self.config.robot);
        nav_config.map = self.config.map;
        nav_config.search.max_expansions = self.config.detour_max_expansions;
        let [x, y, z] = self.robot.position_m();
        let mut navigation = Navigation::start(scene, planner, nav_config, goal, [x, y, z, 0.0])?;
        let mut logged = 0;
        let mut seen = BTreeSet::new();
        let mut waypoints: Vec<[f64; 3]> = Vec::new();
        let mut steps = 0;
        self.robot.anchor();
        loop {
            // The log so far, stamped with this step.
            for event in navigation.events().get(logged..).unwrap_or(&[]) {
                self.report.events.push(MissionEvent {
                    goal_index,
                    step: self.report.steps,
                    kind: event.kind.clone(),
                    edges_exposed: event.edges_exposed,
                    micros: event.micros,
                    timing: event.timing,
                });
            }
            logged = navigation.events().len();
            self.blocked.extend(navigation.blocked_edges());
            if let Some(outcome) = navigation.outcome() {
                let outcome = match outcome {
                    Outcome::Reached { .. } => GoalOutcome::Reached,
                    Outcome::Unreachable { .. } => GoalOutcome::Unreachable,
                };
                return Ok((outcome, navigation.into_planner()));
            }
            if steps >= self.config.max_steps_per_goal {
                return Ok((GoalOutcome::StepLimit, navigation.into_planner()));
            }
            let current = navigation.waypoints_m();
            if current != waypoints {
                self.robot.follow(&current);
                waypoints = current;
            }
            let next = navigation.remaining_poses().get(1).copied();
            let arrived = self.move_robot(next.map(|pose| pose.position));
            steps += 1;
            if let Some(pose) = next.filter(|_| arrived) {
                self.traversed(pose.via_edge);
                navigation.robot_localised(scene, self.pose4(&pose))?;
                self.robot.anchor();
                // The window moved: what is in range is perceived (and reported) again.
                seen.clear();
            } else if next.is_none() || self.robot.is_idle() {
                // Nowhere to go on the route: localise where it stands, so the session decides.
                let [x, y, z] = self.robot.position_m();
                navigation.robot_localised(scene, [x, y, z, 0.0])?;
                self.robot.anchor();
            }
            if navigation.outcome().is_some() {
                continue;
            }
            for obstruction in self.newly_seen(&mut seen) {
                let report = Obstruction::Box {
                    min_m: obstruction.min_m,
                    max_m: obstruction.max_m,
                };
                navigation.report_obstruction(scene, &report)?;
                if navigation.outcome().is_some() {
                    break;
                }
            }
        }
    }

    fn global_goal<S: SceneWrite>(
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
            // Repair until the route is free of what the robot knows.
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
                let write_micros = micros_since(write_started);
                self.blocked.insert(edge_id);
                run.blocked_here.push(edge_id);
                let kind = EventKind::GlobalReplan {
                    blocked_pose_edge: Some(edge_id),
                    blocked_target_edge: None,
                };
                run.spent.write_micros += write_micros;
                run.unflushed = Some(after);
                if !self.global_plan(scene, &mut planner, &mut run, &at, kind, started)? {
                    return Ok((GoalOutcome::Unreachable, planner));
                }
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

    /// Plans from `at` over the whole graph, while the store flushes the run's status write
    /// ([`GlobalRun::unflushed`]), and waits for that flush; logs `kind` (with the run's time
    /// spent so far and the plan's), or Unreachable (returning false).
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
        if let Some(revision) = run.unflushed.take() {
            let wait_started = Instant::now();
            scene
                .wait_flushed(revision)
                .map_err(SimError::scene(format!("flushing revision {revision}")))?;
            spent.write_micros += micros_since(wait_started);
        }
        let edges_exposed = planner.last_touched().edges_exposed;
        match planned {
            Ok(route) => {
                run.poses = route.poses();
                run.poses.dedup_by_key(|pose| pose.pose);
                run.progress = 0;
                let micros = micros_since(started);
                self.push(goal_index, kind, edges_exposed, micros, spent);
                Ok(true)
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
                self.push(goal_index, kind, edges_exposed, micros, spent);
                Ok(false)
            }
            Err(error) => Err(error.into()),
        }
    }

    fn push_reached(&mut self, goal_index: usize, run: &GlobalRun) {
        if let Some(last) = run.poses.last() {
            let pose = last.pose;
            let timing = EventTiming::default();
            self.push(goal_index, EventKind::Reached { pose }, 0, 0, timing);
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
    /// runs: waited for before the event is logged.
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
