//! The `spade` command line: generate a city into an embedded store, inspect a store, plan
//! and simulate missions on it, and benchmark the storage layer.
//!
//! Every subcommand that reads a store needs one to exist: a missing folder is an error, never
//! a new empty store. Output is human-readable by default and one JSON document with `--json` (`simulate`: one
//! JSON record per line).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use serde::Serialize;
use spade_model::{Layer, Node, NodeId, Scope, TaskMode};
use spade_sim::{City, CityConfig};
use spade_storage::{Stats, Store};

pub mod bench;
pub mod demo;
pub mod ingest;
pub mod plan;
pub mod remote;
pub mod simulate;

/// SPADE: scene-graph storage and path planning for robots.
#[derive(Debug, Parser)]
#[command(name = "spade", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: TopCommand,
}

/// Every subcommand: the store's and the service's.
#[derive(Debug, Subcommand)]
pub enum TopCommand {
    /// A store's subcommands.
    #[command(flatten)]
    Store(Command),
    /// The service's subcommands.
    #[command(flatten)]
    Service(ServiceCommand),
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate a procedural city into a new embedded store, then print its statistics.
    Generate {
        /// Folder of the store; must not hold a map yet (created if missing).
        #[arg(long)]
        db: PathBuf,
        /// Number of inspection targets.
        #[arg(long, default_value_t = 100)]
        targets: usize,
        /// Seed of the city.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Non-traversable edges per traversable edge.
        #[arg(long, default_value_t = 2)]
        extra_edges: u32,
        /// Records (nodes and edges) per write batch; each batch is one revision and one flush.
        #[arg(long, default_value_t = ingest::DEFAULT_BATCH_RECORDS)]
        batch_records: usize,
        /// Print the statistics as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print a store's statistics (of a running server's store with --addr).
    Stats {
        /// Folder of the store.
        #[arg(long, required_unless_present = "addr", conflicts_with = "addr")]
        db: Option<PathBuf>,
        /// Ask the server at this address instead (`127.0.0.1:50051`); prints JSON.
        #[arg(long)]
        addr: Option<String>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// List nodes, sorted by id.
    Nodes {
        /// Folder of the store.
        #[arg(long)]
        db: PathBuf,
        /// Only nodes of this layer: target, level, pose or feature.
        #[arg(long, value_parser = parse_layer)]
        layer: Option<Layer>,
        /// Only children of this node id.
        #[arg(long)]
        parent: Option<u64>,
        /// Only nodes with this exact name.
        #[arg(long)]
        name: Option<String>,
        /// Print one JSON array.
        #[arg(long)]
        json: bool,
    },
    /// Plan a route for a robot at a position to a goal.
    ///
    /// Goals: `GoTo <target>`, `GoTo <level> of <target>`, `Inspect <feature or class> in
    /// <level> of <target>`, `Inspect <class>` (nearest instance), and ids as `#123`.
    Plan {
        /// Folder of the store.
        #[arg(long, required_unless_present = "addr", conflicts_with = "addr")]
        db: Option<PathBuf>,
        /// Ask the server at this address instead (`127.0.0.1:50051`).
        #[arg(long)]
        addr: Option<String>,
        /// The robot's position and heading: x,y,z[,yaw] in metres and radians, map frame.
        #[arg(long, value_parser = plan::parse_start, allow_hyphen_values = true)]
        from: [f64; 4],
        /// The goal.
        goal: String,
        /// spade (hierarchical), flat (the whole original pose graph) or flat-subsampled (its
        /// traversable edges only).
        #[arg(long, default_value = "spade")]
        planner: spade_planner::PlannerKind,
        /// Also report this many next-best global routes (spade only).
        #[arg(long, default_value_t = 0)]
        alternatives: usize,
        /// The farthest the robot may be from every pose, metres.
        #[arg(long, default_value_t = 10.0)]
        max_distance_m: f64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Simulate a robot on a mission through the store's city with hidden obstructions: one
    /// JSON record per planning event, then a summary.
    ///
    /// Status changes are durable writes to the store (the edges found Blocked stay so): run
    /// it on a copy of a store you want to keep.
    Simulate {
        /// Folder of the store.
        #[arg(long)]
        db: PathBuf,
        /// Goals: `GoTo` this many seeded targets in order.
        #[arg(long, default_value_t = 5)]
        goals: usize,
        /// Hidden obstructions across streets and around targets.
        #[arg(long, default_value_t = 10)]
        obstructions: usize,
        /// Seed of the start, the goals and the obstructions.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// spade (local-first cascade) or global (block the edge and replan the whole route
        /// over the entire graph).
        #[arg(long, default_value = "spade")]
        strategy: spade_sim::Strategy,
        /// One JSON record per event line, then the summary line.
        #[arg(long)]
        json: bool,
    },
    /// Check every index against the primary data.
    Check {
        /// Folder of the store.
        #[arg(long)]
        db: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Run the benchmarks: JSON on stdout; with --out, a results folder with tables and plots.
    Bench {
        /// Smaller cities and fewer repetitions, for checking that it runs.
        #[arg(long)]
        quick: bool,
        /// Which benchmarks.
        #[arg(long, value_enum, default_value = "all")]
        suite: bench::Suite,
        /// Results folder: report.json, summary.md, SVG plots (created if missing).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Folder for the benchmark stores (a temporary folder by default).
        #[arg(long)]
        work_dir: Option<PathBuf>,
    },
}

/// The subcommands of a running server (`spade serve`) and of the demo.
#[derive(Debug, Subcommand)]
pub enum ServiceCommand {
    /// Serve a store over gRPC (loopback by default) until SIGINT or SIGTERM.
    Serve {
        /// Folder of the store (created empty if missing).
        #[arg(long)]
        db: Option<PathBuf>,
        /// Address to listen on; the default is loopback only.
        #[arg(long)]
        addr: Option<String>,
        /// A TOML config file (addr, db, [limits]).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The demo: generate a city into an embedded store, serve it in-process, drive a robot's
    /// inspection mission with hidden obstructions over gRPC, print the live event log and a
    /// summary, and draw the city with the route travelled as SVG.
    Demo {
        /// Where to write the SVG.
        #[arg(long, default_value = "spade-demo.svg")]
        out: PathBuf,
        /// Inspection targets of the city.
        #[arg(long, default_value_t = 200)]
        targets: usize,
        /// Targets to inspect, in order.
        #[arg(long, default_value_t = 4)]
        goals: usize,
        /// Hidden obstructions across streets and around targets.
        #[arg(long, default_value_t = 60)]
        obstructions: usize,
        /// Seed of the city, the goals and the obstructions.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Keep the store in this folder (default: a temporary folder, removed at the end).
        #[arg(long)]
        db: Option<PathBuf>,
    },
    /// Report an obstacle box (edges it meets become Blocked), or mark one edge Blocked.
    Obstruct {
        /// The server.
        #[arg(long)]
        addr: String,
        /// min_x,min_y,min_z,max_x,max_y,max_z in metres, map frame.
        #[arg(long = "box", value_parser = remote::parse_box, allow_hyphen_values = true)]
        aabb: Option<spade_client::v1::Aabb>,
        /// A traversable edge id.
        #[arg(long)]
        edge: Option<u64>,
        /// The robot's radius the edges are swept with, metres.
        #[arg(long, default_value_t = 0.3)]
        radius_m: f64,
        /// Why (recorded with the status change).
        #[arg(long, default_value = "reported from the command line")]
        reason: String,
    },
    /// Report a region free again (Blocked edges crossing it become Traversable), or clear one
    /// edge.
    Clear {
        /// The server.
        #[arg(long)]
        addr: String,
        /// min_x,min_y,min_z,max_x,max_y,max_z in metres, map frame.
        #[arg(long = "box", value_parser = remote::parse_box, allow_hyphen_values = true)]
        aabb: Option<spade_client::v1::Aabb>,
        /// A traversable edge id.
        #[arg(long)]
        edge: Option<u64>,
        /// The robot's radius the edges are swept with, metres.
        #[arg(long, default_value_t = 0.3)]
        radius_m: f64,
        /// Why (recorded with the status change).
        #[arg(long, default_value = "cleared from the command line")]
        reason: String,
    },
    /// Print the subgraph one task mode needs of one local graph.
    Subsample {
        /// The server.
        #[arg(long)]
        addr: String,
        /// `global`, `within:<id>` or `between:<id>:<id>`.
        #[arg(long, default_value = "global")]
        scope: Scope,
        /// path_finding, anomaly_detection or scene_understanding.
        #[arg(long, default_value = "path_finding", value_parser = parse_mode)]
        mode: TaskMode,
    },
    /// Navigate to a goal on a server with a robot that walks the route pose by pose; one JSON
    /// line per message of the stream.
    Navigate {
        /// The server.
        #[arg(long)]
        addr: String,
        /// The robot's position and heading: x,y,z[,yaw].
        #[arg(long, value_parser = plan::parse_start, allow_hyphen_values = true)]
        from: [f64; 4],
        /// The goal.
        goal: String,
        /// Give up after this many messages.
        #[arg(long, default_value_t = 100_000)]
        max_messages: usize,
    },
}

fn parse_mode(text: &str) -> Result<TaskMode, String> {
    TaskMode::ALL
        .into_iter()
        .find(|mode| mode.as_str() == text)
        .ok_or_else(|| {
            format!("unknown mode {text:?}: expected path_finding, anomaly_detection or scene_understanding")
        })
}

/// Runs one service command.
///
/// # Errors
/// Anything that went wrong, with context.
pub fn run_service(command: ServiceCommand) -> Result<()> {
    match command {
        ServiceCommand::Serve { db, addr, config } => {
            remote::serve(db.as_deref(), addr.as_deref(), config.as_ref())
        }
        ServiceCommand::Demo {
            out,
            targets,
            goals,
            obstructions,
            seed,
            db,
        } => demo::run(&demo::DemoConfig {
            out,
            targets,
            goals,
            obstructions,
            seed,
            db,
        }),
        ServiceCommand::Obstruct {
            addr,
            aabb,
            edge,
            radius_m,
            reason,
        } => remote::obstruct(&addr, aabb, edge, radius_m, &reason),
        ServiceCommand::Clear {
            addr,
            aabb,
            edge,
            radius_m,
            reason,
        } => remote::clear(&addr, aabb, edge, radius_m, &reason),
        ServiceCommand::Subsample { addr, scope, mode } => remote::subsample(&addr, scope, mode),
        ServiceCommand::Navigate {
            addr,
            from,
            goal,
            max_messages,
        } => remote::navigate(&addr, from, &goal, max_messages),
    }
}

fn parse_layer(text: &str) -> Result<Layer, String> {
    Layer::from_name(text)
        .ok_or_else(|| format!("unknown layer {text:?}: expected target, level, pose or feature"))
}

/// Runs one command.
///
/// # Errors
/// Anything that went wrong, with context naming the store and the step.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        TopCommand::Store(command) => run_store(command),
        TopCommand::Service(command) => run_service(command),
    }
}

fn run_store(command: Command) -> Result<()> {
    match command {
        Command::Generate {
            db,
            targets,
            seed,
            extra_edges,
            batch_records,
            json,
        } => generate(
            &db,
            CityConfig {
                targets,
                seed,
                extra_edges,
            },
            batch_records,
            json,
        ),
        Command::Stats { db, addr, json } => match (addr, db) {
            (Some(addr), _) => remote::stats(&addr),
            (None, Some(db)) => print_stats(&open_existing(&db)?.stats()?, json),
            (None, None) => bail!("give --db DIR or --addr HOST:PORT"),
        },
        Command::Nodes {
            db,
            layer,
            parent,
            name,
            json,
        } => nodes(
            &open_existing(&db)?,
            layer,
            parent.map(NodeId),
            name.as_deref(),
            json,
        ),
        Command::Plan {
            db,
            addr,
            from,
            goal,
            planner,
            alternatives,
            max_distance_m,
            json,
        } => {
            if let Some(addr) = addr {
                let request = plan::request(from, &goal, planner, alternatives, max_distance_m);
                return remote::plan(&addr, request, json);
            }
            let Some(db) = db else {
                bail!("give --db DIR or --addr HOST:PORT");
            };
            let store = open_existing(&db)?;
            let options = spade_planner::PlanOptions {
                max_distance_m,
                alternatives,
                ..spade_planner::PlanOptions::default()
            };
            plan::run(&store, from, &goal, planner, &options, json)
        }
        Command::Simulate {
            db,
            goals,
            obstructions,
            seed,
            strategy,
            json,
        } => {
            let mut store = open_existing(&db)?;
            simulate::run(&mut store, goals, obstructions, seed, strategy, json)
        }
        Command::Check { db, json } => check(&open_existing(&db)?, json),
        Command::Bench {
            quick,
            suite,
            out,
            work_dir,
        } => bench::run(quick, suite, out.as_deref(), work_dir.as_deref()),
    }
}

/// Opens a store that must already exist, migrating it if needed.
///
/// # Errors
/// If there is no store at `db`, or it cannot be opened.
pub fn open_existing(db: &Path) -> Result<Store> {
    // sled keeps its configuration in `conf`: a folder without it holds no store.
    if !db.join("conf").is_file() {
        bail!("no SPADE store at {}", db.display());
    }
    spade_migrations::open(db).with_context(|| format!("cannot open store {}", db.display()))
}

fn generate(db: &Path, config: CityConfig, batch_records: usize, json: bool) -> Result<()> {
    if batch_records == 0 {
        bail!("--batch-records must be at least 1");
    }
    if db.exists() && !db.is_dir() {
        bail!("{} is not a folder", db.display());
    }
    let store = spade_migrations::open(db)
        .with_context(|| format!("cannot open store {}", db.display()))?;
    let revision = store.revision()?;
    if revision > 0 {
        bail!(
            "store {} already holds a map (revision {revision}); generate into an empty folder",
            db.display()
        );
    }
    let started = Instant::now();
    let city = City::generate(&config);
    let generated_s = started.elapsed().as_secs_f64();
    if !json {
        eprintln!(
            "generated {} targets: {} ({generated_s:.2} s)",
            config.targets,
            city.counts()
        );
    }
    let report = ingest::load_city(&store, &city, batch_records, &mut |done, total| {
        if !json && (done == total || done % (batch_records * 20) < batch_records) {
            eprintln!("  ingested {done} / {total} records");
        }
    })
    .with_context(|| format!("ingest into {} failed", db.display()))?;
    if !json {
        eprintln!(
            "ingested {} records in {} batches: {:.2} s, {:.0} records/s (durable)",
            report.records,
            report.batches,
            report.seconds,
            report.records_per_second()
        );
    }
    print_stats(&store.stats()?, json)?;
    // The first open after a bulk load replays sled's log; closing does it now, once, so the
    // next start of whoever opens the map is fast.
    let closing = Instant::now();
    store
        .close()
        .with_context(|| format!("cannot close store {}", db.display()))?;
    if !json {
        eprintln!(
            "closed the store ({:.2} s; its next open does not replay the ingest)",
            closing.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// `spade stats --json`.
#[derive(Debug, Serialize)]
pub struct StatsJson {
    /// Schema version.
    pub schema_version: u32,
    /// Last revision.
    pub revision: u64,
    /// Nodes per layer.
    pub nodes: LayerCounts,
    /// Edges per relation.
    pub edges: RelationCounts,
    /// Edges of the global Target graph per task mode.
    pub projected_global: ModeCounts,
}

/// Counts per layer.
#[derive(Debug, Serialize)]
pub struct LayerCounts {
    /// Targets.
    pub target: u64,
    /// Levels.
    pub level: u64,
    /// Poses.
    pub pose: u64,
    /// Features.
    pub feature: u64,
}

/// Counts per relation.
#[derive(Debug, Serialize)]
pub struct RelationCounts {
    /// Symbolic edges.
    pub symbolic: u64,
    /// Traversable edges.
    pub traversable: u64,
    /// Observational edges.
    pub observational: u64,
}

/// Counts per task mode.
#[derive(Debug, Serialize)]
pub struct ModeCounts {
    /// Path finding.
    pub path_finding: u64,
    /// Anomaly detection.
    pub anomaly_detection: u64,
    /// Scene understanding.
    pub scene_understanding: u64,
}

impl From<&Stats> for StatsJson {
    fn from(stats: &Stats) -> StatsJson {
        let counts = &stats.counts;
        let mode = |wanted: TaskMode| {
            stats
                .projected_global
                .iter()
                .find(|(mode, _)| *mode == wanted)
                .map_or(0, |(_, count)| *count)
        };
        StatsJson {
            schema_version: stats.schema_version,
            revision: stats.revision,
            nodes: LayerCounts {
                target: counts.nodes_in(Layer::Target),
                level: counts.nodes_in(Layer::Level),
                pose: counts.nodes_in(Layer::Pose),
                feature: counts.nodes_in(Layer::Feature),
            },
            edges: RelationCounts {
                symbolic: counts.edges_of(spade_model::RelationKind::Symbolic),
                traversable: counts.edges_of(spade_model::RelationKind::Traversable),
                observational: counts.edges_of(spade_model::RelationKind::Observational),
            },
            projected_global: ModeCounts {
                path_finding: mode(TaskMode::PathFinding),
                anomaly_detection: mode(TaskMode::AnomalyDetection),
                scene_understanding: mode(TaskMode::SceneUnderstanding),
            },
        }
    }
}

fn print_stats(stats: &Stats, json: bool) -> Result<()> {
    let view = StatsJson::from(stats);
    if json {
        println!("{}", serde_json::to_string_pretty(&view)?);
        return Ok(());
    }
    println!("schema version  {}", view.schema_version);
    println!("revision        {}", view.revision);
    println!(
        "nodes           {} targets, {} levels, {} poses, {} features",
        view.nodes.target, view.nodes.level, view.nodes.pose, view.nodes.feature
    );
    println!(
        "edges           {} traversable, {} observational, {} symbolic",
        view.edges.traversable, view.edges.observational, view.edges.symbolic
    );
    println!(
        "global graph    {} path-finding, {} anomaly-detection, {} scene-understanding edges",
        view.projected_global.path_finding,
        view.projected_global.anomaly_detection,
        view.projected_global.scene_understanding
    );
    Ok(())
}

/// One node in `spade nodes --json`.
#[derive(Debug, Serialize)]
pub struct NodeJson {
    /// Id.
    pub id: u64,
    /// Layer.
    pub layer: Layer,
    /// Parent id; null for targets.
    pub parent: Option<u64>,
    /// Name.
    pub name: String,
    /// Semantic class.
    pub class: String,
    /// Position, metres, map frame.
    pub position: [f64; 3],
}

impl From<&Node> for NodeJson {
    fn from(node: &Node) -> NodeJson {
        NodeJson {
            id: node.id.0,
            layer: node.layer(),
            parent: node.parent.map(|parent| parent.0),
            name: node.name.clone(),
            class: node.class.clone(),
            position: node.position,
        }
    }
}

/// The nodes matching every given filter, by id. Uses the children and name indexes when a
/// parent is given, else scans the nodes.
///
/// # Errors
/// If the store cannot be read, or `parent` does not exist.
pub fn find_nodes(
    store: &Store,
    layer: Option<Layer>,
    parent: Option<NodeId>,
    name: Option<&str>,
) -> Result<Vec<Node>> {
    let matches = |node: &Node| {
        layer.is_none_or(|layer| node.layer() == layer)
            && name.is_none_or(|name| node.name == name)
            && parent.is_none_or(|parent| node.parent == Some(parent))
    };
    let Some(parent) = parent else {
        let mut found = Vec::new();
        for node in store.nodes() {
            let node = node?;
            if matches(&node) {
                found.push(node);
            }
        }
        return Ok(found);
    };
    if store.node(parent)?.is_none() {
        bail!("--parent {parent}: no such node");
    }
    let scope = Scope::Within(parent);
    let ids = match name {
        Some(name) => store.child_by_name(scope, name)?.into_iter().collect(),
        None => store.children(scope)?,
    };
    let mut found = Vec::new();
    for id in ids {
        let node = store.node(id)?.with_context(|| {
            format!("index names node {id}, which is missing: run `spade check`")
        })?;
        if matches(&node) {
            found.push(node);
        }
    }
    Ok(found)
}

fn nodes(
    store: &Store,
    layer: Option<Layer>,
    parent: Option<NodeId>,
    name: Option<&str>,
    json: bool,
) -> Result<()> {
    let found = find_nodes(store, layer, parent, name)?;
    if json {
        let view: Vec<NodeJson> = found.iter().map(NodeJson::from).collect();
        println!("{}", serde_json::to_string_pretty(&view)?);
        return Ok(());
    }
    for node in &found {
        let [x, y, z] = node.position;
        println!(
            "{:>10}  {:<8} {:<24} {:<12} parent {:<10} ({x:.2}, {y:.2}, {z:.2})",
            node.id,
            node.layer().as_str(),
            node.name,
            node.class,
            node.parent
                .map_or("-".to_owned(), |parent| parent.to_string()),
        );
    }
    eprintln!("{} nodes", found.len());
    Ok(())
}

fn check(store: &Store, json: bool) -> Result<()> {
    let started = Instant::now();
    let report = store.check_consistency()?;
    let seconds = started.elapsed().as_secs_f64();
    if json {
        let view = serde_json::json!({
            "consistent": report.is_consistent(),
            "nodes": report.nodes,
            "edges": report.edges,
            "mismatches_per_index": report.mismatches_per_index,
            "problems": report.problems,
            "seconds": seconds,
        });
        println!("{}", serde_json::to_string_pretty(&view)?);
    } else {
        println!(
            "checked {} nodes and {} edges in {seconds:.2} s",
            report.nodes, report.edges
        );
        for (index, count) in &report.mismatches_per_index {
            println!("  {index:<12} {count} mismatches");
        }
        for problem in &report.problems {
            println!("  problem: {problem}");
        }
    }
    if !report.is_consistent() {
        bail!("store {} is inconsistent", store.path().display());
    }
    Ok(())
}
