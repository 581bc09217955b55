//! `spade bench`: every benchmark, as one JSON document on stdout and, with `--out DIR`, a
//! results folder: `report.json`, `summary.md` (the markdown tables), SVG plots, and `raw/`
//! (per-step data of the mission, not for committing).
//!
//! * **storage**: durable ingest rate of generated cities (records/s, every batch flushed), by
//!   city size and by batch size; a fresh open of the largest store, then the global
//!   path-finding projection; one local graph and the global graph projected through the
//!   (scope, relation) index vs. read whole and filtered, per number of extra edges.
//! * **planner** ([`planner`]): spade vs. flat vs. flat-subsampled on cross-city queries, per
//!   city size and extra edges; and on the largest store, spade's first plan after open.
//! * **mission** ([`mission`]): the paper's figures, graph size and path computation time per
//!   time step of a long inspection mission with obstructions, and the time against the
//!   `O((|E|+|V|) log |V|)` model.
//! * **peers** ([`peers`]): point-to-point Dijkstra on one graph by a minimal CSR kernel,
//!   petgraph, our flat planner, networkx, rustworkx and python-igraph, and spade's
//!   hierarchical query; every optimal cost checked equal.
//! * **cold** ([`cold`]): a fresh process opens a store and answers a first plan, layer
//!   snapshots vs. graphs built from records; its resident memory.
//!
//! Warm-up: every query runs once before it is timed. Timings are medians over repetitions
//! in one process; ratios compare figures from the same run. Only `--release` builds give
//! meaningful numbers.

mod cold;
mod grpc;
mod kernel;
mod mission;
mod peers;
mod planner;
mod plot;
mod replanning;
mod summary;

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
    mission_targets: usize,
    mission_block_every: usize,
    peers_targets: usize,
    peers_queries: usize,
    peers_repetitions: usize,
    cold_targets: usize,
    /// K of the mission, peers and cold-start cities.
    extra_edges: u32,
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
                mission_targets: 200,
                mission_block_every: 5,
                peers_targets: 1_000,
                peers_queries: 3,
                peers_repetitions: 3,
                cold_targets: 1_000,
                extra_edges: 8,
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
                mission_targets: 1_000,
                mission_block_every: 5,
                peers_targets: 10_000,
                peers_queries: 5,
                peers_repetitions: 5,
                cold_targets: 10_000,
                extra_edges: 8,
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

/// Where and when the run happened.
#[derive(Debug, Serialize)]
struct Machine {
    date_utc: String,
    cpu: String,
    cpus: usize,
    memory_gib: f64,
    command: String,
    git_commit: String,
    debug_build: bool,
}

#[derive(Debug, Serialize)]
struct Report {
    quick: bool,
    seed: u64,
    machine: Machine,
    ingest: Vec<IngestRow>,
    open_and_project: Vec<OpenRow>,
    projection_vs_filter: Vec<ProjectionRow>,
    planner: Vec<planner::PlannerRow>,
    mission: Option<mission::MissionReport>,
    peers: Option<peers::PeersReport>,
    cold_start: Option<cold::ColdReport>,
    /// Plot files written beside the report.
    plots: Vec<String>,
}

/// Which benchmarks `spade bench` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// Ingest, open, projections.
    Storage,
    /// Planners on generated cities (cross-city queries).
    Planner,
    /// The paper's figures: a long inspection mission with obstructions.
    Mission,
    /// Dijkstra peers (kernel, petgraph, Python libraries) on the same graph.
    Peers,
    /// Cold open to first plan, snapshots vs records, and resident memory.
    Cold,
    /// Every suite.
    All,
    /// Spade vs. the global strategy on missions with obstructions ([`replanning`]; not part
    /// of `all`).
    Replanning,
    /// Internal: one cold-start measurement with layer snapshots (`--work-dir` is the store).
    #[value(hide = true)]
    ColdChildSnapshots,
    /// Internal: one cold-start measurement building graphs from records.
    #[value(hide = true)]
    ColdChildRecords,
    /// `Plan` over gRPC on loopback vs. in-process ([`grpc`]; not part of `all`).
    Grpc,
}

impl Suite {
    fn runs(self, part: Suite) -> bool {
        self == part || self == Suite::All
    }
}

