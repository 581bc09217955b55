//! `spade bench`: the storage benchmarks, printed as one JSON document.
//!
//! * **ingest**: durable ingest rate of generated cities (records/s, every batch flushed),
//!   by city size, and by batch size on one city (what grouping writes buys).
//! * **open_and_project**: a fresh open of the largest store, then the global path-finding
//!   projection; first open and median of reopens.
//! * **projection_vs_filter**: one local graph (a Level-0 pose graph) and the global graph,
//!   projected through the (scope, relation) index vs. read whole and filtered, per number of
//!   extra edges: entries read and median time of each, and their ratio.
//!
//! * **planner** ([`planner`]): spade vs. flat vs. flat-subsampled on cross-city queries, per
//!   city size and extra edges; and on the largest store, spade's first plan after open (cold:
//!   local graphs read from disk) and warm.
//!
//! Timings are medians over repetitions in one process; ratios compare figures from the same
//! run. Only `--release` builds give meaningful numbers.

mod grpc;
mod planner;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use spade_model::{Layer, NodeId, Scope, TaskMode};
use spade_planner::{PlanOptions, Planner, PlannerKind};
use spade_sim::{City, CityConfig};
use spade_storage::Store;

use crate::ingest::{DEFAULT_BATCH_RECORDS, load_city};

const SEED: u64 = 42;

/// Benchmark sizes.
struct Plan {
    ingest_targets: Vec<usize>,
    ingest_extra_edges: u32,
    batch_sizes: Vec<usize>,
    batch_sweep_targets: usize,
    projection_targets: usize,
    projection_extra_edges: Vec<u32>,
    repetitions: usize,
    reopens: usize,
    planner_targets: Vec<usize>,
    planner_queries: usize,
    planner_repetitions: usize,
}

impl Plan {
    fn new(quick: bool) -> Plan {
        if quick {
            Plan {
                ingest_targets: vec![100, 1_000],
                ingest_extra_edges: 2,
                batch_sizes: vec![100, 1_000, 10_000],
                batch_sweep_targets: 100,
                projection_targets: 100,
                projection_extra_edges: vec![0, 2, 8],
                repetitions: 21,
                reopens: 3,
                planner_targets: vec![100, 1_000],
                planner_queries: 5,
                planner_repetitions: 3,
            }
        } else {
            Plan {
                ingest_targets: vec![100, 1_000, 10_000],
                ingest_extra_edges: 2,
                batch_sizes: vec![100, 1_000, 10_000],
                batch_sweep_targets: 1_000,
                projection_targets: 1_000,
                projection_extra_edges: vec![0, 2, 8],
                repetitions: 101,
                reopens: 5,
                planner_targets: vec![100, 1_000, 10_000],
                planner_queries: 15,
                planner_repetitions: 5,
            }
        }
    }
}

#[derive(Debug, Serialize)]
struct IngestRow {
    targets: usize,
    extra_edges: u32,
    batch_records: usize,
    records: usize,
    batches: usize,
    seconds: f64,
    records_per_s: f64,
    disk_bytes: u64,
}

#[derive(Debug, Serialize)]
struct OpenRow {
    targets: usize,
    records: usize,
    first_open_ms: f64,
    first_project_global_ms: f64,
    median_open_ms: f64,
    median_project_global_ms: f64,
    global_edges: usize,
    planner_build_s: f64,
    cold_plan_us: f64,
    warm_plan_median_us: f64,
    plan_edges_exposed: u64,
}

#[derive(Debug, Serialize)]
struct ProjectionRow {
    targets: usize,
    extra_edges: u32,
    scope: String,
    edges_projected: usize,
    index_entries_read: u64,
    filter_entries_read: u64,
    index_median_us: f64,
    filter_median_us: f64,
    filter_over_index_time: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    quick: bool,
    seed: u64,
    ingest: Vec<IngestRow>,
    open_and_project: Vec<OpenRow>,
    projection_vs_filter: Vec<ProjectionRow>,
    planner: Vec<planner::PlannerRow>,
}

/// Which benchmarks `spade bench` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// Ingest, open, projections.
    Storage,
    /// Planners on generated cities.
    Planner,
    /// Both.
    All,
    /// `Plan` over gRPC on loopback vs. in-process ([`grpc`]); only run when asked for.
    Grpc,
}

