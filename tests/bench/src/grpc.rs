//! The service benchmark (issues 5 and 14): `Plan` over gRPC on loopback vs. the same plan
//! in-process, and the time a Plan adds over gRPC as a ratio to a bare tonic unary call of as
//! many bytes (issue 14's goal: at most [`ADDED_OVER_BARE_GOAL`]).
//!
//! Per city size (K = 2 extra edges) the city is generated and loaded into a store in the work
//! folder with the ingest helpers, then, in one process:
//!
//! 1. **in-process, before**: the store opened, the pose index built, and a spade [`Planner`]
//!    per client (thread) planning the queries back to back over the [`Store`];
//! 2. **gRPC**: the store closed (the server holds sled's lock) and served by
//!    [`spade_server::serve`] on `127.0.0.1:0` in its own runtime; each client is its own
//!    [`spade_client::Client`] connection (real TCP over loopback) in a second runtime,
//!    planning back to back. With one client, each Plan request is followed by a **bare call**
//!    (`bare`): a unary call to a tiny service of this crate, served in the server's runtime
//!    with the server's settings, whose request is as long as the median encoded `PlanRequest`
//!    and whose prepared reply is as long as the median encoded `PlanResponse`; alternating,
//!    both see the same machine state. Then the same requests with every plan sent to the
//!    blocking pool (without bare calls);
//! 3. **in-process, after**: the store reopened and step 1 again, so that drift of the shared
//!    machine between the steps shows (the in-process figures pool both runs);
//! 4. **in-process, paced** (1 client): step 1 again, but the thread sleeps between two plans as
//!    long as the server's worker waited between two gRPC plans (the 1-client gRPC median minus
//!    the server's plan median). The plan on the server's worker has cost more than the
//!    back-to-back plan on a VM whose idle vCPUs halt; this run shows how much of that the
//!    idling costs by itself, without any gRPC. The goal is read against the back-to-back
//!    in-process figures.
//!
//! **Every timed plan is a search.** The exact planner answers a plan from a pose of its last
//! route to the same goal with the rest of that route, without searching; repeating a query
//! would time that reuse. So the queries are `queries::STARTS` x `queries::GOALS` distinct
//! cross-city `GoTo <target>` queries (south-west corner to north-east corner), none starting on
//! another's route to the same goal, and request `i` of client `c` of `n` asks query
//! `(i n + c) mod queries` (`queries::asked`): a query comes back only after all the others,
//! so a server planner's last route is practically never the next request's. The in-process
//! plans follow the same sequence, each after `Planner::forget_last_route`. An answer that
//! settled fewer nodes than its query's search is counted as a reuse (`*_plans_reused`, 0 when
//! every plan searched).
//!
//! Every client first plans every query once (warm-up: caches, connections, allocator), then
//! issues a fixed number of requests; the time of a request is the wall clock around the call
//! (`Client::plan`; `Planner::plan`). Throughput is the requests of all clients over the wall
//! time from the first request to the last answer.
//!
//! The gRPC time includes what the server does per request beyond the plan (the revision read,
//! the planner built over the current index, the route's conversion), the hand-off to the
//! blocking pool when the plan goes there, the HTTP/2 framing and protobuf coding on both sides,
//! and loopback TCP. A near-empty call (a health check, no hand-off) shows the transport's own
//! share; the bare call, the transport's cost for a Plan's bytes, with the fixed floor of a
//! halting VM (thread wake-ups) in it as in the Plan's added time.

use std::path::Path;
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use serde::Serialize;
use spade_cli::ingest::{DEFAULT_BATCH_RECORDS, load_city};
use spade_planner::{PlanOptions, Planner, PlannerKind, PoseIndex};
use spade_sim::{City, CityConfig};
use spade_storage::Store;

use crate::meta::Meta;
use crate::planner::Query;
use crate::stats::{Sorted, median, us};

mod bare;
mod queries;
mod served;
#[cfg(test)]
mod tests;

