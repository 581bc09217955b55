//! The planner benchmark: the exact planner (spade) vs. the paper's walk (paper) vs. flat vs.
//! flat-subsampled on cross-city queries, on regular (grid) and irregular cities, per city size
//! and number of extra (non-traversable) edges per traversable edge; and what customising the
//! exact planner's overlay costs (every cell, and after one status write).
//!
//! Each city is generated in memory ([`MemoryScene`], which caches projected CSRs as the store
//! does); one row per (city, planner). Queries go from a pose of a target in the south-west
//! corner of the city to a target in the north-east corner (`GoTo <target>`), so every route
//! crosses the whole city; those flat-subsampled answers are kept (an irregular city has
//! targets without poses and pieces no route joins), its costs are the optimum. Each query runs
//! once to warm caches, then `repetitions` times; the time is the wall clock around
//! `Planner::plan` (localisation, goal resolution and every search included; building the index,
//! the overlay and the flat graphs excluded: they happen once per map, and are timed apart).

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use spade_model::{EdgeId, Layer, Node, Relation, TraversalStatus};
use spade_planner::{MemoryScene, Overlay, PlanOptions, Planner, PlannerKind, PoseIndex};
use spade_sim::{City, CityConfig, IrregularConfig};

use crate::SEED;
use crate::report::Sizes;
use crate::stats::{Sorted, median, us};

/// The K of every city size.
const EXTRA_EDGES: [u32; 3] = [0, 2, 8];

/// One row of the table.
#[derive(Debug, Serialize)]
pub struct PlannerRow {
    /// Regular or irregular.
    pub city: &'static str,
    /// Targets in the city.
    pub targets: usize,
    /// Extra non-traversable edges per traversable edge.
    pub extra_edges: u32,
    /// Edges in the whole city, every relation.
    pub city_edges: usize,
    /// Which planner.
    pub planner: &'static str,
    /// Queries run (those flat-subsampled answers).
    pub queries: usize,
    /// Queries the planner answered (the paper walk may give up where a route exists).
    pub answered: usize,
    /// Median planning time over every query and repetition, microseconds.
    pub median_us: f64,
    /// 90th percentile of the same, microseconds.
    pub p90_us: f64,
    /// Median edges exposed to the planner per query.
    pub median_edges_exposed: u64,
    /// Median nodes settled per query.
    pub median_nodes_settled: u64,
    /// Median of route cost / optimum over the queries answered.
    pub median_cost_ratio: f64,
    /// Largest route cost / optimum over the queries answered.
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

/// Up to `count` queries from the south-west to the north-east of the city (a start target
/// without a pose gives none).
///
/// # Errors
/// If the city has no targets.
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
    // A pose of each target: the first one of its Level-0 (the level named `level-0`), else
    // its first pose, by id.
    let mut first_pose: std::collections::HashMap<spade_model::NodeId, (bool, &Node)> =
        std::collections::HashMap::new();
    let by_id: std::collections::HashMap<spade_model::NodeId, &Node> =
        city.nodes.iter().map(|node| (node.id, node)).collect();
    for node in city.nodes.iter().filter(|node| node.layer() == Layer::Pose) {
        let Some(level) = node.parent.and_then(|level| by_id.get(&level)) else {
            continue;
        };
        let Some(target) = level.parent else { continue };
        let ground = level.name == "level-0";
        let better = first_pose.get(&target).is_none_or(|(known_ground, known)| {
            (ground && !known_ground) || (ground == *known_ground && node.id < known.id)
        });
        if better {
            first_pose.insert(target, (ground, node));
        }
    }
    let mut queries = Vec::new();
    for i in 0..count {
        let from = targets.get(i % corner).context("the city has no targets")?;
        let to = targets
            .get(targets.len() - 1 - (i * 7 + 3) % corner)
            .context("the city has no targets")?;
        let Some((_, pose)) = first_pose.get(&from.id) else {
            continue;
        };
        let [x, y, z] = pose.position;
        queries.push(Query {
            start: [x, y, z, 0.0],
            goal: format!("GoTo {}", to.name),
        });
    }
    Ok(queries)
}

/// Which generator a city comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CityKind {
    /// The street grid ([`City::generate`]).
    Regular,
    /// The random geometric streets ([`City::irregular`]): Level-0s in pieces, dead ends.
    Irregular,
}

impl CityKind {
    /// Both kinds.
    pub const ALL: [CityKind; 2] = [CityKind::Regular, CityKind::Irregular];

