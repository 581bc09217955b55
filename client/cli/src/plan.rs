//! `spade plan`: one route, printed for a person or as JSON.

use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;
use spade_planner::{PlanOptions, Planner, PlannerKind, Route};
use spade_storage::Store;

/// Parses `x,y,z[,yaw]`.
///
/// # Errors
/// A message naming the part that is not a finite number.
pub fn parse_start(text: &str) -> Result<[f64; 4], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if !(3..=4).contains(&parts.len()) {
        return Err(format!(
            "expected x,y,z or x,y,z,yaw, got {} values",
            parts.len()
        ));
    }
    let mut start = [0.0; 4];
    for (slot, (part, name)) in start
        .iter_mut()
        .zip(parts.iter().zip(["x", "y", "z", "yaw"]))
    {
        *slot = part
            .parse::<f64>()
            .ok()
            .filter(|value| value.is_finite())
            .ok_or_else(|| format!("{name} is {part:?}, not a finite number"))?;
    }
    Ok(start)
}

/// `spade plan --json`.
#[derive(Debug, Serialize)]
pub struct PlanJson {
    /// Which planner answered.
    pub planner: String,
    /// Route cost: the sum of its pose edges.
    pub cost: f64,
    /// The global route, target ids.
    pub targets: Vec<u64>,
    /// The full pose sequence, ids.
    pub poses: Vec<u64>,
    /// Edges of the graphs the planner was given to search.
    pub edges_exposed: u64,
    /// Nodes settled by the searches.
    pub nodes_settled: u64,
    /// Arcs relaxed by the searches.
    pub edges_relaxed: u64,
    /// Local graphs loaded.
    pub graphs_loaded: u64,
    /// Planning time, microseconds (the planner's own, without opening the store).
    pub micros: u64,
    /// Where the robot was localised: pose, level, target.
    pub start: [u64; 3],
    /// Alternative global routes (target ids) with their costs, best first.
    pub alternatives: Vec<AlternativeJson>,
    /// Per planning step, what it touched.
    pub steps: Vec<StepJson>,
}

/// One alternative global route.
#[derive(Debug, Serialize)]
pub struct AlternativeJson {
    /// Target ids.
    pub targets: Vec<u64>,
    /// Sum of its Target-Target costs.
    pub cost: f64,
}

/// One planning step.
#[derive(Debug, Serialize)]
pub struct StepJson {
    /// What the step did.
    pub step: String,
    /// Local graphs loaded.
    pub graphs_loaded: u64,
    /// Nodes settled.
    pub nodes_settled: u64,
    /// Arcs relaxed.
    pub edges_relaxed: u64,
    /// Edges exposed.
    pub edges_exposed: u64,
    /// Microseconds.
    pub micros: u64,
}

impl From<&Route> for PlanJson {
    fn from(route: &Route) -> PlanJson {
        let touched = route.touched();
        PlanJson {
            planner: route.planner.as_str().to_owned(),
            cost: route.cost_m,
            targets: route.targets.iter().map(|id| id.0).collect(),
            poses: route.pose_ids().iter().map(|id| id.0).collect(),
            edges_exposed: touched.edges_exposed,
            nodes_settled: touched.nodes_settled,
            edges_relaxed: touched.edges_relaxed,
            graphs_loaded: touched.graphs_loaded,
            micros: route.micros,
            start: [
                route.start.pose.0,
                route.start.level.0,
                route.start.target.0,
            ],
            alternatives: route
                .alternatives
                .iter()
                .map(|alternative| AlternativeJson {
                    targets: alternative.targets.iter().map(|id| id.0).collect(),
                    cost: alternative.cost_m,
                })
                .collect(),
            steps: route
                .steps
                .iter()
                .map(|step| StepJson {
                    step: step.step.to_string(),
                    graphs_loaded: step.touched.graphs_loaded,
                    nodes_settled: step.touched.nodes_settled,
                    edges_relaxed: step.touched.edges_relaxed,
                    edges_exposed: step.touched.edges_exposed,
                    micros: step.touched.micros,
                })
                .collect(),
        }
    }
}

/// Builds the planner over the store, plans once and prints the route.
///
/// # Errors
/// If the store cannot be read, or planning fails (the error says why: not localisable, goal
/// unknown or ambiguous with the closest names, no path).
pub fn run(
    store: &Store,
    start: [f64; 4],
    goal: &str,
    kind: PlannerKind,
    options: &PlanOptions,
    json: bool,
) -> Result<()> {
    let built = Instant::now();
    let mut planner = Planner::new(store, kind).context("cannot build the planner")?;
    let build_s = built.elapsed().as_secs_f64();
    let route = planner
        .plan(store, start, goal, options)
        .with_context(|| format!("cannot plan {goal:?}"))?;
    let view = PlanJson::from(&route);
    if json {
        println!("{}", serde_json::to_string_pretty(&view)?);
        return Ok(());
    }
    eprintln!("planner built in {build_s:.2} s");
    println!(
        "{} route, cost {:.2} m, through {} targets and {} poses",
        view.planner,
        view.cost,
        view.targets.len(),
        view.poses.len()
    );
    println!("targets  {:?}", view.targets);
    for (index, segment) in route.segments.iter().enumerate() {
        println!(
            "segment {index}: {} -> {}, {} poses, {:.2} m",
            segment.from_target,
            segment.to_target,
            segment.poses.len(),
            segment.cost_m()
        );
    }
    println!(
        "touched  {} graphs, {} edges exposed, {} nodes settled, {} edges relaxed, {} us",
        view.graphs_loaded, view.edges_exposed, view.nodes_settled, view.edges_relaxed, view.micros
    );
    for alternative in &view.alternatives {
        println!(
            "alternative {:?}, cost {:.2}",
            alternative.targets, alternative.cost
        );
    }
    Ok(())
}

/// The request of `spade plan --addr`.
pub fn request(
    start: [f64; 4],
    goal: &str,
    kind: PlannerKind,
    alternatives: usize,
    max_distance_m: f64,
) -> spade_client::v1::PlanRequest {
    use spade_client::v1;
    let planner = spade_proto::convert::planner_to_wire(kind);
    v1::PlanRequest {
        start: Some(crate::remote::robot_pose(start)),
        goal: goal.to_owned(),
        alternatives: u32::try_from(alternatives).unwrap_or(u32::MAX),
        max_distance_m,
        planner: planner.into(),
    }
}
