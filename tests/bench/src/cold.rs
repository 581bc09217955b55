//! Cold start and memory: a fresh process opens a generated store and answers a first plan,
//! with the store's rkyv snapshots (the layer graphs, the planner's pose index parts and the
//! exact planner's overlay, as `spade serve` reads them: `load_or_build_index`,
//! `load_or_build_overlay`) vs. without them (every node read to build the pose index, each
//! local graph built by deserialising its edge records: the projection index scan, then a CSR
//! built from the edges, and the overlay customised from those); then the
//! resident memory of that process (VmRSS and VmHWM of /proc/self/status) with the planner's
//! caches warm.
//!
//! Each measurement is a child process (`spade-bench --cold-child <source>`, internal), so
//! that "cold" means a new process (the OS page cache is warm: the store was just written or
//! read) and the high-water mark is that of the store and planner alone. What a robot sees is
//! a store its mapping session closed ([`Store::close`]): [`REPETITIONS`] children per graph
//! source open it, alternating, and the report keeps every run and their medians. Apart, and
//! labelled, one child opens a copy of the store taken after the ingest's last flush but before
//! the close (as a crash would leave it), whose first open replays sled's log. Each child also
//! reports the wall time from just before the parent spawned it to the first plan's answer
//! (exec, loading and argument parsing included). This is the in-process store + planner.

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;
use std::sync::{Arc, PoisonError, RwLock};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use spade_cli::ingest::{DEFAULT_BATCH_RECORDS, load_city};
use spade_model::read::SceneRead;
use spade_model::{CsrGraph, Edge, Node, NodeId, Scope, TaskMode};
use spade_planner::{Overlay, PlanOptions, Planner, PlannerKind, PoseIndex};
use spade_server::overlay::load_or_build_overlay;
use spade_server::pose_index::{IndexSource, load_or_build_index};
use spade_sim::{City, CityConfig};
use spade_storage::Store;

use crate::SEED;
use crate::files::copy_dir;
use crate::meta::proc_kib;
use crate::planner::{Query, cross_city_queries};
use crate::report::Sizes;
use crate::stats::{median, ms};

/// The query a child answers, passed in the environment.
const START_VAR: &str = "SPADE_BENCH_COLD_START";
const GOAL_VAR: &str = "SPADE_BENCH_COLD_GOAL";
/// When the parent spawned the child: nanoseconds since the Unix epoch.
const SPAWNED_VAR: &str = "SPADE_BENCH_COLD_SPAWNED_NS";

/// Children per graph source on the closed store.
pub const REPETITIONS: usize = 5;

/// How the store was left before the child opened it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum StoreState {
    /// Closed by [`Store::close`] at the end of the ingest: what a robot starts from.
    Closed,
    /// Flushed after the ingest but never closed (a copy taken then, as a crash leaves it):
    /// the first open replays sled's log.
    NotClosed,
}

/// How a child builds local graphs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum GraphSource {
    /// The store's rkyv snapshots: layer graphs (`Store::local_graph`) and the pose index
    /// parts (`load_or_build_index`).
    Snapshots,
    /// Every node read for the pose index; the projection index scanned and its edge records
    /// deserialised into a CSR.
    Records,
}

/// What one child measured.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ColdRun {
    /// How the store was left before this child opened it.
    pub state: StoreState,
    /// Where the local graphs came from.
    pub source: GraphSource,
    /// Opening the store (migrations check included), milliseconds.
    pub open_ms: f64,
    /// Building the planner (its pose index: from the stored parts with snapshots, every node
    /// read without), milliseconds.
    pub planner_build_ms: f64,
    /// Whether the pose index came from the stored parts.
    pub index_stored: bool,
    /// The first plan (every local graph on its way loaded), milliseconds.
    pub first_plan_ms: f64,
    /// Open + planner build + first plan, milliseconds.
    pub open_to_first_plan_ms: f64,
    /// Wall time from just before the parent spawned this process to the first plan's answer
    /// (process start, loading and argument parsing included), milliseconds.
    pub spawn_to_first_plan_ms: f64,
    /// Median of 21 warm plans of the same query, milliseconds.
    pub warm_plan_ms: f64,
    /// Local graphs the first plan loaded.
    pub graphs_loaded: u64,
    /// Resident set after the warm plans, MiB.
    pub vm_rss_mib: f64,
    /// Peak resident set of the process, MiB.
    pub vm_hwm_mib: f64,
}