    /// Its name in the JSON and tables.
    pub fn as_str(self) -> &'static str {
        match self {
            CityKind::Regular => "regular",
            CityKind::Irregular => "irregular",
        }
    }

    fn city(self, targets: usize, extra_edges: u32) -> City {
        self.city_of_seed(targets, SEED, extra_edges)
    }

    /// The city of this kind of `targets`, `seed` and K.
    pub fn city_of_seed(self, targets: usize, seed: u64, extra_edges: u32) -> City {
        match self {
            CityKind::Regular => City::generate(&CityConfig {
                targets,
                seed,
                extra_edges,
            }),
            CityKind::Irregular => City::irregular(&IrregularConfig {
                targets,
                seed,
                extra_edges,
            }),
        }
    }
}

/// The K of every city: every K of [`EXTRA_EDGES`] for the grid, the largest for irregular
/// cities (which are measured for their shape, not their other domains).
fn extra_edges_of(kind: CityKind) -> &'static [u32] {
    match kind {
        CityKind::Regular => &EXTRA_EDGES,
        CityKind::Irregular => &EXTRA_EDGES[2..],
    }
}

/// Runs every planner on every city kind, size and K of `sizes`, and the exact planner's
/// customisation on each city.
///
/// # Errors
/// If a planner cannot be built or an exact planner's query fails.
pub fn run(sizes: &Sizes) -> Result<(Vec<PlannerRow>, Vec<CustomiseRow>)> {
    let mut rows = Vec::new();
    let mut customise = Vec::new();
    for kind in CityKind::ALL {
        for &targets in &sizes.planner_targets {
            for &extra_edges in extra_edges_of(kind) {
                let city = kind.city(targets, extra_edges);
                let (planned, customised) =
                    bench_city(kind, city, sizes.planner_queries, sizes.planner_repetitions)?;
                for row in planned {
                    eprintln!(
                        "plan {} {targets} targets K={extra_edges} {}: {:.0} us, {}/{} answered, \
                         cost x{:.3}",
                        kind.as_str(),
                        row.planner,
                        row.median_us,
                        row.answered,
                        row.queries,
                        row.median_cost_ratio
                    );
                    rows.push(row);
                }
                eprintln!(
                    "customise {} {targets} targets: every cell {:.2} s, a status write p50 {:.0} us",
                    kind.as_str(),
                    customised.build_s,
                    customised.status_write_p50_us
                );
                customise.push(customised);
            }
        }
    }
    Ok((rows, customise))
}

/// What customising the exact planner's overlay of one city costs.
#[derive(Debug, Serialize)]
pub struct CustomiseRow {
    /// Regular or irregular.
    pub city: &'static str,
    /// Targets in the city.
    pub targets: usize,
    /// Extra non-traversable edges per traversable edge.
    pub extra_edges: u32,
    /// Overlay nodes (boundary poses) and crossing arcs.
    pub overlay_nodes: usize,
    /// Crossing arcs of the overlay.
    pub overlay_arcs: usize,
    /// Seconds to customise every cell (and the landmarks) from scratch.
    pub build_s: f64,
    /// Status writes timed.
    pub status_writes: usize,
    /// Median time to bring the overlay up to date after one status write of a pose edge, µs.
    pub status_write_p50_us: f64,
    /// 90th percentile of the same, µs.
    pub status_write_p90_us: f64,
    /// Median cells customised again per status write.
    pub status_write_cells: u64,
}

