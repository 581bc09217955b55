//! The load and soak benchmark (issue 15, item 9): 32 clients mixing plans, navigation
//! streams, queries and writes ([`clients`] has the mix) for 10 minutes against the 1,000-target
//! city, served by `spade serve` in a process of its own ([`server`]).
//!
//! The city (K = 2, seed [`crate::SEED`]) is generated and loaded into a store in the work
//! folder; the server opens it and announces its gRPC and metrics ports. Every client then runs
//! its mix until the deadline. Every 5 s the server's resident memory (VmRSS) and open file
//! descriptors are read from `/proc`; the metrics endpoint is scraped before the load and after
//! it. The report gives, per rpc, the calls, the rate, the client's p50, p99 and maximum, the
//! answers by code, and the server's own count and mean latency for the same calls (the
//! endpoint's deltas); the errors other than the deliberate ones (which must be 0); the
//! server's memory and descriptors at the start, the end and at most. `--quick`: 100 targets,
//! 3 s.

mod clients;
mod server;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use spade_cli::ingest::{DEFAULT_BATCH_RECORDS, load_city};
use spade_sim::{City, CityConfig};

use crate::meta::Meta;
use crate::stats::Sorted;
use clients::{ClientLog, MapView, run_client};
pub(crate) use server::scrape;
pub use server::{Resources, serve_child};
use server::{Scrape, ServerProcess};

/// Concurrent clients.
pub const CLIENTS: u64 = 32;

/// How often the server's resources are read.
const SAMPLE_EVERY: Duration = Duration::from_secs(5);

/// Sizes of the run.
struct Sizes {
    targets: usize,
    seconds: u64,
}

impl Sizes {
    fn new(quick: bool) -> Sizes {
        if quick {
            Sizes {
                targets: 100,
                seconds: 3,
            }
        } else {
            Sizes {
                targets: 1_000,
                seconds: 600,
            }
        }
    }
}

/// One rpc's figures.
#[derive(Debug, Serialize)]
pub struct RpcRow {
    /// The rpc, as the server's metrics label it (or a navigation's exchanges).
    pub rpc: String,
    /// Calls answered.
    pub calls: u64,
    /// Calls per second over the run.
    pub per_s: f64,
    /// Client-side median, microseconds.
    pub p50_us: u64,
    /// Client-side 99th percentile, microseconds.
    pub p99_us: u64,
    /// Client-side maximum, microseconds.
    pub max_us: u64,
    /// Answers by code (the deliberate errors apart).
    pub codes: BTreeMap<String, u64>,
    /// The first message of each code that was not OK.
    pub examples: BTreeMap<String, String>,
    /// The server's count of the same calls, all codes (from its metrics endpoint); `None` for
    /// what the server does not count as a call (a navigation's exchanges).
    pub server_calls: Option<f64>,
    /// The server's mean latency of those calls, microseconds.
    pub server_mean_us: Option<f64>,
}

/// The suite's JSON document (`soak.json`).
#[derive(Debug, Serialize)]
pub struct SoakReport {
    /// Where and how it ran.
    pub meta: Meta,
    /// Targets in the city.
    pub targets: usize,
    /// Concurrent clients.
    pub clients: u64,
    /// Seconds the load ran.
    pub seconds: f64,
    /// Calls answered, all rpcs (a navigation counts once, its exchanges apart).
    pub calls: u64,
    /// Calls per second.
    pub calls_per_s: f64,
    /// Navigations run to their cancel.
    pub navigations: u64,
    /// Plans to a target that does not exist, answered NOT_FOUND as meant.
    pub deliberate_errors: u64,
    /// Every other answer that was not OK: must be 0.
    pub unexpected_errors: u64,
    /// Whether the server counted exactly the calls the clients made, per rpc.
    pub server_counts_match: bool,
    /// Per rpc.
    pub rpcs: Vec<RpcRow>,
    /// The server's resources at the start, then every 5 s, then at the end.
    pub resources: Vec<Resources>,
    /// The server's store size at the end, bytes (from its metrics).
    pub store_bytes_end: Option<f64>,
}

/// Runs the soak in `work`.
///
/// # Errors
/// If the store cannot be written, the server does not start or stop, or a client cannot
/// connect.
pub fn run(quick: bool, work: &Path) -> Result<SoakReport> {
    let meta = Meta::now(quick);
    let sizes = Sizes::new(quick);
    let dir = work.join(format!("soak-{}", sizes.targets));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("cannot clear {}", dir.display()))?;
    }
    let city = City::generate(&CityConfig {
        targets: sizes.targets,
        seed: crate::SEED,
        extra_edges: 2,
    });
    {
        let store = spade_migrations::open(&dir)?;
        load_city(&store, &city, DEFAULT_BATCH_RECORDS, &mut |_, _| {})?;
        store.close()?;
    }
    let map = Arc::new(MapView::of(&city, CLIENTS as usize));
    let server = ServerProcess::start(&dir)?;
    eprintln!(
        "soak: {} targets served on {}, metrics on {}; {CLIENTS} clients for {} s",
        sizes.targets, server.addr, server.metrics, sizes.seconds
    );
    let runtime = spade_cli::remote::runtime()?;
    let (logs, resources, before, after, took) = runtime.block_on(load(&server, map, &sizes))?;
    server.stop()?;
    std::fs::remove_dir_all(&dir).ok();
    Ok(report(
        meta, &sizes, &logs, resources, &before, &after, took,
    ))
}

