//! The gRPC side of the suite: a SPADE server over the store (and, beside it, the bare
//! service), clients on connections of their own, and their request times.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use prost::Message;
use spade_cli::remote::{robot_pose, runtime};
use spade_client::{Client, v1};
use tonic::transport::Channel;

use super::queries::asked;
use super::{CLIENTS, COST_TOLERANCE_M, Reference, Samples, Sizes, bare};
use crate::stats::median;

/// Median encoded sizes of the queries' messages over gRPC, bytes.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct MessageBytes {
    /// `PlanRequest`.
    pub(super) request_p50: usize,
    /// `Route`.
    pub(super) route_p50: usize,
    /// `PlanResponse`.
    pub(super) response_p50: usize,
    /// The bare call's reply (0 without bare calls).
    pub(super) bare_reply: usize,
}

/// What was measured against the server.
pub(super) struct Served {
    /// Per number of clients: the plans (with the bare calls for one client, when measured),
    /// and the near-empty calls.
    pub(super) samples: Vec<(Samples, Samples)>,
    /// The median message sizes.
    pub(super) bytes: MessageBytes,
}

/// Serves the store at `dir` on `127.0.0.1:0` (with `plans_on_workers` as its limit), and,
/// `with_bare`, the bare service beside it; measures every number of clients against them;
/// then shuts the servers down (the SPADE server flushes and releases the store).
pub(super) fn serve_and_measure(
    dir: &Path,
    references: &[Reference],
    sizes: &Sizes,
    plans_on_workers: Option<usize>,
    with_bare: bool,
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
    let servers = Servers {
        server: &server_runtime,
        client: &client_runtime,
        addr,
    };
    let measured = servers.measure(references, sizes, with_bare);
    let _ = stop.send(());
    let served = server_runtime.block_on(server);
    let measured = measured?;
    served
        .context("the benchmark server panicked")?
        .context("the benchmark server failed")?;
    Ok(measured)
}

/// A running SPADE server and the runtimes of the servers and of the clients.
struct Servers<'a> {
    server: &'a tokio::runtime::Runtime,
    client: &'a tokio::runtime::Runtime,
    /// The SPADE server's address.
    addr: SocketAddr,
}

impl Servers<'_> {
    /// Connects the clients and warms them up, then (`with_bare`) starts the bare server with
    /// a reply of a Plan's size in the server's runtime, and measures every number of clients.
    fn measure(&self, references: &[Reference], sizes: &Sizes, with_bare: bool) -> Result<Served> {
        let (clients, mut bytes) = self
            .client
            .block_on(connect_and_warm(self.addr, references))?;
        let bare = if with_bare {
            let reply = bare::reply_of_len(bytes.response_p50);
            bytes.bare_reply = reply.encoded_len();
            Some(self.server.block_on(bare::serve(reply))?)
        } else {
            None
        };
        let samples = self.client.block_on(async {
            let yardstick = match &bare {
                Some(serving) => {
                    let mut client = bare::connect(serving.addr).await?;
                    let request = bare::request_of_len(bytes.request_p50);
                    // Warmed up as a Plan client is: a call per query.
                    for _ in references {
                        client.echo(request.clone()).await?;
                    }
                    Some((client, request))
                }
                None => None,
            };
            let mut samples = Vec::new();
            for &count in &CLIENTS {
                let beside = yardstick.clone().filter(|_| count == 1);
                let requests = sizes.requests(count);
                let plans = over_grpc(&clients[..count], references, requests, beside).await?;
                let empty = empty_calls(self.addr, count, requests).await?;
                samples.push((plans, empty));
            }
            anyhow::Ok(samples)
        });
        if let Some(serving) = bare {
            self.server.block_on(serving.stop())?;
        }
        Ok(Served {
            samples: samples?,
            bytes,
        })
    }
}