use queries::asked;
use served::{Served, serve_and_measure};

/// Extra non-traversable edges per traversable edge in every city of this suite.
const EXTRA_EDGES: u32 = 2;

/// The numbers of concurrent clients measured.
const CLIENTS: [usize; 2] = [1, 16];

/// Two plans of the same query must cost the same, whichever path they took (metres).
const COST_TOLERANCE_M: f64 = 1e-6;

/// Issue 14's goal: the time a Plan adds over loopback at most this many times a bare call of
/// as many bytes.
pub const ADDED_OVER_BARE_GOAL: f64 = 1.3;

/// Sizes of the run.
struct Sizes {
    targets: Vec<usize>,
    /// Requests measured with one client.
    requests_one_client: usize,
    /// Requests measured per client when several run at once.
    requests_per_client: usize,
}

impl Sizes {
    fn new(quick: bool) -> Sizes {
        if quick {
            Sizes {
                targets: vec![100],
                requests_one_client: 200,
                requests_per_client: 20,
            }
        } else {
            Sizes {
                targets: vec![1_000, 10_000],
                requests_one_client: 2_000,
                requests_per_client: 200,
            }
        }
    }

    /// Requests measured per client with `clients` at once.
    fn requests(&self, clients: usize) -> usize {
        if clients == 1 {
            self.requests_one_client
        } else {
            self.requests_per_client
        }
    }
}

/// One row of the table: one city size and number of clients, both paths.
#[derive(Debug, Serialize)]
pub struct GrpcRow {
    /// Targets in the city.
    pub targets: usize,
    /// Extra non-traversable edges per traversable edge.
    pub extra_edges: u32,
    /// Concurrent clients (gRPC: connections; in-process: threads with their own planner).
    pub clients: usize,
    /// Requests measured per path (gRPC; in-process before; in-process after).
    pub requests: usize,
    /// Distinct queries the requests cycle through (the module docs say why).
    pub queries: usize,
    /// gRPC: median request time, microseconds.
    pub grpc_p50_us: f64,
    /// gRPC: 99th percentile request time, microseconds.
    pub grpc_p99_us: f64,
    /// gRPC: plans answered per second over all clients (the bare calls' time left out).
    pub grpc_plans_per_s: f64,
    /// In-process, both runs pooled: median plan time, microseconds.
    pub in_process_p50_us: f64,
    /// In-process, both runs pooled: 99th percentile plan time, microseconds.
    pub in_process_p99_us: f64,
    /// In-process: plans per second over all threads, mean of the two runs.
    pub in_process_plans_per_s: f64,
    /// In-process before serving: median, microseconds.
    pub in_process_before_p50_us: f64,
    /// In-process after serving: median, microseconds.
    pub in_process_after_p50_us: f64,
    /// gRPC median minus in-process median, microseconds.
    pub overhead_p50_us: f64,
    /// In-process with the thread idle between plans as long as the server's worker was (1
    /// client only): median, microseconds.
    pub in_process_paced_p50_us: Option<f64>,
    /// gRPC median minus the paced in-process median, microseconds.
    pub overhead_vs_paced_p50_us: Option<f64>,
    /// gRPC: median of the plan's own time on the server, as its planner measured it (the
    /// route's `stats.micros`), microseconds: the rest of a request's time is the transport and
    /// the handler around the plan.
    pub server_plan_p50_us: f64,
    /// The transport alone: median of a near-empty call (`grpc.health.v1.Health/Check`,
    /// answered on the server's async worker), as many clients at once, each on a connection of
    /// its own, microseconds.
    pub empty_call_p50_us: f64,
    /// Median size of the encoded `Route` of the queries, bytes.
    pub route_bytes_p50: usize,
    /// The same gRPC requests with every plan sent to the blocking pool (`plans_on_workers =
    /// 0`, as before the fast path): median, microseconds.
    pub blocking_pool_p50_us: f64,
    /// With every plan on the blocking pool: plans per second over all clients.
    pub blocking_pool_plans_per_s: f64,
    /// Timed gRPC plans (on both servers) that settled fewer nodes than their query's search:
    /// answered from the rest of a server planner's last route. 0 when every one searched.
    pub grpc_plans_reused: usize,
    /// The same for the timed in-process plans (before, after, and paced for 1 client).
    pub in_process_plans_reused: usize,
    /// The time a Plan adds over loopback, issue 14's name for `overhead_p50_us`: the gRPC
    /// median minus the in-process median, microseconds.
    pub added_p50_us: f64,
    /// 1 client only: median of the bare unary call (`bench.bare.v1.Bare/Echo`, a request of
    /// `request_bytes_p50`, a reply of `bare_reply_bytes`), each after a Plan request,
    /// microseconds.
    pub bare_call_p50_us: Option<f64>,
    /// `added_p50_us / bare_call_p50_us`.
    pub added_over_bare: Option<f64>,
    /// Whether `added_over_bare` is at most [`ADDED_OVER_BARE_GOAL`].
    pub goal_met: Option<bool>,
    /// Median size of the encoded `PlanRequest`s of the queries, bytes.
    pub request_bytes_p50: usize,
    /// Median size of the encoded `PlanResponse`s of the queries, bytes.
    pub response_bytes_p50: usize,
    /// Size of the bare call's encoded reply, bytes: `response_bytes_p50`, but one byte less
    /// where no payload encodes to it exactly.
    pub bare_reply_bytes: usize,
}

