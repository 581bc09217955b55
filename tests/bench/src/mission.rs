//! The paper's mission figures (its Fig. "SPADE metrics" and the time-complexity figure): a
//! long simulated urban inspection mission, every target of the city inspected in a seeded
//! random order, with obstructions; per time step (one `GoTo <next target>` query) the graph
//! size each planner processed and its path computation time.
//!
//! Planners, on the same query from the same start each step: `spade` (hierarchical, over
//! the domain-subsampled local graphs), `flat-subsampled` (one Dijkstra over the traversable
//! pose graph) and `flat` (one Dijkstra over the original multi-domain pose graph, other
//! relations skipped on the fly). The paper's "original graph" curve was spade's own
//! hierarchy over unprojected layers; here local graphs are always projections, so the
//! original multi-domain graph is planned flat.
//!
//! Obstructions: every `block_every` steps, before the step is timed, spade plans it once and
//! the middle pose edge of that route is marked Blocked through [`SceneWrite`] (an obstruction
//! found ahead of the robot); then all three plan (each once to warm up, then 5 times timed,
//! median; before each of spade's timed plans an untimed plan to the robot's own pose, so that
//! the timed one searches as a new step's query does instead of reusing the route it just
//! found). The flat planners rebuild their graph after
//! each write (timed apart, `rebuild_ms`, not in the path computation time). The robot then
//! moves to the end of spade's route.
//!
//! The model: per plan, `x = (E + V) log2 V` with `E` the arcs the searches relaxed and `V`
//! the nodes they settled (what the priority-queue Dijkstra processed), and measured time
//! `t ≈ c x`; `c` by least squares through the origin, per planner and pooled; R² about the
//! mean.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::Serialize;
use spade_model::read::SceneWrite;
use spade_model::{Layer, Node, TraversalStatus};
use spade_planner::{MemoryScene, PlanOptions, Planner, PlannerKind, PoseIndex, Route};
use spade_sim::{City, CityConfig};

use crate::stats::{Sorted, median, ms};

/// Timed plans per planner and step, after one warm-up.
const REPETITIONS: usize = 5;

/// The planners of the mission, in table order.
pub const MISSION_PLANNERS: [PlannerKind; 3] = [
    PlannerKind::Spade,
    PlannerKind::FlatSubsampled,
    PlannerKind::Flat,
];

/// One planner's figures at one time step.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StepFigures {
    /// Path computation time (wall clock around `Planner::plan`), median of 5 after a
    /// warm-up, microseconds.
    pub micros: f64,
    /// Edges of the graphs the plan loaded (graph size processed).
    pub edges_exposed: u64,
    /// Arcs relaxed.
    pub edges_relaxed: u64,
    /// Nodes settled.
    pub nodes_settled: u64,
    /// Route cost, metres.
    pub cost_m: f64,
}

/// One time step.
#[derive(Clone, Debug, Serialize)]
pub struct MissionStep {
    /// Step index, from 0.
    pub step: usize,
    /// Edges Blocked so far (this step's included).
    pub blocked: usize,
    /// Per planner, in [`MISSION_PLANNERS`] order; `None` where it found no route.
    pub planners: Vec<Option<StepFigures>>,
}

/// The fit of `t = c (E + V) log2 V`.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ModelFit {
    /// Nanoseconds per unit of `(E + V) log2 V`.
    pub c_ns: f64,
    /// Coefficient of determination of the fit, about the mean of `t`.
    pub r2: f64,
    /// Median of |residual| / t.
    pub median_relative_residual: f64,
    /// Points fitted.
    pub points: usize,
}

/// One planner over the whole mission.
#[derive(Clone, Debug, Serialize)]
pub struct MissionSummary {
    /// Which planner.
    pub planner: &'static str,
    /// Steps it answered.
    pub answered: usize,
    /// Median path computation time, microseconds.
    pub median_us: f64,
    /// 90th percentile, microseconds.
    pub p90_us: f64,
    /// Sum over the mission, seconds.
    pub total_s: f64,
    /// Median edges exposed per step.
    pub median_edges_exposed: u64,
    /// Median arcs relaxed per step.
    pub median_edges_relaxed: u64,
    /// Median route cost / flat-subsampled's (the optimum) on the same step.
    pub median_cost_ratio: f64,
    /// The model fit of its steps.
    pub model: ModelFit,
}

/// The mission benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct MissionReport {
    /// Targets in the city (all inspected).
    pub targets: usize,
    /// Extra edges per traversable edge.
    pub extra_edges: u32,
    /// Edges in the city, every relation.
    pub city_edges: usize,
    /// Steps (queries).
    pub steps_run: usize,
    /// Edges Blocked by the end.
    pub blocked: usize,
    /// A pose edge was Blocked every this many steps.
    pub block_every: usize,
    /// Median seconds a flat planner took to rebuild its graph after a write (`flat`).
    pub flat_rebuild_median_ms: f64,
    /// Per planner.
    pub summaries: Vec<MissionSummary>,
    /// The model fitted to every planner's steps together.
    pub pooled_model: ModelFit,
    /// Every step (written to the raw folder, not the summary).
    #[serde(skip)]
    pub steps: Vec<MissionStep>,
}

