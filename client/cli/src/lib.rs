//! The `spade` command line: generate a city into an embedded store, inspect a store, plan
//! and simulate missions on it, and serve it (or ask a server) over gRPC.
//!
//! Every subcommand that reads a store needs one to exist: a missing folder is an error, never
//! a new empty store. Output is human-readable by default and one JSON document with `--json` (`simulate`: one
//! JSON record per line).
//!
//! [`args`] holds the grammar (clap); [`run`] dispatches each command to the module of its
//! group: [`generate`], [`inspect`] (stats, nodes, check), [`plan`], [`simulate`], [`serve`],
//! [`remote`] (the commands that talk to a server) and [`demo`].

use std::path::Path;

use anyhow::{Context, Result, bail};
use spade_model::NodeId;
use spade_sim::CityConfig;
use spade_storage::Store;

pub mod args;
pub mod demo;
pub mod generate;
pub mod ingest;
pub mod inspect;
pub mod interop;
pub mod plan;
pub mod progress;
pub mod remote;
pub mod serve;
pub mod simulate;

pub use args::{Cli, Command, ServiceCommand, TopCommand};
pub use inspect::{LayerCounts, ModeCounts, NodeJson, RelationCounts, StatsJson, find_nodes};

/// Logs to stderr: warnings and errors, sled's own silenced, unless `SPADE_LOG` says otherwise
/// (`SPADE_LOG=debug`). For the binaries, once, before anything logs.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("SPADE_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,sled=off")),
        )
        .with_writer(std::io::stderr)
        .init();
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
            irregular,
            batch_records,
            json,
        } => generate::run(
            &db,
            CityConfig {
                targets,
                seed,
                extra_edges,
            },
            irregular,
            batch_records,
            json,
        ),
        Command::Import {
            db,
            addr,
            connect,
            format: _,
            session,
            batch_records,
            json,
            file,
        } => match (addr, db) {
            (Some(addr), _) => remote::import(&connect.remote(addr)?, &file, session.as_deref()),
            (None, Some(db)) => {
                interop::import(&db, &file, session.as_deref(), batch_records, json)
            }
            (None, None) => bail!("give --db DIR or --addr HOST:PORT"),
        },
        Command::Export {
            db,
            format: _,
            json,
            out,
        } => interop::export(&open_existing(&db)?, &out, json),
        Command::Stats {
            db,
            addr,
            connect,
            json,
        } => match (addr, db) {
            (Some(addr), _) => remote::stats(&connect.remote(addr)?),
            (None, Some(db)) => inspect::print_stats(&open_existing(&db)?.stats()?, json),
            (None, None) => bail!("give --db DIR or --addr HOST:PORT"),
        },
        Command::Nodes {
            db,
            layer,
            parent,
            name,
            json,
        } => inspect::nodes(
            &open_existing(&db)?,
            layer,
            parent.map(NodeId),
            name.as_deref(),
            json,
        ),
        Command::Plan {
            db,
            addr,
            connect,
            from,
            goal,
            planner,
            alternatives,
            max_distance_m,
            json,
        } => {
            if let Some(addr) = addr {
                let request = plan::request(from, &goal, planner, alternatives, max_distance_m);
                return remote::plan(&connect.remote(addr)?, request, json);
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
        Command::Check { db, scrub, json } => inspect::check(&open_existing(&db)?, scrub, json),
    }
}

/// The checks of a command that writes into a store made if missing (`generate`, `import`):
/// batches of at least one record, and a folder (or nothing yet) at `db`.
///
/// # Errors
/// A zero batch size, or a path that is not a folder.
pub fn check_store_folder(db: &Path, batch_records: usize) -> Result<()> {
    if batch_records == 0 {
        bail!("--batch-records must be at least 1");
    }
    if db.exists() && !db.is_dir() {
        bail!("{} is not a folder", db.display());
    }
    Ok(())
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

/// Runs one service command.
///
/// # Errors
/// Anything that went wrong, with context.
pub fn run_service(command: ServiceCommand) -> Result<()> {
    match command {
        ServiceCommand::Serve {
            db,
            addr,
            config,
            metrics_addr,
            security,
        } => serve::serve(
            &serve::Sources {
                db: db.as_deref(),
                addr: addr.as_deref(),
                config_file: config.as_deref(),
                metrics_addr,
            },
            &security,
        ),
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
            connect,
            aabb,
            edge,
            radius_m,
            reason,
        } => remote::obstruct(&connect.remote(addr)?, aabb, edge, radius_m, &reason),
        ServiceCommand::Clear {
            addr,
            connect,
            aabb,
            edge,
            radius_m,
            reason,
        } => remote::clear(&connect.remote(addr)?, aabb, edge, radius_m, &reason),
        ServiceCommand::Subsample {
            addr,
            connect,
            scope,
            mode,
        } => remote::subsample(&connect.remote(addr)?, scope, mode),
        ServiceCommand::Navigate {
            addr,
            connect,
            from,
            goal,
            max_messages,
        } => remote::navigate(&connect.remote(addr)?, from, &goal, max_messages),
    }
}