/// The suite's JSON document (`grpc.json`).
#[derive(Debug, Serialize)]
pub struct GrpcReport {
    /// The run header (its `available_parallelism`: the hardware threads the server, the
    /// clients and the planners share).
    pub meta: Meta,
    /// Seed of every city.
    pub seed: u64,
    /// `grpc`.
    pub suite: &'static str,
    /// The most `added_over_bare` that meets issue 14's goal.
    pub added_over_bare_goal: f64,
    /// One row per city size and number of clients.
    pub grpc: Vec<GrpcRow>,
}

/// The request times of one measurement and its wall time.
#[derive(Default)]
struct Samples {
    times: Vec<Duration>,
    wall: Duration,
    /// gRPC plans: the plan's own time as the server's planner measured it (the route's
    /// `stats.micros`), one per request; empty for the other measurements.
    server_plan: Vec<Duration>,
    /// 1-client gRPC plans: the bare call after each Plan request; empty otherwise.
    bare: Vec<Duration>,
    /// Plans answered without a search (fewer nodes settled than their query's search).
    reused: usize,
}

impl Samples {
    /// Requests per second of the wall time, less that of the bare calls (made by one client,
    /// between its plans).
    fn plans_per_s(&self) -> f64 {
        let planning = self.wall.saturating_sub(self.bare.iter().sum());
        self.times.len() as f64 / planning.as_secs_f64().max(f64::MIN_POSITIVE)
    }
}

/// A query of the suite with what its search gives in-process: every answer must cost the
/// same, and one that settled fewer nodes did not search.
struct Reference {
    query: Query,
    cost_m: f64,
    nodes_settled: u64,
}

/// Runs the suite with its stores in `work` and returns its report.
///
/// # Errors
/// If a store cannot be written or read, the server fails, or a plan fails.
pub fn run(quick: bool, seed: u64, work: &Path) -> Result<GrpcReport> {
    let meta = Meta::now(quick);
    let sizes = Sizes::new(quick);
    let mut rows = Vec::new();
    for &targets in &sizes.targets {
        let config = CityConfig {
            targets,
            seed,
            extra_edges: EXTRA_EDGES,
        };
        rows.extend(bench_city(&config, &sizes, work)?);
    }
    Ok(GrpcReport {
        meta,
        seed,
        suite: "grpc",
        added_over_bare_goal: ADDED_OVER_BARE_GOAL,
        grpc: rows,
    })
}