/// As many clients as the most measured, each on a connection of its own, that have each
/// planned every query once and checked its cost; with the median sizes of the messages.
async fn connect_and_warm(
    addr: SocketAddr,
    references: &[Reference],
) -> Result<(Vec<Client>, MessageBytes)> {
    let most = CLIENTS.iter().copied().max().unwrap_or(1);
    let mut clients = Vec::with_capacity(most);
    let mut request_bytes = Vec::new();
    let mut route_bytes = Vec::new();
    let mut response_bytes = Vec::new();
    for _ in 0..most {
        let mut client = Client::connect(&format!("http://{addr}"))
            .await
            .context("cannot connect to the benchmark server")?;
        for reference in references {
            let query = &reference.query;
            let request = v1::PlanRequest {
                start: Some(robot_pose(query.start)),
                goal: query.goal.clone(),
                ..v1::PlanRequest::default()
            };
            request_bytes.push(request.encoded_len());
            let response = client
                .plan_with(request)
                .await
                .with_context(|| format!("gRPC plan of {:?}", query.goal))?;
            let cost_m = response
                .route
                .as_ref()
                .map_or(f64::NAN, |route| route.cost_m);
            ensure!(
                (cost_m - reference.cost_m).abs() <= COST_TOLERANCE_M,
                "gRPC plan of {:?} costs {cost_m} m, in-process {} m",
                query.goal,
                reference.cost_m
            );
            route_bytes.push(response.route.as_ref().map_or(0, Message::encoded_len));
            response_bytes.push(response.encoded_len());
        }
        clients.push(client);
    }
    let bytes = MessageBytes {
        request_p50: median(&request_bytes).unwrap_or(0),
        route_p50: median(&route_bytes).unwrap_or(0),
        response_p50: median(&response_bytes).unwrap_or(0),
        bare_reply: 0,
    };
    Ok((clients, bytes))
}

/// A bare client and the request it sends.
type Yardstick = (bare::BareClient<Channel>, bare::EchoRequest);

/// Every client (its own connection) issuing `requests` plans back to back ([`asked`]), all at
/// once; with a `yardstick` (one client), a bare call after each Plan request.
async fn over_grpc(
    clients: &[Client],
    references: &[Reference],
    requests: usize,
    mut yardstick: Option<Yardstick>,
) -> Result<Samples> {
    let queries: Arc<Vec<(v1::RobotPose, String, u64)>> = Arc::new(
        references
            .iter()
            .map(|reference| {
                let query = &reference.query;
                (
                    robot_pose(query.start),
                    query.goal.clone(),
                    reference.nodes_settled,
                )
            })
            .collect(),
    );
    let start_line = Arc::new(tokio::sync::Barrier::new(clients.len() + 1));
    let mut tasks = Vec::with_capacity(clients.len());
    let count = clients.len();
    for (index, client) in clients.iter().enumerate() {
        let mut client = client.clone();
        let mut yardstick = yardstick.take();
        let queries = queries.clone();
        let start_line = start_line.clone();
        tasks.push(tokio::spawn(async move {
            start_line.wait().await;
            let mut times = ClientTimes::with_capacity(requests);
            for i in 0..requests {
                let (start, goal, nodes_settled) = &queries[asked(index, i, count, queries.len())];
                let started = Instant::now();
                let route = client.plan(*start, goal).await?;
                times.times.push(started.elapsed());
                let stats = route.stats.unwrap_or_default();
                times.server_plan.push(Duration::from_micros(stats.micros));
                times.reused += usize::from(stats.nodes_settled < *nodes_settled);
                if let Some((bare, request)) = &mut yardstick {
                    let started = Instant::now();
                    bare.echo(request.clone()).await?;
                    times.bare.push(started.elapsed());
                }
            }
            anyhow::Ok(times)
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
            let mut times = ClientTimes::with_capacity(requests);
            for _ in 0..requests {
                let started = Instant::now();
                client
                    .check(tonic_health::pb::HealthCheckRequest::default())
                    .await?;
                times.times.push(started.elapsed());
            }
            anyhow::Ok(times)
        }));
    }
    gather(&start_line, tasks).await
}

/// What one client task measured.
#[derive(Default)]
struct ClientTimes {
    /// Its request times.
    times: Vec<Duration>,
    /// The server's plan times, where the answers carry them.
    server_plan: Vec<Duration>,
    /// The bare calls, where it made them.
    bare: Vec<Duration>,
    /// Plans answered without a search.
    reused: usize,
}

impl ClientTimes {
    fn with_capacity(requests: usize) -> ClientTimes {
        ClientTimes {
            times: Vec::with_capacity(requests),
            ..ClientTimes::default()
        }
    }
}

/// Lets the client tasks (each waiting at `start_line` first) go at once and collects what
/// they measured, with the wall time from the start to the last answer.
async fn gather(
    start_line: &tokio::sync::Barrier,
    tasks: Vec<tokio::task::JoinHandle<Result<ClientTimes>>>,
) -> Result<Samples> {
    start_line.wait().await;
    let started = Instant::now();
    let mut samples = Samples::default();
    for task in tasks {
        let task = task.await.context("a client task panicked")??;
        samples.times.extend(task.times);
        samples.server_plan.extend(task.server_plan);
        samples.bare.extend(task.bare);
        samples.reused += task.reused;
    }
    samples.wall = started.elapsed();
    Ok(samples)
}