/// Runs the benchmarks of `suite`, prints the JSON report, and with `out` writes into that
/// folder `report.json`, `summary.md` (the tables), the SVG plots and `raw/` (per-step data).
///
/// # Errors
/// If a store cannot be written or read, a benchmark fails its own checks (peers that
/// disagree on an optimal cost), or `out` cannot be written.
pub fn run(quick: bool, suite: Suite, out: Option<&Path>, work_dir: Option<&Path>) -> Result<()> {
    match suite {
        Suite::ColdChildSnapshots | Suite::ColdChildRecords => {
            let dir = work_dir.context("an internal cold-start suite needs --work-dir <store>")?;
            let source = if suite == Suite::ColdChildSnapshots {
                cold::GraphSource::Snapshots
            } else {
                cold::GraphSource::Records
            };
            return cold::child(dir, source);
        }
        Suite::Storage
        | Suite::Planner
        | Suite::Mission
        | Suite::Peers
        | Suite::Cold
        | Suite::Replanning
        | Suite::Grpc
        | Suite::All => {}
    }
    if cfg!(debug_assertions) {
        eprintln!(
            "spade bench: this is a debug build; run `cargo run --release -p spade-cli -- bench` for real figures"
        );
    }
    let temp = tempfile::tempdir().context("cannot create a temporary folder")?;
    let work: PathBuf = work_dir.map_or_else(|| temp.path().to_owned(), Path::to_owned);
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    if suite == Suite::Grpc {
        let file = match out {
            Some(out) => {
                std::fs::create_dir_all(out)
                    .with_context(|| format!("cannot create {}", out.display()))?;
                Some(out.join("grpc.json"))
            }
            None => None,
        };
        return grpc::run(quick, SEED, &work, file.as_deref());
    }
    if suite == Suite::Replanning {
        let json = serde_json::to_string_pretty(&replanning::run(quick, &work)?)?;
        println!("{json}");
        if let Some(out) = out {
            std::fs::create_dir_all(out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let file = out.join("replanning.json");
            std::fs::write(&file, &json)
                .with_context(|| format!("cannot write {}", file.display()))?;
        }
        return Ok(());
    }
    if let Some(out) = out {
        std::fs::create_dir_all(out.join("raw"))
            .with_context(|| format!("cannot create {}", out.display()))?;
    }
    let plan = Plan::new(quick);
    let mut report = Report {
        quick,
        seed: SEED,
        machine: machine(),
        ingest: Vec::new(),
        open_and_project: Vec::new(),
        projection_vs_filter: Vec::new(),
        planner: Vec::new(),
        mission: None,
        peers: None,
        cold_start: None,
        plots: Vec::new(),
    };
    if suite.runs(Suite::Storage) {
        storage_suite(&plan, &work, &mut report)?;
        if let Some(out) = out {
            write_results(out, &report)?;
        }
    }
    if suite.runs(Suite::Planner) {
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
        if let Some(out) = out {
            write_results(out, &report)?;
        }
    }
    if suite.runs(Suite::Mission) {
        let config = CityConfig {
            targets: plan.mission_targets,
            seed: SEED,
            extra_edges: plan.extra_edges,
        };
        eprintln!(
            "mission: {} targets K={}",
            config.targets, config.extra_edges
        );
        let mission = mission::bench_mission(&config, plan.mission_block_every)?;
        for summary in &mission.summaries {
            eprintln!(
                "mission {}: median {:.0} us, {} edges exposed, c = {:.2} ns, R2 = {:.3}",
                summary.planner,
                summary.median_us,
                summary.median_edges_exposed,
                summary.model.c_ns,
                summary.model.r2
            );
        }
        if let Some(out) = out {
            let csv = out.join("raw").join("mission-steps.csv");
            std::fs::write(&csv, mission::steps_csv(&mission))
                .with_context(|| format!("cannot write {}", csv.display()))?;
            report.plots.extend(plot::mission_plots(out, &mission)?);
        }
        report.mission = Some(mission);
        if let Some(out) = out {
            write_results(out, &report)?;
        }
    }
    if suite.runs(Suite::Peers) {
        let config = CityConfig {
            targets: plan.peers_targets,
            seed: SEED,
            extra_edges: plan.extra_edges,
        };
        eprintln!("peers: {} targets K={}", config.targets, config.extra_edges);
        let peers = peers::bench_peers(
            &config,
            plan.peers_queries,
            plan.peers_repetitions,
            &work,
            true,
        )?;
        for row in &peers.rows {
            eprintln!(
                "peer {}: {:.3} ms ({:.2}x kernel)",
                row.peer, row.median_ms, row.over_kernel
            );
        }
        if let Some(out) = out {
            report.plots.push(plot::peers_plot(out, &peers)?);
        }
        report.peers = Some(peers);
        if let Some(out) = out {
            write_results(out, &report)?;
        }
    }
    if suite.runs(Suite::Cold) {
        let config = CityConfig {
            targets: plan.cold_targets,
            seed: SEED,
            extra_edges: plan.extra_edges,
        };
        eprintln!(
            "cold start: {} targets K={}",
            config.targets, config.extra_edges
        );
        let cold = cold::bench_cold(&config, &work)?;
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
        report.cold_start = Some(cold);
    }

    let json = serde_json::to_string_pretty(&report)?;
    println!("{json}");
    if let Some(out) = out {
        write_results(out, &report)?;
        eprintln!("spade bench: results in {}", out.display());
    }
    Ok(())
}

/// `report.json` and `summary.md` into `out`; written after every suite too, so that a long
/// run stopped part-way keeps what it measured.
fn write_results(out: &Path, report: &Report) -> Result<()> {
    let path = out.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(report)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    let path = out.join("summary.md");
    std::fs::write(&path, summary::markdown(report))
        .with_context(|| format!("cannot write {}", path.display()))
}

fn machine() -> Machine {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu = cpuinfo
        .lines()
        .find_map(|line| line.strip_prefix("model name"))
        .map(|rest| rest.trim_start_matches([' ', '\t', ':']).to_owned())
        .unwrap_or_else(|| "unknown".to_owned());
    let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
    let memory_gib = meminfo
        .lines()
        .find_map(|line| line.strip_prefix("MemTotal:"))
        .and_then(|rest| {
            rest.trim()
                .trim_end_matches("kB")
                .trim()
                .parse::<f64>()
                .ok()
        })
        .map_or(f64::NAN, |kib| kib / 1024.0 / 1024.0);
    let git_commit = std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|output| output.status.success())
        .map(|output| String::from_utf8_lossy(&output.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".to_owned());
    Machine {
        date_utc: date_utc(),
        cpu,
        cpus: std::thread::available_parallelism().map_or(1, usize::from),
        memory_gib,
        command: std::env::args().collect::<Vec<_>>().join(" "),
        git_commit,
        debug_build: cfg!(debug_assertions),
    }
}

/// Now as `YYYY-MM-DD HH:MM` UTC (civil-from-days, Howard Hinnant's algorithm).
fn date_utc() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |elapsed| elapsed.as_secs());
    let days = (secs / 86_400) as i64;
    let (hour, minute) = ((secs % 86_400) / 3_600, (secs % 3_600) / 60);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {hour:02}:{minute:02} UTC")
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

/// Copies the folder `from` (files and folders) to `to`, each file synced to disk: otherwise
/// the kernel writes a store's gigabytes back while the measurement that follows runs, and its
/// durable writes wait behind them.
fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("cannot create {}", to.display()))?;
    let entries =
        std::fs::read_dir(from).with_context(|| format!("cannot read {}", from.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", from.display()))?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), &target)
                .with_context(|| format!("cannot copy to {}", target.display()))?;
            std::fs::File::open(&target)
                .and_then(|file| file.sync_all())
                .with_context(|| format!("cannot sync {}", target.display()))?;
        }
    }
    Ok(())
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