/// Runs every planner on one city, and the exact planner's customisation.
///
/// # Errors
/// If a planner cannot be built or the exact planner fails where flat answers.
pub fn bench_city(
    kind: CityKind,
    city: City,
    queries: usize,
    repetitions: usize,
) -> Result<(Vec<PlannerRow>, CustomiseRow)> {
    let targets = city.config.targets;
    let extra_edges = city.config.extra_edges;
    let city_edges = city.edges.len();
    let candidates = cross_city_queries(&city, queries * 4)?;
    let status_edges = pose_edges(&city);
    let mut scene =
        MemoryScene::new(city.nodes, city.edges).context("generated city is invalid")?;
    let started = Instant::now();
    let index = std::sync::Arc::new(PoseIndex::build(&scene)?);
    let index_s = started.elapsed().as_secs_f64();
    let options = PlanOptions::default();

    // The optimum first (flat-subsampled): the queries kept are those it answers.
    let mut optimum_planner =
        Planner::with_index(&scene, index.clone(), PlannerKind::FlatSubsampled)?;
    let mut kept = Vec::new();
    let mut optimum = Vec::new();
    for query in candidates {
        if kept.len() == queries {
            break;
        }
        if let Ok(route) = optimum_planner.plan(&scene, query.start, &query.goal, &options) {
            optimum.push(route.cost_m);
            kept.push(query);
        }
    }
    let mut rows = Vec::new();
    let mut spade_overlay = None;
    for planner_kind in [
        PlannerKind::Flat,
        PlannerKind::FlatSubsampled,
        PlannerKind::Spade,
        PlannerKind::Paper,
    ] {
        let started = Instant::now();
        let mut planner = Planner::with_index(&scene, index.clone(), planner_kind)?;
        let build_s = index_s + started.elapsed().as_secs_f64();
        let mut run = KindRun::default();
        for (query, best) in kept.iter().zip(&optimum) {
            run.query(&mut planner, &scene, query, *best, repetitions, &options)?;
        }
        if planner_kind == PlannerKind::Spade {
            spade_overlay = planner.overlay().cloned();
        }
        rows.push(run.row(
            targets,
            extra_edges,
            city_edges,
            kind,
            planner_kind.as_str(),
            kept.len(),
            build_s,
        ));
    }
    // The same exact plans, each by a new planner over the same index and overlay: what a
    // server's idle planners (their search state kept between plans) save.
    let mut fresh_run = KindRun::default();
    for (query, best) in kept.iter().zip(&optimum) {
        for _ in 0..repetitions.max(1) {
            let started = Instant::now();
            let mut fresh = Planner::with_parts(
                &scene,
                index.clone(),
                spade_overlay.clone(),
                PlannerKind::Spade,
            )?;
            let route = fresh.plan(&scene, query.start, &query.goal, &options)?;
            fresh_run.times.push(started.elapsed());
            fresh_run
                .ratios
                .push(route.cost_m / best.max(f64::MIN_POSITIVE));
        }
        fresh_run.answered += 1;
    }
    rows.push(fresh_run.row(
        targets,
        extra_edges,
        city_edges,
        kind,
        "spade, a new planner per plan",
        kept.len(),
        0.0,
    ));
    let customised = customise(&mut scene, kind, targets, extra_edges, &status_edges)?;
    Ok((rows, customised))
}

/// What one planner kind did over the queries of one city.
#[derive(Default)]
struct KindRun {
    times: Vec<Duration>,
    exposed: Vec<u64>,
    settled: Vec<u64>,
    ratios: Vec<f64>,
    answered: usize,
}

