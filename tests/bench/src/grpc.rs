//! The service benchmark (issue 5): `Plan` over gRPC on loopback vs. the same plan in-process.
//!
//! Per city size (K = 2 extra edges) the city is generated and loaded into a store in the work
//! folder with the ingest helpers, then, in one process:
//!
//! 1. **in-process, before**: the store opened, the pose index built, and a spade [`Planner`]
//!    per client (thread) planning the queries back to back over the [`Store`];
//! 2. **gRPC**: the store closed (the server holds sled's lock) and served by
//!    [`spade_server::serve`] on `127.0.0.1:0` in its own runtime; each client is its own
//!    [`Client`] connection (real TCP over loopback) in a second runtime, planning back to back;
//! 3. **in-process, after**: the store reopened and step 1 again, so that drift of the shared
//!    machine between the steps shows (the in-process figures pool both runs);
//! 4. **in-process, paced** (1 client): step 1 again, but the thread sleeps between two plans as
//!    long as the server's worker waited between two gRPC plans (the 1-client gRPC median minus
//!    the server's plan median). The plan on the server's worker has cost 1.2-2 times the
//!    back-to-back plan on this VM, whose idle vCPUs halt; this run shows how much of that the
//!    idling costs by itself, without any gRPC. The goal is read against the back-to-back
//!    figures.
//!
//! Queries are the planner suite's cross-city `GoTo <target>` queries, request `i` of client `c`
//! asking query `(c + i) mod n`. Every client first plans every query once (warm-up: caches,
//! connections, allocator), then issues a fixed number of requests; the time of a request is the
//! wall clock around the call (`Client::plan`; `Planner::plan`). Throughput is the requests of
//! all clients over the wall time from the first request to the last answer.
//!
//! The gRPC time includes what the server does per request beyond the plan (the revision read,
//! the planner built over the current index, the route's conversion), the hand-off to the
//! blocking pool when the plan goes there, the HTTP/2 framing and protobuf coding on both sides,
//! and loopback TCP. A near-empty call (a health check, no hand-off) shows the transport's own
//! share.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use serde::Serialize;
use spade_cli::ingest::{DEFAULT_BATCH_RECORDS, load_city};
use spade_cli::remote::{robot_pose, runtime};
use spade_client::Client;
use spade_planner::{PlanOptions, Planner, PlannerKind, PoseIndex};
use spade_sim::{City, CityConfig};
use spade_storage::Store;

use crate::meta::Meta;
use crate::planner::{Query, cross_city_queries};
use crate::stats::{Sorted, median, us};

/// Extra non-traversable edges per traversable edge in every city of this suite.
const EXTRA_EDGES: u32 = 2;

/// The numbers of concurrent clients measured.
const CLIENTS: [usize; 2] = [1, 16];

/// Two plans of the same query must cost the same, whichever path they took (metres).
const COST_TOLERANCE_M: f64 = 1e-6;

/// Sizes of the run.
struct Sizes {
    targets: Vec<usize>,
    queries: usize,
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
                queries: 5,
                requests_one_client: 200,
                requests_per_client: 20,
            }
        } else {
            Sizes {
                targets: vec![1_000, 10_000],
                queries: 15,
                requests_one_client: 2_000,
                requests_per_client: 200,
            }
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
    /// gRPC: median request time, microseconds.
    pub grpc_p50_us: f64,
    /// gRPC: 99th percentile request time, microseconds.
    pub grpc_p99_us: f64,
    /// gRPC: plans answered per second over all clients.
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
    /// One row per city size and number of clients.
    pub grpc: Vec<GrpcRow>,
}

/// The request times of one measurement and its wall time.
struct Samples {
    times: Vec<Duration>,
    wall: Duration,
    /// gRPC plans: the plan's own time as the server's planner measured it (the route's
    /// `stats.micros`), one per request; empty for the other measurements.
    server_plan: Vec<Duration>,
}

impl Samples {
    fn plans_per_s(&self) -> f64 {
        self.times.len() as f64 / self.wall.as_secs_f64().max(f64::MIN_POSITIVE)
    }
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
        let queries = cross_city_queries(&city, sizes.queries)?;
        let store = spade_migrations::open(&dir)?;
        load_city(&store, &city, DEFAULT_BATCH_RECORDS, &mut |_, _| {})?;
        queries
    };
    ensure!(!queries.is_empty(), "no queries");
    eprintln!(
        "grpc {targets} targets: store generated in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    let measured = measure(&dir, &queries, sizes)?;
    std::fs::remove_dir_all(&dir).ok();
    let rows = measured.rows(config);
    for row in &rows {
        print_row(row);
    }
    Ok(rows)
}