pub(crate) fn ms(duration: Duration) -> f64 {
    duration.as_secs_f64() * 1e3
}

fn us(duration: Duration) -> f64 {
    duration.as_secs_f64() * 1e6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_runs_write_plots_and_tables() {
        let out = tempfile::tempdir().expect("temp");
        let mission = mission::bench_mission(
            &CityConfig {
                targets: 9,
                seed: 3,
                extra_edges: 2,
            },
            4,
        )
        .expect("mission");
        let peers = peers::bench_peers(
            &CityConfig {
                targets: 9,
                seed: 3,
                extra_edges: 2,
            },
            1,
            1,
            out.path(),
            false,
        )
        .expect("peers");
        let mut plots = plot::mission_plots(out.path(), &mission).expect("mission plots");
        plots.push(plot::peers_plot(out.path(), &peers).expect("peers plot"));
        for plot in &plots {
            let svg = std::fs::read_to_string(out.path().join(plot)).expect("plot written");
            assert!(svg.starts_with("<svg"), "{plot}");
        }
        let report = Report {
            quick: true,
            seed: SEED,
            machine: machine(),
            ingest: Vec::new(),
            open_and_project: Vec::new(),
            projection_vs_filter: Vec::new(),
            planner: Vec::new(),
            mission: Some(mission),
            peers: Some(peers),
            cold_start: None,
            plots,
        };
        let md = summary::markdown(&report);
        assert!(md.contains("## Mission") && md.contains("## Peers"), "{md}");
        assert!(serde_json::to_string(&report).is_ok());
    }

    #[test]
    fn dates_are_civil() {
        let date = date_utc();
        assert_eq!(date.len(), "2026-12-15 04:13 UTC".len(), "{date}");
        assert!(date.starts_with("20"));
    }
}