impl KindRun {
    /// Plans `query` once (its figures), then `repetitions` times (its timings); a failure of
    /// the exact or a flat planner where flat-subsampled answered is an error, the paper walk's
    /// is counted.
    fn query(
        &mut self,
        planner: &mut Planner,
        scene: &MemoryScene,
        query: &Query,
        optimum: f64,
        repetitions: usize,
        options: &PlanOptions,
    ) -> Result<()> {
        let kind = planner.kind();
        let route = match planner.plan(scene, query.start, &query.goal, options) {
            Ok(route) => route,
            Err(error) if kind == PlannerKind::Paper => {
                let _ = error;
                for _ in 0..repetitions {
                    let started = Instant::now();
                    let _ = planner.plan(scene, query.start, &query.goal, options);
                    self.times.push(started.elapsed());
                }
                return Ok(());
            }
            Err(error) => {
                return Err(error).with_context(|| format!("{kind} failed on {:?}", query.goal));
            }
        };
        self.answered += 1;
        let touched = route.touched();
        self.exposed.push(touched.edges_exposed);
        self.settled.push(touched.nodes_settled);
        self.ratios
            .push(route.cost_m / optimum.max(f64::MIN_POSITIVE));
        for _ in 0..repetitions {
            // Each repetition searches: the exact planner would answer a plan from a pose of
            // its last route to the same goal with the rest of that route.
            planner.forget_last_route();
            let started = Instant::now();
            let again = planner.plan(scene, query.start, &query.goal, options)?;
            self.times.push(started.elapsed());
            debug_assert_eq!(again.cost_m, route.cost_m);
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn row(
        self,
        targets: usize,
        extra_edges: u32,
        city_edges: usize,
        city: CityKind,
        planner: &'static str,
        queries: usize,
        build_s: f64,
    ) -> PlannerRow {
        let times = Sorted::from_slice(&self.times);
        let ratios = Sorted::from_slice(&self.ratios);
        PlannerRow {
            city: city.as_str(),
            targets,
            extra_edges,
            city_edges,
            planner,
            queries,
            answered: self.answered,
            median_us: us(times.median().unwrap_or_default()),
            p90_us: us(times.percentile(90).unwrap_or_default()),
            median_edges_exposed: median(&self.exposed).unwrap_or(0),
            median_nodes_settled: median(&self.settled).unwrap_or(0),
            median_cost_ratio: ratios.median().unwrap_or(f64::NAN),
            max_cost_ratio: ratios.max().unwrap_or(f64::NAN),
            build_s,
        }
    }
}

/// Every traversable edge between two poses of one level, by id (what status writes block).
fn pose_edges(city: &City) -> Vec<EdgeId> {
    let node = |id: spade_model::NodeId| {
        city.nodes
            .get(usize::try_from(id.0).unwrap_or(0).wrapping_sub(1))
    };
    city.edges
        .iter()
        .filter(|edge| matches!(edge.relation, Relation::Traversable { .. }))
        .filter(|edge| {
            let (Some(a), Some(b)) = (node(edge.src), node(edge.dst)) else {
                return false;
            };
            a.layer() == Layer::Pose && a.parent == b.parent
        })
        .map(|edge| edge.id)
        .collect()
}

/// How many status writes the customisation is timed over.
const STATUS_WRITES: usize = 101;

/// The exact planner's customisation: every cell from scratch, then, over a series of status
/// writes of pose edges spread over the city, bringing the overlay up to date after each.
fn customise(
    scene: &mut MemoryScene,
    city: CityKind,
    targets: usize,
    extra_edges: u32,
    pose_edges: &[EdgeId],
) -> Result<CustomiseRow> {
    let started = Instant::now();
    let (mut overlay, _) = Overlay::build(scene)?;
    let build_s = started.elapsed().as_secs_f64();
    let (overlay_nodes, overlay_arcs) = (overlay.nodes().node_count(), overlay.nodes().arc_count());
    let mut times = Vec::new();
    let mut cells = Vec::new();
    let step = (pose_edges.len() / STATUS_WRITES).max(1);
    for edge in pose_edges.iter().step_by(step).take(STATUS_WRITES) {
        scene.set_status(*edge, TraversalStatus::Blocked)?;
        let started = Instant::now();
        let (updated, customised) = overlay.updated(scene)?;
        times.push(started.elapsed());
        cells.push(customised.cells as u64);
        overlay = updated;
    }
    let status_writes = times.len();
    let times = Sorted::from_slice(&times);
    Ok(CustomiseRow {
        city: city.as_str(),
        targets,
        extra_edges,
        overlay_nodes,
        overlay_arcs,
        build_s,
        status_writes,
        status_write_p50_us: us(times.median().unwrap_or_default()),
        status_write_p90_us: us(times.percentile(90).unwrap_or_default()),
        status_write_cells: median(&cells).unwrap_or(0),
    })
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
        let (rows, customised) = bench_city(CityKind::Regular, city, 2, 1).expect("bench");
        assert_eq!(rows.len(), 5);
        for row in &rows {
            assert!(row.median_cost_ratio >= 1.0 - 1e-9, "{row:?}");
        }
        for row in &rows[..4] {
            assert!(row.median_edges_exposed > 0, "{row:?}");
        }
        let [flat, subsampled, spade, _paper, _fresh] = &rows[..] else {
            panic!("{rows:?}")
        };
        assert!((flat.median_cost_ratio - 1.0).abs() < 1e-9);
        assert!((subsampled.median_cost_ratio - 1.0).abs() < 1e-9);
        assert!(
            (spade.median_cost_ratio - 1.0).abs() < 1e-9,
            "spade is exact"
        );
        assert_eq!(spade.answered, spade.queries);
        assert!(flat.median_edges_exposed > subsampled.median_edges_exposed);
        assert!(customised.status_writes > 0);
        assert!(customised.status_write_cells >= 1);

        let irregular = CityKind::Irregular.city(60, 1);
        let (rows, _) = bench_city(CityKind::Irregular, irregular, 3, 1).expect("bench");
        let spade = rows
            .iter()
            .find(|row| row.planner == "spade")
            .expect("spade");
        assert_eq!(spade.answered, spade.queries);
        assert!((spade.max_cost_ratio - 1.0).abs() < 1e-9, "{spade:?}");
    }
}