/// The load: every client until the deadline, the server's resources read meanwhile, the
/// metrics scraped before and after.
async fn load(
    server: &ServerProcess,
    map: Arc<MapView>,
    sizes: &Sizes,
) -> Result<(Vec<ClientLog>, Vec<Resources>, Scrape, Scrape, Duration)> {
    let before = scrape(server.metrics).await?;
    let started = Instant::now();
    let until = started + Duration::from_secs(sizes.seconds);
    let url = format!("http://{}", server.addr);
    let tasks: Vec<_> = (0..CLIENTS)
        .map(|index| tokio::spawn(run_client(url.clone(), index, map.clone(), until)))
        .collect();
    let mut resources = vec![server.resources(Duration::ZERO)];
    while Instant::now() < until {
        let left = until.saturating_duration_since(Instant::now());
        tokio::time::sleep(left.min(SAMPLE_EVERY)).await;
        resources.push(server.resources(started.elapsed()));
    }
    let mut logs = Vec::new();
    for task in tasks {
        logs.push(task.await.context("a client task failed")??);
    }
    let took = started.elapsed();
    resources.push(server.resources(took));
    let after = scrape(server.metrics).await?;
    Ok((logs, resources, before, after, took))
}

/// The report of the clients' `logs` and the server's figures.
fn report(
    meta: Meta,
    sizes: &Sizes,
    logs: &[ClientLog],
    resources: Vec<Resources>,
    before: &Scrape,
    after: &Scrape,
    took: Duration,
) -> SoakReport {
    let seconds = took.as_secs_f64();
    let mut times: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    let mut codes: BTreeMap<&str, BTreeMap<String, u64>> = BTreeMap::new();
    let mut examples: BTreeMap<&str, BTreeMap<String, String>> = BTreeMap::new();
    for log in logs {
        for (rpc, samples) in &log.times_us {
            times.entry(rpc).or_default().extend(samples);
        }
        for ((rpc, code), message) in &log.examples {
            examples
                .entry(rpc)
                .or_default()
                .entry((*code).to_owned())
                .or_insert_with(|| message.clone());
        }
        for ((rpc, code), count) in &log.codes {
            *codes
                .entry(rpc)
                .or_default()
                .entry((*code).to_owned())
                .or_default() += count;
        }
    }
    let delta = |rpc: &str,
                 of: &BTreeMap<(String, String), f64>,
                 base: &BTreeMap<(String, String), f64>| {
        let sum = |map: &BTreeMap<(String, String), f64>| -> f64 {
            map.iter()
                .filter(|((method, _), _)| method == rpc)
                .map(|(_, value)| value)
                .sum()
        };
        sum(of) - sum(base)
    };
    let rows: Vec<RpcRow> = times
        .iter()
        .map(|(rpc, samples)| {
            let sorted = Sorted::from_slice(samples);
            let calls = samples.len() as u64;
            let served = rpc.starts_with("spade.v1.");
            let server_calls = served.then(|| delta(rpc, &after.calls, &before.calls));
            let server_seconds = served.then(|| delta(rpc, &after.seconds, &before.seconds));
            RpcRow {
                rpc: (*rpc).to_owned(),
                calls,
                per_s: calls as f64 / seconds,
                p50_us: sorted.median().unwrap_or(0),
                p99_us: sorted.percentile(99).unwrap_or(0),
                max_us: sorted.max().unwrap_or(0),
                codes: codes.remove(rpc).unwrap_or_default(),
                examples: examples.remove(rpc).unwrap_or_default(),
                server_calls,
                server_mean_us: server_calls
                    .zip(server_seconds)
                    .filter(|(calls, _)| *calls > 0.0)
                    .map(|(calls, seconds)| seconds / calls * 1e6),
            }
        })
        .collect();
    let unexpected_errors = rows
        .iter()
        .flat_map(|row| row.codes.iter())
        .filter(|(code, _)| code.as_str() != "OK" && !code.ends_with("(deliberate)"))
        .map(|(_, count)| count)
        .sum();
    let server_counts_match = rows.iter().all(|row| {
        row.server_calls
            .is_none_or(|server| server == row.calls as f64)
    });
    let calls = rows
        .iter()
        .filter(|row| row.server_calls.is_some())
        .map(|row| row.calls)
        .sum();
    SoakReport {
        meta,
        targets: sizes.targets,
        clients: CLIENTS,
        seconds,
        calls,
        calls_per_s: calls as f64 / seconds,
        navigations: logs.iter().map(|log| log.navigations).sum(),
        deliberate_errors: logs.iter().map(|log| log.deliberate).sum(),
        unexpected_errors,
        server_counts_match,
        rpcs: rows,
        resources,
        store_bytes_end: after.plain.get("spade_store_size_bytes").copied(),
    }
}