/// Runs every storage benchmark and prints the JSON report (also to `out`).
///
/// # Errors
/// If a store cannot be written or read, or `out` cannot be written.
pub fn run(quick: bool, suite: Suite, out: Option<&Path>, work_dir: Option<&Path>) -> Result<()> {
    if cfg!(debug_assertions) {
        eprintln!(
            "spade bench: this is a debug build; run `cargo run --release -p spade-cli -- bench` for real figures"
        );
    }
    let temp = tempfile::tempdir().context("cannot create a temporary folder")?;
    let work: PathBuf = work_dir.map_or_else(|| temp.path().to_owned(), Path::to_owned);
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    if suite == Suite::Grpc {
        return grpc::run(quick, SEED, &work, out);
    }
    let plan = Plan::new(quick);
    let mut report = Report {
        quick,
        seed: SEED,
        ingest: Vec::new(),
        open_and_project: Vec::new(),
        projection_vs_filter: Vec::new(),
        planner: Vec::new(),
    };
    if suite != Suite::Planner {
        storage_suite(&plan, &work, &mut report)?;
    }
    if suite != Suite::Storage {
        for &targets in &plan.planner_targets {
            for extra_edges in [0, 2, 8] {
                let config = CityConfig {
                    targets,
                    seed: SEED,
                    extra_edges,
                };
                for row in
                    planner::bench_city(&config, plan.planner_queries, plan.planner_repetitions)?
                {
                    eprintln!(
                        "plan {targets} targets K={extra_edges} {}: {:.0} us, {} edges exposed, cost x{:.3}",
                        row.planner, row.median_us, row.median_edges_exposed, row.median_cost_ratio
                    );
                    report.planner.push(row);
                }
            }
        }
    }

    let json = serde_json::to_string_pretty(&report)?;
    println!("{json}");
    if let Some(out) = out {
        std::fs::write(out, &json).with_context(|| format!("cannot write {}", out.display()))?;
    }
    Ok(())
}

fn storage_suite(plan: &Plan, work: &Path, report: &mut Report) -> Result<()> {
    for &targets in &plan.ingest_targets {
        let config = CityConfig {
            targets,
            seed: SEED,
            extra_edges: plan.ingest_extra_edges,
        };
        let dir = work.join(format!("ingest-{targets}"));
        let row = ingest(&dir, &config, DEFAULT_BATCH_RECORDS)?;
        eprintln!(
            "ingest {targets} targets: {:.0} records/s",
            row.records_per_s
        );
        report.ingest.push(row);
        if targets == plan.ingest_targets.iter().copied().max().unwrap_or(targets) {
            report
                .open_and_project
                .push(open_and_project(&dir, &config, plan.reopens)?);
        }
        std::fs::remove_dir_all(&dir).ok();
    }
    for &batch_records in &plan.batch_sizes {
        let config = CityConfig {
            targets: plan.batch_sweep_targets,
            seed: SEED,
            extra_edges: plan.ingest_extra_edges,
        };
        let dir = work.join(format!("batch-{batch_records}"));
        let row = ingest(&dir, &config, batch_records)?;
        eprintln!(
            "ingest batch {batch_records}: {:.0} records/s",
            row.records_per_s
        );
        report.ingest.push(row);
        std::fs::remove_dir_all(&dir).ok();
    }
    for &extra_edges in &plan.projection_extra_edges {
        let config = CityConfig {
            targets: plan.projection_targets,
            seed: SEED,
            extra_edges,
        };
        let dir = work.join(format!("projection-{extra_edges}"));
        ingest(&dir, &config, DEFAULT_BATCH_RECORDS)?;
        let store = spade_migrations::open(&dir)?;
        let level0 = first_level0(&store)?;
        for scope in [Scope::Within(level0), Scope::Global] {
            let row = projection_vs_filter(&store, &config, scope, plan.repetitions)?;
            eprintln!(
                "project {scope} K={extra_edges}: {} vs {} entries, filter/index time {:.2}",
                row.index_entries_read, row.filter_entries_read, row.filter_over_index_time
            );
            report.projection_vs_filter.push(row);
        }
        drop(store);
        std::fs::remove_dir_all(&dir).ok();
    }
    Ok(())
}

fn ingest(dir: &Path, config: &CityConfig, batch_records: usize) -> Result<IngestRow> {
    if dir.exists() {
        std::fs::remove_dir_all(dir)?;
    }
    let city = City::generate(config);
    let store = spade_migrations::open(dir)?;
    let report = load_city(&store, &city, batch_records, &mut |_, _| {})?;
    drop(store);
    Ok(IngestRow {
        targets: config.targets,
        extra_edges: config.extra_edges,
        batch_records,
        records: report.records,
        batches: report.batches,
        seconds: report.seconds,
        records_per_s: report.records_per_second(),
        disk_bytes: folder_bytes(dir),
    })
}

