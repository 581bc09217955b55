//! The storage suite: durable ingest rate of generated cities (records/s, every batch
//! flushed), by city size and by batch size; a fresh open of the largest store, then the global
//! path-finding projection and spade's first plan; one local graph and the global graph
//! projected through the (scope, relation) index vs. read whole and filtered, per number of
//! extra edges.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;
use spade_cli::ingest::{DEFAULT_BATCH_RECORDS, load_city};
use spade_model::{Layer, NodeId, Scope, TaskMode};
use spade_planner::{PlanOptions, Planner, PlannerKind};
use spade_sim::{City, CityConfig};
use spade_storage::Store;

use crate::SEED;
use crate::files::folder_bytes;
use crate::planner::cross_city_queries;
use crate::report::Sizes;
use crate::stats::{median, ms, us};

/// Warm plans timed after spade's first plan over the reopened store.
const WARM_PLANS: usize = 21;

/// One ingest.
#[derive(Debug, Serialize)]
pub struct IngestRow {
    /// Targets of the city.
    pub targets: usize,
    /// Extra non-traversable edges per traversable edge.
    pub extra_edges: u32,
    /// Records per batch.
    pub batch_records: usize,
    /// Records written.
    pub records: usize,
    /// Batches committed.
    pub batches: usize,
    /// Wall time, flushes included.
    pub seconds: f64,
    /// Durable records per second.
    pub records_per_s: f64,
    /// The store's size on disk.
    pub disk_bytes: u64,
}

/// The largest store reopened and projected, and spade's first plan over it.
#[derive(Debug, Serialize)]
pub struct OpenRow {
    /// Targets of the city.
    pub targets: usize,
    /// Records of the store.
    pub records: usize,
    /// The first open after the ingest, milliseconds.
    pub first_open_ms: f64,
    /// The first global projection after it, milliseconds.
    pub first_project_global_ms: f64,
    /// Median of the reopens, milliseconds.
    pub median_open_ms: f64,
    /// Median of the projections after the reopens, milliseconds.
    pub median_project_global_ms: f64,
    /// Edges of the global path-finding projection.
    pub global_edges: usize,
    /// Building spade's planner over the store, seconds.
    pub planner_build_s: f64,
    /// Its first plan, microseconds.
    pub cold_plan_us: f64,
    /// Median of the warm plans of the same query, microseconds.
    pub warm_plan_median_us: f64,
    /// Edges the plan exposed.
    pub plan_edges_exposed: u64,
}

/// One scope projected through the index and by filtering.
#[derive(Debug, Serialize)]
pub struct ProjectionRow {
    /// Targets of the city.
    pub targets: usize,
    /// Extra non-traversable edges per traversable edge.
    pub extra_edges: u32,
    /// The scope.
    pub scope: String,
    /// Edges of the projection.
    pub edges_projected: usize,
    /// Entries the index read.
    pub index_entries_read: u64,
    /// Entries the filter read.
    pub filter_entries_read: u64,
    /// Median through the index, microseconds.
    pub index_median_us: f64,
    /// Median by filtering, microseconds.
    pub filter_median_us: f64,
    /// Filter median / index median.
    pub filter_over_index_time: f64,
}

/// The suite's rows.
#[derive(Debug, Default)]
pub struct StorageRows {
    /// Every ingest: the city sizes, then the batch sizes.
    pub ingest: Vec<IngestRow>,
    /// The largest store reopened.
    pub open_and_project: Vec<OpenRow>,
    /// Projection index vs. filter.
    pub projection_vs_filter: Vec<ProjectionRow>,
}

/// Runs the suite with its stores in `work` (each removed after use).
///
/// # Errors
/// If a store cannot be written or read, or the index and the filter disagree.
pub fn run(sizes: &Sizes, work: &Path) -> Result<StorageRows> {
    let mut rows = StorageRows::default();
    let largest = sizes.ingest_targets.iter().copied().max();
    for &targets in &sizes.ingest_targets {
        let config = CityConfig {
            targets,
            seed: SEED,
            extra_edges: sizes.ingest_extra_edges,
        };
        let dir = work.join(format!("ingest-{targets}"));
        let row = ingest(&dir, &config, DEFAULT_BATCH_RECORDS)?;
        eprintln!(
            "ingest {targets} targets: {:.0} records/s",
            row.records_per_s
        );
        rows.ingest.push(row);
        if Some(targets) == largest {
            rows.open_and_project
                .push(open_and_project(&dir, &config, sizes.reopens)?);
        }
        std::fs::remove_dir_all(&dir).ok();
    }
    for &batch_records in &sizes.batch_sizes {
        let config = CityConfig {
            targets: sizes.batch_sweep_targets,
            seed: SEED,
            extra_edges: sizes.ingest_extra_edges,
        };
        let dir = work.join(format!("batch-{batch_records}"));
        let row = ingest(&dir, &config, batch_records)?;
        eprintln!(
            "ingest batch {batch_records}: {:.0} records/s",
            row.records_per_s
        );
        rows.ingest.push(row);
        std::fs::remove_dir_all(&dir).ok();
    }
    for &extra_edges in &sizes.projection_extra_edges {
        let config = CityConfig {
            targets: sizes.projection_targets,
            seed: SEED,
            extra_edges,
        };
        let dir = work.join(format!("projection-{extra_edges}"));
        ingest(&dir, &config, DEFAULT_BATCH_RECORDS)?;
        let store = spade_migrations::open(&dir)?;
        let level0 = first_level0(&store)?;
        for scope in [Scope::Within(level0), Scope::Global] {
            let row = projection_vs_filter(&store, &config, scope, sizes.repetitions)?;
            eprintln!(
                "project {scope} K={extra_edges}: {} vs {} entries, filter/index time {:.2}",
                row.index_entries_read, row.filter_entries_read, row.filter_over_index_time
            );
            rows.projection_vs_filter.push(row);
        }
        drop(store);
        std::fs::remove_dir_all(&dir).ok();
    }
    Ok(rows)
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
    let queries = cross_city_queries(&city, 1)?;
    let query = queries.first().context("no query")?;
    let options = PlanOptions::default();
    let started = Instant::now();
    let route = planner.plan(&store, query.start, &query.goal, &options)?;
    let cold_plan = started.elapsed();
    let mut warm = Vec::new();
    for _ in 0..WARM_PLANS {
        let started = Instant::now();
        planner.plan(&store, query.start, &query.goal, &options)?;
        warm.push(started.elapsed());
    }
    let (first_open, reopened) = opens.split_first().context("the store was never opened")?;
    let (first_project, reprojected) = projects
        .split_first()
        .context("the store was never projected")?;
    Ok(OpenRow {
        targets: config.targets,
        records,
        first_open_ms: ms(*first_open),
        first_project_global_ms: ms(*first_project),
        median_open_ms: ms(median(reopened).unwrap_or_default()),
        median_project_global_ms: ms(median(reprojected).unwrap_or_default()),
        global_edges,
        planner_build_s,
        cold_plan_us: us(cold_plan),
        warm_plan_median_us: us(median(&warm).unwrap_or_default()),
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
    let index_median = median(&index_times).unwrap_or_default();
    let filter_median = median(&filter_times).unwrap_or_default();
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