/// The cold-start benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct ColdReport {
    /// Targets of the store.
    pub targets: usize,
    /// Extra edges per traversable edge.
    pub extra_edges: u32,
    /// Records (nodes + edges) in the store.
    pub records: usize,
    /// Seconds the ingest took (not part of the figures).
    pub ingest_s: f64,
    /// [`Store::close`] at the end of the ingest (sled's log replay moved there), milliseconds.
    pub close_ms: f64,
    /// Every child, in the order run.
    pub runs: Vec<ColdRun>,
    /// Per store state and graph source, the median of each field over its runs.
    pub medians: Vec<ColdMedian>,
}

/// The medians of the runs of one store state and graph source.
#[derive(Clone, Debug, Serialize)]
pub struct ColdMedian {
    /// Runs the medians are of.
    pub runs: usize,
    /// Field by field medians (`index_stored` and `graphs_loaded` of the first run).
    pub median: ColdRun,
}

/// Runs the suite on the cold-start city of `sizes`, with its stores in `work`.
///
/// # Errors
/// If the store cannot be written, a child fails or prints no report.
pub fn run(sizes: &Sizes, work: &Path) -> Result<ColdReport> {
    let config = CityConfig {
        targets: sizes.cold_targets,
        seed: SEED,
        extra_edges: sizes.extra_edges,
    };
    eprintln!(
        "cold start: {} targets K={}",
        config.targets, config.extra_edges
    );
    let cold = bench_cold(&config, work)?;
    eprintln!("cold: close after the ingest {:.0} ms", cold.close_ms);
    for row in &cold.medians {
        let run = &row.median;
        eprintln!(
            "cold {:?} {:?} (median of {}): open {:.0} ms, open to first plan {:.0} ms, \
             spawn to first plan {:.0} ms, RSS {:.0} MiB, HWM {:.0} MiB",
            run.state,
            run.source,
            row.runs,
            run.open_ms,
            run.open_to_first_plan_ms,
            run.spawn_to_first_plan_ms,
            run.vm_rss_mib,
            run.vm_hwm_mib
        );
    }
    Ok(cold)
}

/// Generates and ingests the store, writes the snapshots of the query's route, then measures
/// a child per graph source.
///
/// # Errors
/// If the store cannot be written, a child fails or prints no report.
pub fn bench_cold(config: &CityConfig, work: &Path) -> Result<ColdReport> {
    let dir = work.join(format!("cold-{}-{}", config.targets, config.extra_edges));
    let unclosed = work.join(format!(
        "cold-{}-{}-not-closed",
        config.targets, config.extra_edges
    ));
    for old in [&dir, &unclosed] {
        if old.exists() {
            std::fs::remove_dir_all(old)?;
        }
    }
    let city = City::generate(config);
    let query = cross_city_queries(&city, 1)?
        .into_iter()
        .next()
        .context("no query")?;
    let started = Instant::now();
    let (report, close) = {
        let store = spade_migrations::open(&dir)?;
        let report = load_city(&store, &city, DEFAULT_BATCH_RECORDS, &mut |_, _| {})?;
        drop(city);
        // The pose index parts and the overlay are written as a server's first open writes
        // them, and one plan writes the layer snapshots of every local graph on the route.
        let (index, _) = load_or_build_index(&store)?;
        let (overlay, _) = load_or_build_overlay(&store)?;
        let mut planner = Planner::with_parts(
            &store,
            Arc::new(index),
            Some(Arc::new(overlay)),
            PlannerKind::Spade,
        )?;
        planner.plan(&store, query.start, &query.goal, &PlanOptions::default())?;
        drop(planner);
        store.flush()?;
        // Flushed and idle: the copy is what a crash right now would leave.
        copy_dir(&dir, &unclosed)?;
        let closing = Instant::now();
        store.close()?;
        (report, closing.elapsed())
    };
    let ingest_s = started.elapsed().as_secs_f64();
    let mut runs = Vec::new();
    for _ in 0..REPETITIONS {
        for source in [GraphSource::Snapshots, GraphSource::Records] {
            runs.push(run_child(&dir, &query, source, StoreState::Closed)?);
        }
    }
    runs.push(run_child(
        &unclosed,
        &query,
        GraphSource::Snapshots,
        StoreState::NotClosed,
    )?);
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_dir_all(&unclosed).ok();
    let mut medians = Vec::new();
    for state in [StoreState::Closed, StoreState::NotClosed] {
        for source in [GraphSource::Snapshots, GraphSource::Records] {
            let of: Vec<&ColdRun> = runs
                .iter()
                .filter(|run| run.state == state && run.source == source)
                .collect();
            if let Some(median) = median_run(&of) {
                medians.push(ColdMedian {
                    runs: of.len(),
                    median,
                });
            }
        }
    }
    Ok(ColdReport {
        targets: config.targets,
        extra_edges: config.extra_edges,
        records: report.records,
        ingest_s,
        close_ms: ms(close),
        runs,
        medians,
    })
}

