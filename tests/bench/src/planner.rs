//! The planner benchmark: spade vs. flat vs. flat-subsampled on cross-city queries, per city
//! size and number of extra (non-traversable) edges per traversable edge.
//!
//! Each city is generated in memory ([`MemoryScene`], which caches projected CSRs as the store
//! does); one row per (city, planner). Queries go from a pose of a target in the south-west
//! corner of the city to a target in the north-east corner (`GoTo <target>`), so every route
//! crosses the whole city. Each query runs once to warm caches, then `repetitions` times; the
//! time is the wall clock around `Planner::plan` (localisation, goal resolution and every
//! search included; index and flat-graph building excluded, they happen once per map revision).

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use spade_model::{Layer, Node};
use spade_planner::{MemoryScene, PlanOptions, Planner, PlannerKind, PoseIndex};
use spade_sim::{City, CityConfig};

use crate::SEED;
use crate::report::Sizes;
use crate::stats::{Sorted, median, us};

/// The K of every city size.
const EXTRA_EDGES: [u32; 3] = [0, 2, 8];

/// One row of the table.
#[derive(Debug, Serialize)]
pub struct PlannerRow {
    /// Targets in the city.
    pub targets: usize,
    /// Extra non-traversable edges per traversable edge.
    pub extra_edges: u32,
    /// Edges in the whole city, every relation.
    pub city_edges: usize,
    /// Which planner.
    pub planner: &'static str,
    /// Queries run.
    pub queries: usize,
    /// Median planning time over every query and repetition, microseconds.
    pub median_us: f64,
    /// 90th percentile of the same, microseconds.
    pub p90_us: f64,
    /// Median edges exposed to the planner per query.
    pub median_edges_exposed: u64,
    /// Median nodes settled per query.
    pub median_nodes_settled: u64,
    /// Median of route cost / flat optimum over the queries.
    pub median_cost_ratio: f64,
    /// Largest route cost / flat optimum over the queries.
    pub max_cost_ratio: f64,
    /// Seconds to build what the planner keeps per map revision (pose index; flat graph).
    pub build_s: f64,
}

/// Cross-city query endpoints: a start pose position and a target name.
pub struct Query {
    /// The robot's start: a pose's position, yaw 0.
    pub start: [f64; 4],
    /// `GoTo <target>`.
    pub goal: String,
}

/// `count` queries from the south-west to the north-east of the city.
///
/// # Errors
/// If the city has no targets or a start target no pose.
pub fn cross_city_queries(city: &City, count: usize) -> Result<Vec<Query>> {
    let mut targets: Vec<&Node> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Target)
        .collect();
    targets.sort_by(|a, b| {
        let key = |node: &Node| node.position[0] + node.position[1];
        key(a).total_cmp(&key(b)).then(a.id.cmp(&b.id))
    });
    let corner = (targets.len() / 20).max(1);
    let mut queries = Vec::new();
    for i in 0..count {
        let from = targets.get(i % corner).context("the city has no targets")?;
        let to = targets
            .get(targets.len() - 1 - (i * 7 + 3) % corner)
            .context("the city has no targets")?;
        // The first pose of the start target's subtree: nodes are generated target by target.
        let pose = city
            .nodes
            .iter()
            .skip(usize::try_from(from.id.0).unwrap_or(usize::MAX))
            .find(|node| node.layer() == Layer::Pose)
            .context("the start target has no pose")?;
        let [x, y, z] = pose.position;
        queries.push(Query {
            start: [x, y, z, 0.0],
            goal: format!("GoTo {}", to.name),
        });
    }
    Ok(queries)
}

/// Runs every planner on every city size and K of `sizes`.
///
/// # Errors
/// If a planner cannot be built or a query fails.
pub fn run(sizes: &Sizes) -> Result<Vec<PlannerRow>> {
    let mut rows = Vec::new();
    for &targets in &sizes.planner_targets {
        for extra_edges in EXTRA_EDGES {
            let config = CityConfig {
                targets,
                seed: SEED,
                extra_edges,
            };
            for row in bench_city(&config, sizes.planner_queries, sizes.planner_repetitions)? {
                eprintln!(
                    "plan {targets} targets K={extra_edges} {}: {:.0} us, {} edges exposed, cost x{:.3}",
                    row.planner, row.median_us, row.median_edges_exposed, row.median_cost_ratio
                );
                rows.push(row);
            }
        }
    }
    Ok(rows)
}