fn bench_city(config: &CityConfig, sizes: &Sizes, work: &Path) -> Result<Vec<GrpcRow>> {
    let targets = config.targets;
    let dir = work.join(format!("grpc-{targets}"));
    if dir.exists() {
        std::fs::remove_dir_all(&dir)
            .with_context(|| format!("cannot remove {}", dir.display()))?;
    }
    let started = Instant::now();
    let queries = {
        let city = City::generate(config);
        let queries = queries::distinct_queries(&city)?;
        let store = spade_migrations::open(&dir)?;
        load_city(&store, &city, DEFAULT_BATCH_RECORDS, &mut |_, _| {})?;
        queries
    };
    eprintln!(
        "grpc {targets} targets: store generated in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    let measured = measure(&dir, queries, sizes)?;
    std::fs::remove_dir_all(&dir).ok();
    let rows = measured.rows(config);
    for row in &rows {
        print_row(row);
    }
    Ok(rows)
}

/// Every measurement of one city, in the order taken.
struct Measured {
    /// The distinct queries cycled through.
    queries: usize,
    /// In-process before serving, per number of clients.
    before: Vec<Samples>,
    /// Over gRPC, plans on the server's async workers where its limit allows (with the bare
    /// calls).
    served: Served,
    /// Over gRPC, every plan on the blocking pool.
    pooled_plans: Served,
    /// In-process after serving, per number of clients.
    after: Vec<Samples>,
    /// In-process, one client idling between plans as the server's worker did.
    paced: Samples,
}

/// Measures the store at `dir` with `queries` (those that start on another's route to the same
/// goal dropped): in-process, served twice, in-process again, then paced.
fn measure(dir: &Path, queries: Vec<Query>, sizes: &Sizes) -> Result<Measured> {
    let (before, references) = {
        let store = spade_migrations::open(dir)?;
        let index = Arc::new(PoseIndex::build(&store)?);
        let references = references(&store, &index, queries)?;
        let before = every_client(&store, &index, &references, sizes)?;
        (before, references)
    };
    let served = serve_and_measure(dir, &references, sizes, None, true)?;
    let pooled_plans = serve_and_measure(dir, &references, sizes, Some(0), false)?;
    let store = spade_migrations::open(dir)?;
    let index = Arc::new(PoseIndex::build(&store)?);
    let after = every_client(&store, &index, &references, sizes)?;
    let one_client = CLIENTS
        .iter()
        .position(|&clients| clients == 1)
        .and_then(|at| served.samples.get(at))
        .map(|(plans, _)| plans)
        .context("the suite measures one client")?;
    let idle = median(&one_client.times)
        .unwrap_or_default()
        .saturating_sub(median(&one_client.server_plan).unwrap_or_default());
    let paced = in_process(
        &store,
        &index,
        &references,
        1,
        sizes.requests(1),
        Some(idle),
    )?;
    Ok(Measured {
        queries: references.len(),
        before,
        served,
        pooled_plans,
        after,
        paced,
    })
}

/// [`in_process`] back to back with every number of clients.
fn every_client(
    store: &Store,
    index: &Arc<PoseIndex>,
    references: &[Reference],
    sizes: &Sizes,
) -> Result<Vec<Samples>> {
    CLIENTS
        .iter()
        .map(|&clients| {
            in_process(
                store,
                index,
                references,
                clients,
                sizes.requests(clients),
                None,
            )
        })
        .collect()
}

/// The median of `samples` in microseconds (0 without samples).
fn p50_us(samples: &[Duration]) -> f64 {
    us(median(samples).unwrap_or_default())
}

impl Measured {
    /// One row per number of clients.
    fn rows(self, config: &CityConfig) -> Vec<GrpcRow> {
        let bytes = self.served.bytes;
        let paced = &self.paced;
        let mut rows = Vec::new();
        for ((((clients, (grpc, empty)), (pool, _)), before), after) in CLIENTS
            .iter()
            .zip(self.served.samples)
            .zip(self.pooled_plans.samples)
            .zip(self.before)
            .zip(self.after)
        {
            let pooled: Sorted<Duration> =
                before.times.iter().chain(&after.times).copied().collect();
            let grpc_times = Sorted::from_slice(&grpc.times);
            let at = |sorted: &Sorted<Duration>, percent| {
                us(sorted.percentile(percent).unwrap_or_default())
            };
            let paced = (*clients == 1).then_some(paced);
            let paced_p50_us = paced.map(|paced| p50_us(&paced.times));
            let added_p50_us = at(&grpc_times, 50) - at(&pooled, 50);
            let bare_call_p50_us = (!grpc.bare.is_empty()).then(|| p50_us(&grpc.bare));
            let added_over_bare = bare_call_p50_us
                .filter(|bare| *bare > 0.0)
                .map(|bare| added_p50_us / bare);
            rows.push(GrpcRow {
                targets: config.targets,
                extra_edges: config.extra_edges,
                clients: *clients,
                requests: grpc.times.len(),
                queries: self.queries,
                grpc_p50_us: at(&grpc_times, 50),
                grpc_p99_us: at(&grpc_times, 99),
                grpc_plans_per_s: grpc.plans_per_s(),
                in_process_p50_us: at(&pooled, 50),
                in_process_p99_us: at(&pooled, 99),
                in_process_plans_per_s: (before.plans_per_s() + after.plans_per_s()) / 2.0,
                in_process_before_p50_us: p50_us(&before.times),
                in_process_after_p50_us: p50_us(&after.times),
                overhead_p50_us: added_p50_us,
                in_process_paced_p50_us: paced_p50_us,
                overhead_vs_paced_p50_us: paced_p50_us.map(|paced| at(&grpc_times, 50) - paced),
                server_plan_p50_us: p50_us(&grpc.server_plan),
                empty_call_p50_us: p50_us(&empty.times),
                route_bytes_p50: bytes.route_p50,
                blocking_pool_p50_us: p50_us(&pool.times),
                blocking_pool_plans_per_s: pool.plans_per_s(),
                grpc_plans_reused: grpc.reused + pool.reused,
                in_process_plans_reused: before.reused
                    + after.reused
                    + paced.map_or(0, |paced| paced.reused),
                added_p50_us,
                bare_call_p50_us,
                added_over_bare,
                goal_met: added_over_bare.map(|ratio| ratio <= ADDED_OVER_BARE_GOAL),
                request_bytes_p50: bytes.request_p50,
                response_bytes_p50: bytes.response_p50,
                bare_reply_bytes: bytes.bare_reply,
            });
        }
        rows
    }
}

fn print_row(row: &GrpcRow) {
    let or_dash = |value: Option<f64>, unit: &str| {
        value.map_or("-".to_owned(), |value| format!("{value:.2}{unit}"))
    };
    eprintln!(
        "grpc {} targets, {} clients, {} queries: p50 {:.0} us (in-process {:.0}), \
         added {:.0} us (over the paced in-process plan: {}), plan on the server {:.0} us, \
         {:.0} plans/s; bare call of the same bytes {} (added / bare: {}, goal met: {}); \
         empty call {:.0} us; route {} bytes, response {} bytes; plans on the blocking pool: \
         p50 {:.0} us, {:.0} plans/s; plans reused: gRPC {}, in-process {}",
        row.targets,
        row.clients,
        row.queries,
        row.grpc_p50_us,
        row.in_process_p50_us,
        row.added_p50_us,
        or_dash(row.overhead_vs_paced_p50_us, " us"),
        row.server_plan_p50_us,
        row.grpc_plans_per_s,
        or_dash(row.bare_call_p50_us, " us"),
        or_dash(row.added_over_bare, ""),
        row.goal_met.map_or("-".to_owned(), |met| met.to_string()),
        row.empty_call_p50_us,
        row.route_bytes_p50,
        row.response_bytes_p50,
        row.blocking_pool_p50_us,
        row.blocking_pool_plans_per_s,
        row.grpc_plans_reused,
        row.in_process_plans_reused
    );
}

/// Plans each of `queries` in-process with a new spade planner (so a search) and keeps those
/// that start on no other's route to the same goal, with their cost and nodes settled: the
/// gRPC answers must match.
fn references(
    store: &Store,
    index: &Arc<PoseIndex>,
    queries: Vec<Query>,
) -> Result<Vec<Reference>> {
    let options = PlanOptions::default();
    let routes = queries
        .iter()
        .map(|query| {
            let mut planner = Planner::with_index(store, index.clone(), PlannerKind::Spade)?;
            planner
                .plan(store, query.start, &query.goal, &options)
                .with_context(|| format!("in-process plan of {:?}", query.goal))
        })
        .collect::<Result<Vec<_>>>()?;
    let references: Vec<Reference> = queries::off_each_others_routes(queries, routes)
        .into_iter()
        .map(|(query, route)| Reference {
            query,
            cost_m: route.cost_m,
            nodes_settled: route.touched().nodes_settled,
        })
        .collect();
    ensure!(!references.is_empty(), "no queries");
    Ok(references)
}

/// `clients` threads, each with its own spade planner over `store`, each planning every query
/// once and then `requests` of them ([`asked`]), each after forgetting its last route: back to
/// back, or each after sleeping `idle_between`.
fn in_process(
    store: &Store,
    index: &Arc<PoseIndex>,
    references: &[Reference],
    clients: usize,
    requests: usize,
    idle_between: Option<Duration>,
) -> Result<Samples> {
    let options = PlanOptions::default();
    let start_line = Barrier::new(clients + 1);
    let (per_thread, wall) = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..clients)
            .map(|client| {
                let start_line = &start_line;
                let options = &options;
                scope.spawn(move || -> Result<(Vec<Duration>, usize)> {
                    let warmed = warm_planner(store, index, references, options);
                    // Reach the start line even after a failure, or the others wait forever.
                    start_line.wait();
                    let mut planner = warmed?;
                    let mut times = Vec::with_capacity(requests);
                    let mut reused = 0;
                    for i in 0..requests {
                        let reference = &references[asked(client, i, clients, references.len())];
                        let query = &reference.query;
                        if let Some(idle) = idle_between {
                            std::thread::sleep(idle);
                        }
                        planner.forget_last_route();
                        let started = Instant::now();
                        let route = planner.plan(store, query.start, &query.goal, options)?;
                        times.push(started.elapsed());
                        reused +=
                            usize::from(route.touched().nodes_settled < reference.nodes_settled);
                    }
                    Ok((times, reused))
                })
            })
            .collect();
        start_line.wait();
        let started = Instant::now();
        let per_thread: Vec<_> = workers
            .into_iter()
            .map(|worker| {
                worker
                    .join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a planning thread panicked")))
            })
            .collect();
        (per_thread, started.elapsed())
    });
    let mut samples = Samples {
        times: Vec::with_capacity(clients * requests),
        wall,
        ..Samples::default()
    };
    for thread in per_thread {
        let (times, reused) = thread?;
        samples.times.extend(times);
        samples.reused += reused;
    }
    Ok(samples)
}

/// A spade planner over `store` that has planned every query once.
fn warm_planner(
    store: &Store,
    index: &Arc<PoseIndex>,
    references: &[Reference],
    options: &PlanOptions,
) -> Result<Planner> {
    let mut planner = Planner::with_index(store, index.clone(), PlannerKind::Spade)?;
    for reference in references {
        let query = &reference.query;
        planner.plan(store, query.start, &query.goal, options)?;
    }
    Ok(planner)
}
