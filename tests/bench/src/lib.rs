//! `spade-bench`: SPADE's benchmark suites, a binary of their own (never linked into `spade`).
//! One command runs every suite:
//!
//! ```sh
//! cargo run --release -p spade-bench -- --suite all [--quick] --out DIR
//! ```
//!
//! It prints one JSON document on stdout, `{"report": .., "replanning": .., "grpc": ..,
//! "soak": .., "mapping": .., "import": ..}` (the keys of the suites that ran), and with `--out DIR`
//! writes a results folder:
//! `report.json` and `summary.md` (the markdown tables) of the suites storage to cold, their SVG
//! plots, `raw/` (per-step data of the mission, not for committing), `replanning.json`,
//! `grpc.json`, `soak.json`, `mapping.json` and `import.json`. Each
//! JSON document starts with the same run header ([`meta::Meta`]: machine, commit, date,
//! command).
//!
//! * **storage** ([`storage`]): durable ingest rate of generated cities (records/s, every batch
//!   flushed), by city size and by batch size; a fresh open of the largest store, then the
//!   global path-finding projection; one local graph and the global graph projected through the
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
//! * **replanning** ([`replanning`]): spade's local-first cascade vs. the global strategy on
//!   missions with hidden obstructions.
//! * **grpc** ([`grpc`]): `Plan` over gRPC on loopback vs. in-process.
//! * **soak** ([`soak`]): 32 clients mixing plans, navigations, queries and writes for 10
//!   minutes against `spade serve` in a process of its own: latency per rpc, errors by code,
//!   the server's memory and file descriptors, its metrics endpoint's counts.
//! * **mapping** ([`mapping`]): plan throughput of 8 clients while a writer adds a feature (or
//!   a pose) every 100 ms, against none.
//! * **import** ([`import`]): a generated spark-dsg file of about a million elements imported,
//!   file to durable, and the share of parsing, mapping and the store.
//!
//! Warm-up: every query runs once before it is timed. Timings are medians ([`stats`]) over
//! repetitions in one process; ratios compare figures from the same run. Only `--release`
//! builds give meaningful numbers.
//!
//! The suites stay suites rather than `benches/` of the crates they time: each compares
//! several crates (or other libraries) on the same inputs in one run, and its ratios are only
//! meaningful between figures of that run.

pub mod cold;
pub mod files;
pub mod grpc;
pub mod import;
pub mod kernel;
pub mod mapping;
pub mod meta;
pub mod mission;
pub mod peers;
pub mod planner;
pub mod plot;
pub mod replanning;
pub mod report;
pub mod soak;
pub mod stats;
pub mod storage;
pub mod summary;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Serialize;

/// The seed of every generated city of the suites storage to cold and grpc.
pub const SEED: u64 = 42;

/// SPADE's benchmark suites: one JSON document on stdout; with --out, a results folder with
/// the JSON reports, tables and plots.
#[derive(Debug, clap::Parser)]
#[command(name = "spade-bench", version)]
pub struct Args {
    /// Smaller cities and fewer repetitions, for checking that it runs.
    #[arg(long)]
    pub quick: bool,
    /// Which benchmarks.
    #[arg(long, value_enum, default_value = "all")]
    pub suite: Suite,
    /// Results folder: report.json, summary.md, SVG plots, replanning.json, grpc.json (created
    /// if missing).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder for the benchmark stores (a temporary folder by default).
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
    /// Internal to the cold suite: this process is one cold-start measurement of the store at
    /// `--work-dir`.
    #[arg(long, value_enum, hide = true)]
    pub cold_child: Option<cold::GraphSource>,
    /// Internal to the soak suite: this process is the server, `spade serve` over the store at
    /// this folder on loopback ports the system picks.
    #[arg(long, value_name = "DIR", hide = true)]
    pub soak_server: Option<PathBuf>,
}