/// Runs one child on the store at `dir` and reads its report.
fn run_child(dir: &Path, query: &Query, source: GraphSource, state: StoreState) -> Result<ColdRun> {
    let source_name = match source {
        GraphSource::Snapshots => "snapshots",
        GraphSource::Records => "records",
    };
    let [x, y, z, _] = query.start;
    let exe = std::env::current_exe().context("cannot find the spade-bench binary")?;
    let spawned_ns = unix_ns()?;
    let output = Command::new(&exe)
        .args(["--cold-child", source_name, "--work-dir"])
        .arg(dir)
        .env(START_VAR, format!("{x},{y},{z}"))
        .env(GOAL_VAR, &query.goal)
        .env(SPAWNED_VAR, spawned_ns.to_string())
        .output()
        .with_context(|| format!("cannot run {}", exe.display()))?;
    if !output.status.success() {
        bail!(
            "cold-start child ({source:?}) failed: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    let mut run: ColdRun =
        serde_json::from_slice(&output.stdout).context("the cold-start child printed no report")?;
    if run.index_stored != (source == GraphSource::Snapshots) {
        bail!(
            "cold-start child ({source:?}) {} the stored pose index parts; its log: {}",
            if run.index_stored {
                "used"
            } else {
                "did not use"
            },
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    run.state = state;
    Ok(run)
}

/// Field by field medians of `runs`; `None` for no runs.
fn median_run(runs: &[&ColdRun]) -> Option<ColdRun> {
    let first = runs.first()?;
    let of = |field: fn(&ColdRun) -> f64| {
        let values: Vec<f64> = runs.iter().map(|run| field(run)).collect();
        median(&values).unwrap_or(f64::NAN)
    };
    Some(ColdRun {
        state: first.state,
        source: first.source,
        open_ms: of(|run| run.open_ms),
        planner_build_ms: of(|run| run.planner_build_ms),
        index_stored: first.index_stored,
        first_plan_ms: of(|run| run.first_plan_ms),
        open_to_first_plan_ms: of(|run| run.open_to_first_plan_ms),
        spawn_to_first_plan_ms: of(|run| run.spawn_to_first_plan_ms),
        warm_plan_ms: of(|run| run.warm_plan_ms),
        graphs_loaded: first.graphs_loaded,
        vm_rss_mib: of(|run| run.vm_rss_mib),
        vm_hwm_mib: of(|run| run.vm_hwm_mib),
    })
}

/// The child: opens the store at `dir`, plans the query of the environment, prints its
/// [`ColdRun`] as JSON.
///
/// # Errors
/// If the environment has no query, or opening or planning fails.
pub fn child(dir: &Path, source: GraphSource) -> Result<()> {
    let start: Vec<f64> = std::env::var(START_VAR)
        .with_context(|| {
            format!("{START_VAR} is not set (--cold-child is internal to the cold suite)")
        })?
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()
        .with_context(|| format!("{START_VAR} is not x,y,z"))?;
    let [x, y, z] = start[..] else {
        bail!("{START_VAR} is not x,y,z");
    };
    let goal = std::env::var(GOAL_VAR).with_context(|| format!("{GOAL_VAR} is not set"))?;
    let spawned_ns: u128 = std::env::var(SPAWNED_VAR)
        .with_context(|| format!("{SPAWNED_VAR} is not set"))?
        .parse()
        .with_context(|| format!("{SPAWNED_VAR} is not a number"))?;
    let options = PlanOptions::default();
    let started = Instant::now();
    let store = spade_migrations::open(dir)?;
    let open = started.elapsed();
    let start = [x, y, z, 0.0];
    let (cold, index_stored) = match source {
        GraphSource::Snapshots => {
            let mut stored = false;
            let cold = plan_cold(&store, start, &goal, &options, || {
                let (index, from) = load_or_build_index(&store)?;
                stored = from == IndexSource::Stored;
                Ok((index, Some(load_or_build_overlay(&store)?.0)))
            })?;
            (cold, stored)
        }
        GraphSource::Records => {
            let scene = RecordsScene::new(&store);
            let cold = plan_cold(&scene, start, &goal, &options, || {
                Ok((PoseIndex::build(&scene)?, None))
            })?;
            (cold, false)
        }
    };
    let (planner_build, first_plan, answered_ns, graphs_loaded, warm) = cold;
    let (rss, hwm) = memory_mib();
    let spawn_to_first_plan_ns = answered_ns.saturating_sub(spawned_ns);
    let run = ColdRun {
        state: StoreState::Closed,
        source,
        open_ms: ms(open),
        planner_build_ms: ms(planner_build),
        index_stored,
        first_plan_ms: ms(first_plan),
        open_to_first_plan_ms: ms(open + planner_build + first_plan),
        spawn_to_first_plan_ms: spawn_to_first_plan_ns as f64 / 1e6,
        warm_plan_ms: ms(warm),
        graphs_loaded,
        vm_rss_mib: rss,
        vm_hwm_mib: hwm,
    };
    println!("{}", serde_json::to_string(&run)?);
    Ok(())
}

/// Gets the pose index and overlay with `parts` (`None`: the overlay built here) and builds the
/// planner, plans once cold, then 21 times warm: (planner build, first plan, wall clock at the
/// first plan's answer in nanoseconds since the Unix epoch, graphs the first plan loaded, median
/// warm plan).
fn plan_cold<S: SceneRead>(
    scene: &S,
    start: [f64; 4],
    goal: &str,
    options: &PlanOptions,
    parts: impl FnOnce() -> Result<(PoseIndex, Option<Overlay>)>,
) -> Result<(Duration, Duration, u128, u64, Duration)> {
    let started = Instant::now();
    let (index, overlay) = parts()?;
    let mut planner = Planner::with_parts(
        scene,
        Arc::new(index),
        overlay.map(Arc::new),
        PlannerKind::Spade,
    )?;
    let build = started.elapsed();
    let started = Instant::now();
    let route = planner.plan(scene, start, goal, options)?;
    let first = started.elapsed();
    let answered_ns = unix_ns()?;
    let mut warm = Vec::new();
    for _ in 0..21 {
        let started = Instant::now();
        planner.plan(scene, start, goal, options)?;
        warm.push(started.elapsed());
    }
    Ok((
        build,
        first,
        answered_ns,
        route.touched().graphs_loaded,
        median(&warm).unwrap_or_default(),
    ))
}

/// The wall clock, nanoseconds since the Unix epoch: comparable across processes.
fn unix_ns() -> Result<u128> {
    Ok(SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .context("the clock is before 1970")?
        .as_nanos())
}

/// VmRSS and VmHWM of this process, MiB (NaN where /proc is not there).
pub fn memory_mib() -> (f64, f64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| proc_kib(&status, name).map_or(f64::NAN, |kib| kib / 1024.0);
    (field("VmRSS:"), field("VmHWM:"))
}

/// The store read as [`SceneRead`], except that a local graph is built from its edge records
/// (projection scan + CSR build) instead of its layer snapshot, and cached in memory by scope
/// revision as the store caches snapshots.
struct RecordsScene<'a> {
    store: &'a Store,
    cache: RwLock<HashMap<(Scope, TaskMode), Arc<CsrGraph>>>,
}

impl<'a> RecordsScene<'a> {
    fn new(store: &'a Store) -> RecordsScene<'a> {
        RecordsScene {
            store,
            cache: RwLock::new(HashMap::new()),
        }
    }
}

impl SceneRead for RecordsScene<'_> {
    type Error = spade_storage::Error;

    fn node(&self, node_id: NodeId) -> Result<Option<Node>, Self::Error> {
        self.store.node(node_id)
    }

    fn children(&self, scope: Scope) -> Result<Vec<NodeId>, Self::Error> {
        self.store.children(scope)
    }

    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>, Self::Error> {
        self.store.child_by_name(scope, name)
    }

    fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>, Self::Error> {
        self.store.nodes_by_class(class)
    }

    fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<Arc<CsrGraph>, Self::Error> {
        let touched = self.store.scope_revision(scope)?;
        if let Some(graph) = self
            .cache
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .get(&(scope, mode))
            && graph.revision >= touched
        {
            return Ok(graph.clone());
        }
        let projection = self.store.project(scope, mode)?;
        let edges: Vec<Edge> = projection.edges;
        let graph = Arc::new(CsrGraph::from_edges(touched, mode, &edges));
        self.cache
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .insert((scope, mode), graph.clone());
        Ok(graph)
    }

    fn for_each_node(&self, visit: &mut dyn FnMut(&Node)) -> Result<(), Self::Error> {
        self.store.for_each_node(visit)
    }

    fn for_each_edge(&self, visit: &mut dyn FnMut(&Edge)) -> Result<(), Self::Error> {
        self.store.for_each_edge(visit)
    }

    fn revision(&self) -> Result<u64, Self::Error> {
        self.store.revision()
    }
}