/// Every measurement of one city, in the order taken.
struct Measured {
    /// In-process before serving, per number of clients.
    before: Vec<Samples>,
    /// Over gRPC, plans on the server's async workers where its limit allows.
    served: Served,
    /// Over gRPC, every plan on the blocking pool.
    pooled_plans: Served,
    /// In-process after serving, per number of clients.
    after: Vec<Samples>,
    /// In-process, one client idling between plans as the server's worker did.
    paced: Samples,
}

/// Measures the store at `dir`: in-process, served twice, in-process again, then paced.
fn measure(dir: &Path, queries: &[Query], sizes: &Sizes) -> Result<Measured> {
    let requests = |clients: usize| {
        if clients == 1 {
            sizes.requests_one_client
        } else {
            sizes.requests_per_client
        }
    };
    let (before, costs) = {
        let store = spade_migrations::open(dir)?;
        let index = Arc::new(PoseIndex::build(&store)?);
        let costs = reference_costs(&store, &index, queries)?;
        let before = CLIENTS
            .iter()
            .map(|&clients| in_process(&store, &index, queries, clients, requests(clients), None))
            .collect::<Result<Vec<_>>>()?;
        (before, costs)
    };
    let served = serve_and_measure(dir, queries, &costs, &requests, None)?;
    let pooled_plans = serve_and_measure(dir, queries, &costs, &requests, Some(0))?;
    let store = spade_migrations::open(dir)?;
    let index = Arc::new(PoseIndex::build(&store)?);
    let after = CLIENTS
        .iter()
        .map(|&clients| in_process(&store, &index, queries, clients, requests(clients), None))
        .collect::<Result<Vec<_>>>()?;
    let one_client = CLIENTS
        .iter()
        .position(|&clients| clients == 1)
        .and_then(|at| served.samples.get(at))
        .map(|(plans, _)| plans)
        .context("the suite measures one client")?;
    let idle = median(&one_client.times)
        .unwrap_or_default()
        .saturating_sub(median(&one_client.server_plan).unwrap_or_default());
    let paced = in_process(&store, &index, queries, 1, requests(1), Some(idle))?;
    Ok(Measured {
        before,
        served,
        pooled_plans,
        after,
        paced,
    })
}

/// The median of `samples` in microseconds (0 without samples).
fn p50_us(samples: &[Duration]) -> f64 {
    us(median(samples).unwrap_or_default())
}

impl Measured {
    /// One row per number of clients.
    fn rows(self, config: &CityConfig) -> Vec<GrpcRow> {
        let route_bytes_p50 = self.served.route_bytes_p50;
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
            let paced_p50_us = (*clients == 1).then(|| p50_us(&paced.times));
            rows.push(GrpcRow {
                targets: config.targets,
                extra_edges: config.extra_edges,
                clients: *clients,
                requests: grpc.times.len(),
                grpc_p50_us: at(&grpc_times, 50),
                grpc_p99_us: at(&grpc_times, 99),
                grpc_plans_per_s: grpc.plans_per_s(),
                in_process_p50_us: at(&pooled, 50),
                in_process_p99_us: at(&pooled, 99),
                in_process_plans_per_s: (before.plans_per_s() + after.plans_per_s()) / 2.0,
                in_process_before_p50_us: p50_us(&before.times),
                in_process_after_p50_us: p50_us(&after.times),
                overhead_p50_us: at(&grpc_times, 50) - at(&pooled, 50),
                in_process_paced_p50_us: paced_p50_us,
                overhead_vs_paced_p50_us: paced_p50_us.map(|paced| at(&grpc_times, 50) - paced),
                server_plan_p50_us: p50_us(&grpc.server_plan),
                empty_call_p50_us: p50_us(&empty.times),
                route_bytes_p50,
                blocking_pool_p50_us: p50_us(&pool.times),
                blocking_pool_plans_per_s: pool.plans_per_s(),
            });
        }
        rows
    }
}