/// Runs every planner on one city.
///
/// # Errors
/// If a planner cannot be built or a query fails.
pub fn bench_city(
    config: &CityConfig,
    queries: usize,
    repetitions: usize,
) -> Result<Vec<PlannerRow>> {
    let city = City::generate(config);
    let city_edges = city.edges.len();
    let queries = cross_city_queries(&city, queries)?;
    let scene = MemoryScene::new(city.nodes, city.edges).context("generated city is invalid")?;
    let started = Instant::now();
    let index = std::sync::Arc::new(PoseIndex::build(&scene)?);
    let index_s = started.elapsed().as_secs_f64();
    let options = PlanOptions::default();

    let mut rows = Vec::new();
    let mut optimum: Vec<f64> = Vec::new();
    // flat first: its costs are the optimum the others are compared to.
    for kind in [
        PlannerKind::Flat,
        PlannerKind::FlatSubsampled,
        PlannerKind::Spade,
    ] {
        let started = Instant::now();
        let mut planner = Planner::with_index(&scene, index.clone(), kind)?;
        let build_s = index_s + started.elapsed().as_secs_f64();
        let mut times: Vec<Duration> = Vec::new();
        let mut exposed = Vec::new();
        let mut settled = Vec::new();
        let mut ratios = Vec::new();
        for (query_index, query) in queries.iter().enumerate() {
            let route = planner
                .plan(&scene, query.start, &query.goal, &options)
                .with_context(|| format!("{} failed on {:?}", kind.as_str(), query.goal))?;
            let touched = route.touched();
            exposed.push(touched.edges_exposed);
            settled.push(touched.nodes_settled);
            if kind == PlannerKind::Flat {
                optimum.push(route.cost_m);
            }
            let best = optimum.get(query_index).copied().unwrap_or(route.cost_m);
            ratios.push(route.cost_m / best.max(f64::MIN_POSITIVE));
            for _ in 0..repetitions {
                let started = Instant::now();
                let again = planner.plan(&scene, query.start, &query.goal, &options)?;
                times.push(started.elapsed());
                debug_assert_eq!(again.cost_m, route.cost_m);
            }
        }
        let times = Sorted::from_slice(&times);
        let ratios = Sorted::from_slice(&ratios);
        rows.push(PlannerRow {
            targets: config.targets,
            extra_edges: config.extra_edges,
            city_edges,
            planner: kind.as_str(),
            queries: queries.len(),
            median_us: us(times.median().unwrap_or_default()),
            p90_us: us(times.percentile(90).unwrap_or_default()),
            median_edges_exposed: median(&exposed).unwrap_or(0),
            median_nodes_settled: median(&settled).unwrap_or(0),
            median_cost_ratio: ratios.median().unwrap_or(f64::NAN),
            max_cost_ratio: ratios.max().unwrap_or(f64::NAN),
            build_s,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queries_cross_the_city_and_plan() {
        let config = CityConfig {
            targets: 30,
            seed: 3,
            extra_edges: 1,
        };
        let city = City::generate(&config);
        let queries = cross_city_queries(&city, 3).expect("queries");
        assert_eq!(queries.len(), 3);
        assert!(queries.iter().all(|query| query.goal.starts_with("GoTo ")));
        let rows = bench_city(&config, 2, 1).expect("bench");
        assert_eq!(rows.len(), 3);
        for row in &rows {
            assert!(row.median_cost_ratio >= 1.0 - 1e-9, "{row:?}");
            assert!(row.median_edges_exposed > 0);
        }
        let flat = &rows[0];
        let subsampled = &rows[1];
        assert_eq!(flat.median_cost_ratio, 1.0);
        assert!((subsampled.median_cost_ratio - 1.0).abs() < 1e-9);
        assert!(flat.median_edges_exposed > subsampled.median_edges_exposed);
    }
}