fn figures(route: &Route, micros: f64) -> StepFigures {
    let touched = route.touched();
    StepFigures {
        micros,
        edges_exposed: touched.edges_exposed,
        edges_relaxed: touched.edges_relaxed,
        nodes_settled: touched.nodes_settled,
        cost_m: route.cost_m,
    }
}

/// `(E + V) log2 V` of one plan.
pub fn model_units(figures: &StepFigures) -> f64 {
    let v = (figures.nodes_settled as f64).max(2.0);
    (figures.edges_relaxed as f64 + v) * v.log2()
}

/// Least squares of `t = c x` through the origin.
pub fn fit(points: &[(f64, f64)]) -> ModelFit {
    let sxx: f64 = points.iter().map(|(x, _)| x * x).sum();
    let sxt: f64 = points.iter().map(|(x, t)| x * t).sum();
    let c = if sxx > 0.0 { sxt / sxx } else { 0.0 };
    let mean = points.iter().map(|(_, t)| t).sum::<f64>() / (points.len().max(1) as f64);
    let ss_res: f64 = points.iter().map(|(x, t)| (t - c * x).powi(2)).sum();
    let ss_tot: f64 = points.iter().map(|(_, t)| (t - mean).powi(2)).sum();
    let relative: Vec<f64> = points
        .iter()
        .map(|(x, t)| (t - c * x).abs() / t.max(f64::MIN_POSITIVE))
        .collect();
    ModelFit {
        c_ns: c * 1e3, // t in microseconds
        r2: if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            f64::NAN
        },
        median_relative_residual: median(&relative).unwrap_or(f64::NAN),
        points: points.len(),
    }
}

/// Runs the mission.
///
/// # Errors
/// If a planner cannot be built or a status write fails; a step a planner cannot answer is
/// recorded as unanswered, not an error.
pub fn bench_mission(config: &CityConfig, block_every: usize) -> Result<MissionReport> {
    let city = City::generate(config);
    let city_edges = city.edges.len();
    let mut order: Vec<String> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Target)
        .map(|node| node.name.clone())
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    order.shuffle(&mut rng);
    let first_pose: &Node = city
        .nodes
        .iter()
        .find(|node| node.layer() == Layer::Pose)
        .context("the city has no pose")?;
    let [x, y, z] = first_pose.position;
    let mut start = [x, y, z, 0.0];
    let mut scene =
        MemoryScene::new(city.nodes, city.edges).context("generated city is invalid")?;
    let index = Arc::new(PoseIndex::build(&scene)?);
    let options = PlanOptions::default();
    let mut planners = MISSION_PLANNERS
        .iter()
        .map(|kind| Planner::with_index(&scene, index.clone(), *kind))
        .collect::<spade_planner::Result<Vec<_>>>()?;
    let mut steps = Vec::with_capacity(order.len());
    let mut blocked = 0;
    let mut rebuilds = Vec::new();
    for (step, name) in order.iter().enumerate() {
        let goal = format!("GoTo {name}");
        if block_every > 0
            && step % block_every == block_every - 1
            && let Some(spade) = planners.first_mut()
            && let Ok(route) = spade.plan(&scene, start, &goal, &options)
        {
            let edges: Vec<_> = route
                .poses()
                .iter()
                .filter_map(|pose| pose.via_edge)
                .collect();
            if let Some(edge) = edges.get(edges.len() / 2) {
                scene
                    .set_edge_status(*edge, TraversalStatus::Blocked, "bench obstruction")
                    .context("blocking an edge")?;
                blocked += 1;
                for planner in planners.iter_mut().skip(1) {
                    let started = Instant::now();
                    *planner = Planner::with_index(&scene, index.clone(), planner.kind())?;
                    if planner.kind() == PlannerKind::Flat {
                        rebuilds.push(started.elapsed());
                    }
                }
            }
        }
        let mut row = Vec::with_capacity(planners.len());
        let mut next_start = None;
        // Spade answers the same query again from the route it just found; a plan to the
        // robot's own pose in between replaces that route.
        let elsewhere = index
            .localize(start, options.max_distance_m)
            .map(|at| format!("GoTo #{}", at.pose))?;
        for planner in &mut planners {
            // Warm-up (also the figures), then the median of `REPETITIONS` timed plans: one
            // sample per step would be at the mercy of the shared machine's scheduler.
            let result = planner.plan(&scene, start, &goal, &options);
            let mut samples = Vec::with_capacity(REPETITIONS);
            if result.is_ok() {
                for _ in 0..REPETITIONS {
                    if planner.kind() == PlannerKind::Spade {
                        let replaced = planner.plan(&scene, start, &elsewhere, &options);
                        std::hint::black_box(replaced.is_ok());
                    }
                    let started = Instant::now();
                    let again = planner.plan(&scene, start, &goal, &options);
                    samples.push(started.elapsed().as_secs_f64() * 1e6);
                    std::hint::black_box(again.is_ok());
                }
            }
            let micros = median(&samples).unwrap_or(f64::NAN);
            match result {
                Ok(route) => {
                    if planner.kind() == PlannerKind::Spade {
                        next_start = route
                            .terminal
                            .pose
                            .and_then(|pose| index.pose(pose))
                            .map(|pose| pose.position);
                    }
                    row.push(Some(figures(&route, micros)));
                }
                Err(_) => row.push(None),
            }
        }
        if let Some([x, y, z]) = next_start {
            start = [x, y, z, 0.0];
        }
        steps.push(MissionStep {
            step,
            blocked,
            planners: row,
        });
    }

    let (summaries, pooled) = summarise(&steps);
    Ok(MissionReport {
        targets: config.targets,
        extra_edges: config.extra_edges,
        city_edges,
        steps_run: steps.len(),
        blocked,
        block_every,
        flat_rebuild_median_ms: ms(median(&rebuilds).unwrap_or_default()),
        summaries,
        pooled_model: fit(&pooled),
        steps,
    })
}

