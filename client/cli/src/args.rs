//! The command line's grammar: every subcommand, its arguments and their help, as clap
//! derives them. What each one does is in [`crate::run`] and the modules it dispatches to.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use spade_model::{Layer, Scope, TaskMode};

use crate::{ingest, plan, remote};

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
        /// An irregular city (random streets: Level-0s in pieces, dead ends, bridges and
        /// underground passages, targets without poses) instead of the street grid.
        #[arg(long)]
        irregular: bool,
        /// Records (nodes and edges) per write batch; each batch is one revision and one flush.
        #[arg(long, default_value_t = ingest::DEFAULT_BATCH_RECORDS)]
        batch_records: usize,
        /// Print the statistics as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Import a scene graph file (Hydra's spark-dsg JSON, either encoding) into a store, as one
    /// session in durable batches; prints what became of every layer, the pose graph's pieces
    /// and the map's warnings.
    Import {
        /// Folder of the store (created if missing; it may already hold a map).
        #[arg(long, required_unless_present = "addr", conflicts_with = "addr")]
        db: Option<PathBuf>,
        /// Send the file to the server at this address instead (`Store.Import`); prints JSON.
        #[arg(long)]
        addr: Option<String>,
        /// How to reach the server (with --addr).
        #[command(flatten)]
        connect: Connect,
        /// The file's format.
        #[arg(long, value_enum, default_value_t = Format::SparkDsg)]
        format: Format,
        /// The session the batches are written in (default: `import <file name>`).
        #[arg(long)]
        session: Option<String>,
        /// Records (nodes and edges) per write batch; each batch is one revision and one flush.
        #[arg(long, default_value_t = ingest::DEFAULT_BATCH_RECORDS)]
        batch_records: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// The file.
        file: PathBuf,
    },
    /// Export a store as a scene graph file (spark-dsg 1.1.3 JSON).
    Export {
        /// Folder of the store.
        #[arg(long)]
        db: PathBuf,
        /// The file's format.
        #[arg(long, value_enum, default_value_t = Format::SparkDsg)]
        format: Format,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
        /// The file to write (replaced if it exists; written beside it first).
        out: PathBuf,
    },
    /// Print a store's statistics (of a running server's store with --addr).
    Stats {
        /// Folder of the store.
        #[arg(long, required_unless_present = "addr", conflicts_with = "addr")]
        db: Option<PathBuf>,
        /// Ask the server at this address instead (`127.0.0.1:50051`); prints JSON.
        #[arg(long)]
        addr: Option<String>,
        /// How to reach the server (with --addr).
        #[command(flatten)]
        connect: Connect,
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
        /// Only nodes with this exact name, or this original name (an imported node's name in
        /// its file, which the import made unique among its siblings).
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
        /// How to reach the server (with --addr).
        #[command(flatten)]
        connect: Connect,
        /// The robot's position and heading: x,y,z[,yaw] in metres and radians, map frame.
        #[arg(long, value_parser = plan::parse_start, allow_hyphen_values = true)]
        from: [f64; 4],
        /// The goal.
        goal: String,
        /// spade (exact and hierarchical), paper (the paper's walk: heuristic), flat (the whole
        /// original pose graph) or flat-subsampled (its traversable edges only).
        #[arg(long, default_value = "spade")]
        planner: spade_planner::PlannerKind,
        /// Also report this many next-best global routes (spade and paper only).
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
    /// Check every index against the primary data; with --scrub, first read back and check
    /// every record of every tree (damage is named by tree and key).
    Check {
        /// Folder of the store.
        #[arg(long)]
        db: PathBuf,
        /// Read every record first: pages' CRCs, values' decoding, the lineage's digests.
        #[arg(long)]
        scrub: bool,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// A scene graph file format of `import` and `export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// MIT-SPARK's spark-dsg JSON, as Hydra saves it.
    SparkDsg,
}

/// The subcommands of a running server (`spade serve`) and of the demo.
#[derive(Debug, Subcommand)]
pub enum ServiceCommand {
    /// Serve a store over gRPC (loopback by default) until SIGINT or SIGTERM.
    ///
    /// Another address than loopback needs TLS (--tls-cert, --tls-key) and client
    /// authentication (--tokens, or --tls-client-ca), unless --insecure is given. Tokens may
    /// also come inline from SPADE_TOKENS (`ROLE TOKEN` entries separated by `;`).
    Serve {
        /// Folder of the store (created empty if missing).
        #[arg(long)]
        db: Option<PathBuf>,
        /// Address to listen on; the default is loopback only.
        #[arg(long)]
        addr: Option<String>,
        /// A TOML config file (addr, db, [limits], [security], [operations]).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Serve Prometheus metrics at http://ADDR/metrics (plain HTTP, no authentication);
        /// wins over the config file's operations.metrics_addr.
        #[arg(long, value_name = "ADDR")]
        metrics_addr: Option<std::net::SocketAddr>,
        /// TLS and tokens (these win over the config file's [security]).
        #[command(flatten)]
        security: ServeSecurity,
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
        /// How to reach the server.
        #[command(flatten)]
        connect: Connect,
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
        /// How to reach the server.
        #[command(flatten)]
        connect: Connect,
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
        /// How to reach the server.
        #[command(flatten)]
        connect: Connect,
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
        /// How to reach the server.
        #[command(flatten)]
        connect: Connect,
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

/// How a command reaches a server: TLS and a bearer token.
#[derive(Debug, Clone, Default, Args)]
pub struct Connect {
    /// The bearer token sent with every call; better from SPADE_TOKEN than on the command line,
    /// where other users of the machine can see it.
    #[arg(long, env = "SPADE_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Speak TLS, trusting server certificates signed by this CA (PEM).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// The name the server's certificate must carry, if not the address's host.
    #[arg(long, value_name = "NAME", requires = "tls_ca")]
    pub tls_domain: Option<String>,
    /// A client certificate (PEM) for a server that asks for one (mutual TLS).
    #[arg(long, value_name = "FILE", requires_all = ["tls_ca", "tls_client_key"])]
    pub tls_client_cert: Option<PathBuf>,
    /// The client certificate's key (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_client_cert")]
    pub tls_client_key: Option<PathBuf>,
}

/// `spade serve`'s TLS and token flags.
#[derive(Debug, Clone, Default, Args)]
pub struct ServeSecurity {
    /// The server's certificate chain (PEM): the server speaks TLS only.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The server's private key (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Require client certificates signed by this CA (PEM): mutual TLS.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_client_ca: Option<PathBuf>,
    /// The bearer tokens, one `ROLE TOKEN` per line (roles: read, navigate, write, admin);
    /// re-read when the file changes.
    #[arg(long, value_name = "FILE")]
    pub tokens: Option<PathBuf>,
    /// Serve an address other than loopback without TLS or tokens (a network you trust).
    #[arg(long)]
    pub insecure: bool,
}

fn parse_mode(text: &str) -> Result<TaskMode, String> {
    TaskMode::ALL
        .into_iter()
        .find(|mode| mode.as_str() == text)
        .ok_or_else(|| {
            format!("unknown mode {text:?}: expected path_finding, anomaly_detection or scene_understanding")
        })
}

fn parse_layer(text: &str) -> Result<Layer, String> {
    Layer::from_name(text)
        .ok_or_else(|| format!("unknown layer {text:?}: expected target, level, pose or feature"))
}