fn folder_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(Result::ok)
        .map(|entry| match entry.metadata() {
            Ok(meta) if meta.is_dir() => folder_bytes(&entry.path()),
            Ok(meta) => meta.len(),
            Err(_) => 0,
        })
        .sum()
}

fn open_and_project(dir: &Path, config: &CityConfig, reopens: usize) -> Result<OpenRow> {
    let mut opens = Vec::new();
    let mut projects = Vec::new();
    let mut global_edges = 0;
    let mut records = 0;
    for _ in 0..=reopens {
        let started = Instant::now();
        let store = spade_migrations::open(dir)?;
        opens.push(started.elapsed());
        let started = Instant::now();
        let projection = store.project(Scope::Global, TaskMode::PathFinding)?;
        projects.push(started.elapsed());
        global_edges = projection.edges.len();
        let counts = store.counts()?;
        records = (counts.nodes.iter().sum::<u64>() + counts.edges.iter().sum::<u64>()) as usize;
    }
    // Spade over the store: the first plan reads every local graph on its way from disk.
    let store = spade_migrations::open(dir)?;
    let started = Instant::now();
    let mut planner = Planner::new(&store, PlannerKind::Spade)?;
    let planner_build_s = started.elapsed().as_secs_f64();
    let city = City::generate(config);
    let queries = planner::cross_city_queries(&city, 1)?;
    let query = queries.first().context("no query")?;
    let options = PlanOptions::default();
    let started = Instant::now();
    let route = planner.plan(&store, query.start, &query.goal, &options)?;
    let cold_plan = started.elapsed();
    let mut warm = Vec::new();
    for _ in 0..21 {
        let started = Instant::now();
        planner.plan(&store, query.start, &query.goal, &options)?;
        warm.push(started.elapsed());
    }
    Ok(OpenRow {
        targets: config.targets,
        records,
        first_open_ms: ms(opens[0]),
        first_project_global_ms: ms(projects[0]),
        median_open_ms: ms(median(&opens[1..])),
        median_project_global_ms: ms(median(&projects[1..])),
        global_edges,
        planner_build_s,
        cold_plan_us: us(cold_plan),
        warm_plan_median_us: us(median(&warm)),
        plan_edges_exposed: route.touched().edges_exposed,
    })
}

fn first_level0(store: &Store) -> Result<NodeId> {
    let targets = store.children(Scope::Global)?;
    let target = targets.first().context("the city has no targets")?;
    store
        .children(Scope::Within(*target))?
        .into_iter()
        .find(|id| {
            matches!(store.node(*id), Ok(Some(node)) if node.layer() == Layer::Level
                && matches!(node.fields, spade_model::LayerFields::Level { index: 0 }))
        })
        .context("the first target has no Level-0")
}

fn projection_vs_filter(
    store: &Store,
    config: &CityConfig,
    scope: Scope,
    repetitions: usize,
) -> Result<ProjectionRow> {
    let mut index_times = Vec::with_capacity(repetitions);
    let mut filter_times = Vec::with_capacity(repetitions);
    let mut index = store.project(scope, TaskMode::PathFinding)?;
    let mut filter = store.project_by_filter(scope, TaskMode::PathFinding)?;
    anyhow::ensure!(
        index.edges == filter.edges,
        "projection and filter disagree in {scope}"
    );
    // Alternate the two so that both see the same cache and machine state.
    for _ in 0..repetitions {
        let started = Instant::now();
        index = store.project(scope, TaskMode::PathFinding)?;
        index_times.push(started.elapsed());
        let started = Instant::now();
        filter = store.project_by_filter(scope, TaskMode::PathFinding)?;
        filter_times.push(started.elapsed());
    }
    let index_median = median(&index_times);
    let filter_median = median(&filter_times);
    Ok(ProjectionRow {
        targets: config.targets,
        extra_edges: config.extra_edges,
        scope: scope.to_string(),
        edges_projected: index.edges.len(),
        index_entries_read: index.entries_read,
        filter_entries_read: filter.entries_read,
        index_median_us: us(index_median),
        filter_median_us: us(filter_median),
        filter_over_index_time: filter_median.as_secs_f64()
            / index_median.as_secs_f64().max(f64::MIN_POSITIVE),
    })
}

pub(crate) fn median(samples: &[Duration]) -> Duration {
    let mut sorted = samples.to_vec();
    sorted.sort_unstable();
    sorted.get(sorted.len() / 2).copied().unwrap_or_default()
}

fn ms(duration: Duration) -> f64 {
    duration.as_secs_f64() * 1e3
}

fn us(duration: Duration) -> f64 {
    duration.as_secs_f64() * 1e6
}