fn print_row(row: &GrpcRow) {
    eprintln!(
        "grpc {} targets, {} clients: p50 {:.0} us (in-process {:.0}), \
         overhead {:.0} us (over the paced in-process plan: {}), plan on the server {:.0} us, \
         {:.0} plans/s; empty call {:.0} us; route {} bytes; plans on the blocking pool: \
         p50 {:.0} us, {:.0} plans/s",
        row.targets,
        row.clients,
        row.grpc_p50_us,
        row.in_process_p50_us,
        row.overhead_p50_us,
        row.overhead_vs_paced_p50_us
            .map_or("-".to_owned(), |overhead| format!("{overhead:.0} us")),
        row.server_plan_p50_us,
        row.grpc_plans_per_s,
        row.empty_call_p50_us,
        row.route_bytes_p50,
        row.blocking_pool_p50_us,
        row.blocking_pool_plans_per_s
    );
}

/// The cost of each query's route, planned in-process: the gRPC answers must match.
fn reference_costs(store: &Store, index: &Arc<PoseIndex>, queries: &[Query]) -> Result<Vec<f64>> {
    let mut planner = Planner::with_index(store, index.clone(), PlannerKind::Spade)?;
    let options = PlanOptions::default();
    queries
        .iter()
        .map(|query| {
            let route = planner
                .plan(store, query.start, &query.goal, &options)
                .with_context(|| format!("in-process plan of {:?}", query.goal))?;
            Ok(route.cost_m)
        })
        .collect()
}

