//! `spade simulate`: a mission of a simulated robot through a store's city with hidden
//! obstructions; one JSON record per planning event, then a summary.
//!
//! The mission runs on the store itself ([`spade_storage::Store`] is a
//! [`SceneWrite`](spade_model::read::SceneWrite)): every status change is a durable,
//! versioned write with its reason, so the store keeps the edges found Blocked. Simulate on a
//! copy of a store you want to keep unchanged.

use anyhow::{Context, Result};
use serde::Serialize;
use spade_navigation::EventKind;
use spade_sim::{GoalOutcome, MissionConfig, MissionEvent, MissionSummary, Strategy, run_mission};
use spade_storage::Store;

/// One event of `spade simulate --json`.
#[derive(Debug, Serialize)]
pub struct EventJson {
    /// The goal, from 0.
    pub goal: usize,
    /// The time step it happened at.
    pub step: u64,
    /// plan, geometric-detour, local-replan, global-replan, reached or unreachable.
    pub kind: &'static str,
    /// Edges of the graphs its plans were given.
    pub edges_exposed: u64,
    /// Wall time, microseconds.
    pub micros: u64,
    /// Of which geometric detour searches, microseconds.
    pub detour_micros: u64,
    /// Of which durable status writes, microseconds.
    pub write_micros: u64,
    /// Of which plans (failed ones included), microseconds.
    pub plan_micros: u64,
    /// The edges it marked Blocked (a replan), or every edge found blocked (unreachable).
    pub blocked_edges: Vec<u64>,
}

impl From<&MissionEvent> for EventJson {
    fn from(event: &MissionEvent) -> EventJson {
        let blocked_edges = match &event.kind {
            EventKind::LocalReplan { blocked_edge } => vec![blocked_edge.0],
            EventKind::GlobalReplan {
                blocked_pose_edge,
                blocked_target_edge,
            } => blocked_pose_edge
                .iter()
                .chain(blocked_target_edge)
                .map(|edge| edge.0)
                .collect(),
            EventKind::Unreachable { blocked_edges, .. } => {
                blocked_edges.iter().map(|edge| edge.0).collect()
            }
            EventKind::Plan { .. }
            | EventKind::GeometricDetour { .. }
            | EventKind::Reached { .. } => Vec::new(),
        };
        EventJson {
            goal: event.goal_index,
            step: event.step,
            kind: event.kind.name(),
            edges_exposed: event.edges_exposed,
            micros: event.micros,
            detour_micros: event.timing.detour_micros,
            write_micros: event.timing.write_micros,
            plan_micros: event.timing.plan_micros,
            blocked_edges,
        }
    }
}

/// The summary line of `spade simulate --json`.
#[derive(Debug, Serialize)]
pub struct SummaryJson {
    /// spade or global.
    pub strategy: &'static str,
    /// Goals.
    pub goals: usize,
    /// Goals reached.
    pub reached: usize,
    /// Goals unreachable.
    pub unreachable: usize,
    /// Events per kind.
    pub counts: std::collections::BTreeMap<&'static str, u64>,
    /// Planning time of every event, microseconds.
    pub planning_micros: u64,
    /// Median edges exposed over the replanning events (local and global replans), null
    /// without any.
    pub median_edges_exposed_per_replan: Option<u64>,
    /// Median microseconds of the replanning events, null without any.
    pub median_micros_per_replan: Option<u64>,
    /// Hidden obstructions placed.
    pub obstructions: usize,
    /// Time steps simulated.
    pub steps: u64,
    /// Points of the robot's path inside a true obstruction (0: it never hit one).
    pub collisions: u64,
    /// Blocked edges the robot followed (0: it never did).
    pub blocked_traversals: u64,
    /// Edges marked Blocked during the mission.
    pub blocked_edges: usize,
}

/// Runs the mission on `store` and prints the log and the summary.
///
/// # Errors
/// If the mission config is out of bounds, the store cannot be read or written, or planning
/// fails for another reason than no path; and if a goal ran out of time steps (a bug).
pub fn run(
    store: &mut Store,
    goals: usize,
    obstructions: usize,
    seed: u64,
    strategy: Strategy,
    json: bool,
) -> Result<()> {
    let config = MissionConfig::new(goals, obstructions, seed, strategy)?;
    let report = run_mission(store, &config)
        .with_context(|| format!("the {strategy} mission of seed {seed} failed"))?;
    let summary: MissionSummary = report.summary();
    let view = SummaryJson {
        strategy: strategy.as_str(),
        goals: summary.goals,
        reached: summary.reached,
        unreachable: summary.unreachable,
        counts: summary.counts.clone(),
        planning_micros: summary.planning_micros,
        median_edges_exposed_per_replan: summary.median_edges_exposed_per_replan,
        median_micros_per_replan: summary.median_micros_per_replan,
        obstructions: report.obstructions.len(),
        steps: report.steps,
        collisions: report.collisions,
        blocked_traversals: report.blocked_traversals,
        blocked_edges: report.blocked_edges.len(),
    };
    if json {
        for event in &report.events {
            println!("{}", serde_json::to_string(&EventJson::from(event))?);
        }
        println!("{}", serde_json::to_string(&view)?);
    } else {
        for event in &report.events {
            let line = EventJson::from(event);
            let blocked = if line.blocked_edges.is_empty() {
                String::new()
            } else {
                format!(", blocked {:?}", line.blocked_edges)
            };
            println!(
                "goal {} step {:>6}  {:<16} {:>8} edges exposed {:>9} us{blocked}",
                line.goal, line.step, line.kind, line.edges_exposed, line.micros
            );
        }
        for (index, goal) in report.goals.iter().enumerate() {
            println!("goal {index}: {} -> {:?}", goal.goal, goal.outcome);
        }
        let median = |value: Option<u64>| value.map_or("-".to_owned(), |value| value.to_string());
        println!(
            "{} mission: {} goals, {} reached, {} unreachable; {} obstructions, {} steps",
            view.strategy,
            view.goals,
            view.reached,
            view.unreachable,
            view.obstructions,
            view.steps
        );
        let counts: Vec<String> = view
            .counts
            .iter()
            .map(|(kind, count)| format!("{kind} {count}"))
            .collect();
        println!("events: {}", counts.join(", "));
        println!(
            "planning {} us in total; per replan median {} edges exposed, {} us",
            view.planning_micros,
            median(view.median_edges_exposed_per_replan),
            median(view.median_micros_per_replan)
        );
        println!(
            "collisions {}, blocked edges followed {}, edges blocked {}",
            view.collisions, view.blocked_traversals, view.blocked_edges
        );
    }
    if report
        .goals
        .iter()
        .any(|goal| goal.outcome == GoalOutcome::StepLimit)
    {
        anyhow::bail!("a goal ran out of time steps: the simulation is stuck");
    }
    Ok(())
}