/// One summary per planner of [`MISSION_PLANNERS`], and every planner's `(model units,
/// microseconds)` points together.
fn summarise(steps: &[MissionStep]) -> (Vec<MissionSummary>, Vec<(f64, f64)>) {
    let mut summaries = Vec::new();
    let mut pooled = Vec::new();
    for (slot, kind) in MISSION_PLANNERS.iter().enumerate() {
        let answered: Vec<(StepFigures, Option<StepFigures>)> = steps
            .iter()
            .filter_map(|step| {
                let mine = step.planners.get(slot).copied().flatten()?;
                let optimum = step.planners.get(1).copied().flatten();
                Some((mine, optimum))
            })
            .collect();
        let times: Sorted<f64> = answered.iter().map(|(f, _)| f.micros).collect();
        let exposed: Vec<u64> = answered.iter().map(|(f, _)| f.edges_exposed).collect();
        let relaxed: Vec<u64> = answered.iter().map(|(f, _)| f.edges_relaxed).collect();
        let ratios: Vec<f64> = answered
            .iter()
            .filter_map(|(f, optimum)| {
                optimum.map(|optimum| f.cost_m / optimum.cost_m.max(f64::MIN_POSITIVE))
            })
            .collect();
        let points: Vec<(f64, f64)> = answered
            .iter()
            .map(|(f, _)| (model_units(f), f.micros))
            .collect();
        pooled.extend_from_slice(&points);
        summaries.push(MissionSummary {
            planner: kind.as_str(),
            answered: answered.len(),
            median_us: times.median().unwrap_or(f64::NAN),
            p90_us: times.percentile(90).unwrap_or(f64::NAN),
            total_s: times.as_slice().iter().sum::<f64>() / 1e6,
            median_edges_exposed: median(&exposed).unwrap_or(0),
            median_edges_relaxed: median(&relaxed).unwrap_or(0),
            median_cost_ratio: median(&ratios).unwrap_or(f64::NAN),
            model: fit(&points),
        });
    }
    (summaries, pooled)
}

/// The steps as CSV: one line per step, per planner its time, edges exposed, relaxed, settled.
pub fn steps_csv(report: &MissionReport) -> String {
    let mut csv = String::from("step,blocked");
    for kind in MISSION_PLANNERS {
        let name = kind.as_str();
        csv.push_str(&format!(
            ",{name}_us,{name}_edges_exposed,{name}_edges_relaxed,{name}_nodes_settled,{name}_cost_m"
        ));
    }
    csv.push('\n');
    for step in &report.steps {
        csv.push_str(&format!("{},{}", step.step, step.blocked));
        for figures in &step.planners {
            match figures {
                Some(f) => csv.push_str(&format!(
                    ",{:.1},{},{},{},{:.3}",
                    f.micros, f.edges_exposed, f.edges_relaxed, f.nodes_settled, f.cost_m
                )),
                None => csv.push_str(",,,,,"),
            }
        }
        csv.push('\n');
    }
    csv
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_mission_visits_every_target_and_fits_the_model() {
        let config = CityConfig {
            targets: 16,
            seed: 7,
            extra_edges: 2,
        };
        let report = bench_mission(&config, 4).expect("mission");
        assert_eq!(report.steps_run, 16);
        assert!(report.blocked >= 3, "{report:?}");
        assert_eq!(report.summaries.len(), 3);
        for summary in &report.summaries {
            assert!(summary.answered >= 12, "{summary:?}");
            assert!(summary.model.c_ns > 0.0);
        }
        let csv = steps_csv(&report);
        assert_eq!(csv.lines().count(), 17);
    }

    #[test]
    fn the_fit_recovers_a_known_constant() {
        let points: Vec<(f64, f64)> = (1..20).map(|x| (x as f64, 3.0 * x as f64)).collect();
        let fit = fit(&points);
        assert!((fit.c_ns - 3000.0).abs() < 1e-6);
        assert!((fit.r2 - 1.0).abs() < 1e-12);
    }
}