/// `clients` threads, each with its own spade planner over `store`, each planning every query
/// once and then `requests` of them: back to back, or each after sleeping `idle_between`.
fn in_process(
    store: &Store,
    index: &Arc<PoseIndex>,
    queries: &[Query],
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
                scope.spawn(move || -> Result<Vec<Duration>> {
                    let warmed = warm_planner(store, index, queries, options);
                    // Reach the start line even after a failure, or the others wait forever.
                    start_line.wait();
                    let mut planner = warmed?;
                    let mut times = Vec::with_capacity(requests);
                    for i in 0..requests {
                        let query = &queries[(client + i) % queries.len()];
                        if let Some(idle) = idle_between {
                            std::thread::sleep(idle);
                        }
                        let started = Instant::now();
                        planner.plan(store, query.start, &query.goal, options)?;
                        times.push(started.elapsed());
                    }
                    Ok(times)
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
    let mut times = Vec::with_capacity(clients * requests);
    for thread_times in per_thread {
        times.extend(thread_times?);
    }
    Ok(Samples {
        times,
        wall,
        server_plan: Vec::new(),
    })
}

/// A spade planner over `store` that has planned every query once.
fn warm_planner(
    store: &Store,
    index: &Arc<PoseIndex>,
    queries: &[Query],
    options: &PlanOptions,
) -> Result<Planner> {
    let mut planner = Planner::with_index(store, index.clone(), PlannerKind::Spade)?;
    for query in queries {
        planner.plan(store, query.start, &query.goal, options)?;
    }
    Ok(planner)
}

/// What was measured against the server.
struct Served {
    /// Per number of clients: the plans, and the near-empty calls.
    samples: Vec<(Samples, Samples)>,
    route_bytes_p50: usize,
}

/// Serves the store at `dir` on `127.0.0.1:0` (with `plans_on_workers` as its limit) and
/// measures every number of clients against it; then shuts the server down (it flushes and
/// releases the store).
fn serve_and_measure(
    dir: &Path,
    queries: &[Query],
    costs: &[f64],
    requests: &impl Fn(usize) -> usize,
    plans_on_workers: Option<usize>,
) -> Result<Served> {
    // The server in a runtime of its own, as `spade serve` runs it; the clients in another.
    let server_runtime = runtime()?;
    let client_runtime = runtime()?;
    let listener = server_runtime
        .block_on(tokio::net::TcpListener::bind(SocketAddr::from((
            [127, 0, 0, 1],
            0,
        ))))
        .context("cannot listen on 127.0.0.1")?;
    let addr = listener.local_addr()?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let mut config = spade_server::Config::new(dir);
    config.limits.plans_on_workers = plans_on_workers;
    let server = server_runtime.spawn(spade_server::serve(config, listener, async {
        let _ = stopped.await;
    }));

    let measured = client_runtime.block_on(async {
        let most = CLIENTS.iter().copied().max().unwrap_or(1);
        let mut clients = Vec::with_capacity(most);
        for _ in 0..most {
            clients.push(
                Client::connect(&format!("http://{addr}"))
                    .await
                    .context("cannot connect to the benchmark server")?,
            );
        }
        // Warm-up, and the check that the service plans what the planner plans.
        let mut route_bytes = Vec::new();
        for client in &mut clients {
            for (query, cost_m) in queries.iter().zip(costs) {
                let route = client
                    .plan(robot_pose(query.start), &query.goal)
                    .await
                    .with_context(|| format!("gRPC plan of {:?}", query.goal))?;
                ensure!(
                    (route.cost_m - cost_m).abs() <= COST_TOLERANCE_M,
                    "gRPC plan of {:?} costs {} m, in-process {} m",
                    query.goal,
                    route.cost_m,
                    cost_m
                );
                route_bytes.push(prost::Message::encoded_len(&route));
            }
        }
        let mut samples = Vec::new();
        for &count in &CLIENTS {
            let plans = over_grpc(&clients[..count], queries, requests(count)).await?;
            let empty = empty_calls(addr, count, requests(count)).await?;
            samples.push((plans, empty));
        }
        anyhow::Ok(Served {
            samples,
            route_bytes_p50: median(&route_bytes).unwrap_or(0),
        })
    });
    let _ = stop.send(());
    let served = server_runtime.block_on(server);
    let measured = measured?;
    served
        .context("the benchmark server panicked")?
        .context("the benchmark server failed")?;
    Ok(measured)
}

/// Every client (its own connection) issuing `requests` plans back to back, all at once.
async fn over_grpc(clients: &[Client], queries: &[Query], requests: usize) -> Result<Samples> {
    let queries: Arc<Vec<(spade_client::v1::RobotPose, String)>> = Arc::new(
        queries
            .iter()
            .map(|query| (robot_pose(query.start), query.goal.clone()))
            .collect(),
    );
    let start_line = Arc::new(tokio::sync::Barrier::new(clients.len() + 1));
    let mut tasks = Vec::with_capacity(clients.len());
    for (index, client) in clients.iter().enumerate() {
        let mut client = client.clone();
        let queries = queries.clone();
        let start_line = start_line.clone();
        tasks.push(tokio::spawn(async move {
            start_line.wait().await;
            let mut times = Vec::with_capacity(requests);
            let mut server_plan = Vec::with_capacity(requests);
            for i in 0..requests {
                let (start, goal) = &queries[(index + i) % queries.len()];
                let started = Instant::now();
                let route = client.plan(*start, goal).await?;
                times.push(started.elapsed());
                server_plan.push(Duration::from_micros(
                    route.stats.map_or(0, |stats| stats.micros),
                ));
            }
            anyhow::Ok((times, server_plan))
        }));
    }
    gather(&start_line, tasks).await
}

/// `clients` connections each issuing `requests` health checks back to back, all at once: what
/// the transport and the runtimes cost without a plan or a hand-off to the blocking pool.
async fn empty_calls(addr: SocketAddr, clients: usize, requests: usize) -> Result<Samples> {
    let start_line = Arc::new(tokio::sync::Barrier::new(clients + 1));
    let mut tasks = Vec::with_capacity(clients);
    for _ in 0..clients {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))?
            .connect()
            .await
            .context("cannot connect to the benchmark server")?;
        let mut client = tonic_health::pb::health_client::HealthClient::new(channel);
        let start_line = start_line.clone();
        tasks.push(tokio::spawn(async move {
            start_line.wait().await;
            let mut times = Vec::with_capacity(requests);
            for _ in 0..requests {
                let started = Instant::now();
                client
                    .check(tonic_health::pb::HealthCheckRequest::default())
                    .await?;
                times.push(started.elapsed());
            }
            anyhow::Ok((times, Vec::new()))
        }));
    }
    gather(&start_line, tasks).await
}

/// What one client task measured: its request times, and the server's plan times where the
/// answers carry them.
type ClientTimes = (Vec<Duration>, Vec<Duration>);

/// Lets the client tasks (each waiting at `start_line` first) go at once and collects their
/// request times (and the server's plan times, where the task has them), with the wall time
/// from the start to the last answer.
async fn gather(
    start_line: &tokio::sync::Barrier,
    tasks: Vec<tokio::task::JoinHandle<Result<ClientTimes>>>,
) -> Result<Samples> {
    start_line.wait().await;
    let started = Instant::now();
    let mut times = Vec::new();
    let mut server_plan = Vec::new();
    for task in tasks {
        let (task_times, task_plans) = task.await.context("a client task panicked")??;
        times.extend(task_times);
        server_plan.extend(task_plans);
    }
    Ok(Samples {
        times,
        wall: started.elapsed(),
        server_plan,
    })
}