/// Which benchmarks run.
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
    /// Spade vs. the global strategy on missions with obstructions.
    Replanning,
    /// `Plan` over gRPC on loopback vs. in-process.
    Grpc,
    /// 32 clients mixing every kind of call for 10 minutes against `spade serve`.
    Soak,
    /// Plan throughput while a writer adds a feature (or a pose) every 100 ms.
    Mapping,
    /// A generated spark-dsg file of about a million elements imported, file to durable.
    Import,
    /// Every suite, in the order above.
    All,
}

impl Suite {
    /// Whether `self` runs `part`.
    pub fn runs(self, part: Suite) -> bool {
        self == part || self == Suite::All
    }

    /// Whether `self` runs one of the suites of `report.json`.
    fn runs_report(self) -> bool {
        report::SUITES.iter().any(|&part| self.runs(part))
    }
}

/// What a run prints on stdout: the document of each suite that ran.
#[derive(Debug, Default, Serialize)]
struct Documents {
    #[serde(skip_serializing_if = "Option::is_none")]
    report: Option<report::Report>,
    #[serde(skip_serializing_if = "Option::is_none")]
    replanning: Option<replanning::ReplanningReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    grpc: Option<grpc::GrpcReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    soak: Option<soak::SoakReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    mapping: Option<mapping::MappingReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    import: Option<import::ImportBench>,
}

/// Runs the suites `args` names (or, with `--cold-child`, one cold-start measurement), prints
/// their JSON documents and with `--out` writes the results folder.
///
/// # Errors
/// If a store cannot be written or read, a benchmark fails its own checks (peers that
/// disagree on an optimal cost), or the results folder cannot be written.
pub fn run(args: &Args) -> Result<()> {
    if let Some(source) = args.cold_child {
        let dir = args
            .work_dir
            .as_deref()
            .context("--cold-child needs --work-dir <store>")?;
        return cold::child(dir, source);
    }
    if let Some(dir) = &args.soak_server {
        return soak::serve_child(dir);
    }
    if cfg!(debug_assertions) {
        eprintln!(
            "spade-bench: this is a debug build; run `cargo run --release -p spade-bench -- ...` for real figures"
        );
    }
    let temp = tempfile::tempdir().context("cannot create a temporary folder")?;
    let work: PathBuf = args
        .work_dir
        .clone()
        .unwrap_or_else(|| temp.path().to_owned());
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    let out = args.out.as_deref();
    if let Some(out) = out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    }
    let mut documents = Documents::default();
    if args.suite.runs_report() {
        documents.report = Some(report::run(args.quick, args.suite, &work, out)?);
    }
    if args.suite.runs(Suite::Replanning) {
        let replanning = replanning::run(args.quick, &work)?;
        write_json(out, "replanning.json", &replanning)?;
        documents.replanning = Some(replanning);
    }
    if args.suite.runs(Suite::Grpc) {
        let grpc = grpc::run(args.quick, SEED, &work)?;
        write_json(out, "grpc.json", &grpc)?;
        documents.grpc = Some(grpc);
    }
    if args.suite.runs(Suite::Soak) {
        let soak = soak::run(args.quick, &work)?;
        write_json(out, "soak.json", &soak)?;
        documents.soak = Some(soak);
    }
    if args.suite.runs(Suite::Mapping) {
        let mapping = mapping::run(args.quick, &work)?;
        write_json(out, "mapping.json", &mapping)?;
        documents.mapping = Some(mapping);
    }
    if args.suite.runs(Suite::Import) {
        let import = import::run(args.quick, &work)?;
        write_json(out, "import.json", &import)?;
        documents.import = Some(import);
    }
    println!("{}", serde_json::to_string_pretty(&documents)?);
    if let Some(out) = out {
        eprintln!("spade-bench: results in {}", out.display());
    }
    Ok(())
}

/// Writes `value` as pretty JSON to `out/name`; nothing without `out`.
///
/// # Errors
/// If the file cannot be written.
pub fn write_json<T: Serialize>(out: Option<&Path>, name: &str, value: &T) -> Result<()> {
    let Some(out) = out else {
        return Ok(());
    };
    let path = out.join(name);
    std::fs::write(&path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("cannot write {}", path.display()))
}
