//! Planning while the map is written (issue 17, item 5): plan throughput of 8 clients over gRPC
//! with no writer, with a writer adding one feature every 100 ms (a mapping session reporting
//! what it saw), and with one adding one pose every 100 ms.
//!
//! Per city size (K = 2, seed [`crate::SEED`]), the store is loaded and served by
//! [`spade_server::serve`] in a runtime of its own; the clients (each on a connection of its
//! own) and the writer run in another. Each phase runs [`Sizes::seconds`] after a warm-up plan
//! per client: every client plans back to back from a random pose to a random target (`GoTo`),
//! and the writer, when there is one, sends its batch every 100 ms. The phases run in the order
//! none, feature, pose, none: the phase without a writer is measured first and last, and the
//! shares are against the mean of the two, so that a server warming up (or a machine whose load
//! drifts) does not pass for a writer's cost. The goal is the feature phase's plans per second
//! at least 80 % of that: a feature batch must not make the next plans rebuild the planner's
//! index. Pose batches are not rebuilds either since the index keeps a delta of poses.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use spade_cli::ingest::{DEFAULT_BATCH_RECORDS, load_city};
use spade_client::{Client, v1};
use spade_model::{Layer, Node, NodeId};
use spade_proto::convert::node_to_wire;
use spade_sim::{City, CityConfig};

use crate::meta::Meta;
use crate::stats::Sorted;

/// Planning clients.
const CLIENTS: usize = 8;
/// How often the writer writes.
const WRITE_EVERY: Duration = Duration::from_millis(100);
/// Issue 17's goal: plans per second with the feature writer at least this share of those
/// without a writer.
pub const GOAL_SHARE: f64 = 0.8;

/// Sizes of the run.
struct Sizes {
    targets: Vec<usize>,
    seconds: u64,
}

impl Sizes {
    fn new(quick: bool) -> Sizes {
        if quick {
            Sizes {
                targets: vec![100],
                seconds: 2,
            }
        } else {
            Sizes {
                targets: vec![1_000, 10_000],
                seconds: 20,
            }
        }
    }
}

/// What the writer writes in a phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Writer {
    /// No writer.
    None,
    /// One new feature under a random pose per batch.
    Feature,
    /// One new pose in a random level per batch.
    Pose,
}

/// One phase's figures.
#[derive(Debug, Serialize)]
pub struct Phase {
    /// Targets in the city.
    pub targets: usize,
    /// What was written.
    pub writer: Writer,
    /// Plans answered.
    pub plans: usize,
    /// Plans per second over all clients.
    pub plans_per_s: f64,
    /// Plan time p50, microseconds.
    pub p50_us: u64,
    /// Plan time p99, microseconds.
    pub p99_us: u64,
    /// Batches the writer committed.
    pub batches: usize,
    /// Plans per second as a share of the mean of the same city's two phases without a writer.
    pub share_of_no_writer: f64,
    /// Times the server brought the planner's index up to date by applying a batch's changes
    /// (its metric `spade_cache_total{cache="pose_index",outcome="patched"}`), and by a rebuild.
    pub index_patched: f64,
    /// See `index_patched`.
    pub index_rebuilt: f64,
}

/// The suite's JSON document (`mapping.json`).
#[derive(Debug, Serialize)]
pub struct MappingReport {
    /// Where and how it ran.
    pub meta: Meta,
    /// Planning clients.
    pub clients: usize,
    /// Seconds per phase.
    pub seconds: u64,
    /// Per city size, the phases in the order run: no writer, the feature writer, the pose
    /// writer, no writer again.
    pub phases: Vec<Phase>,
    /// Whether every feature phase kept [`GOAL_SHARE`] of its city's plans per second.
    pub goal_met: bool,
}

/// Runs the suite in `work`.
///
/// # Errors
/// If a store cannot be written or served, or a call fails.
pub fn run(quick: bool, work: &Path) -> Result<MappingReport> {
    let meta = Meta::now(quick);
    let sizes = Sizes::new(quick);
    let mut phases = Vec::new();
    for &targets in &sizes.targets {
        let dir = work.join(format!("mapping-{targets}"));
        if dir.exists() {
            std::fs::remove_dir_all(&dir)?;
        }
        let city = City::generate(&CityConfig {
            targets,
            seed: crate::SEED,
            extra_edges: 2,
        });
        {
            let store = spade_migrations::open(&dir)?;
            load_city(&store, &city, DEFAULT_BATCH_RECORDS, &mut |_, _| {})?;
            store.close()?;
        }
        let measured = serve_and_measure(&dir, &Arc::new(city), sizes.seconds)?;
        let without: Vec<f64> = measured
            .iter()
            .filter(|phase| phase.writer == Writer::None)
            .map(|phase| phase.plans_per_s)
            .collect();
        let base = without.iter().sum::<f64>() / without.len() as f64;
        for mut phase in measured {
            phase.targets = targets;
            phase.share_of_no_writer = phase.plans_per_s / base;
            eprintln!(
                "mapping {targets} targets, writer {:?}: {:.0} plans/s ({:.2} of none), p50 {} us, {} batches, index patched {} rebuilt {}",
                phase.writer,
                phase.plans_per_s,
                phase.share_of_no_writer,
                phase.p50_us,
                phase.batches,
                phase.index_patched,
                phase.index_rebuilt
            );
            phases.push(phase);
        }
        std::fs::remove_dir_all(&dir).ok();
    }
    let goal_met = phases
        .iter()
        .filter(|phase| phase.writer == Writer::Feature)
        .all(|phase| phase.share_of_no_writer >= GOAL_SHARE);
    Ok(MappingReport {
        meta,
        clients: CLIENTS,
        seconds: sizes.seconds,
        phases,
        goal_met,
    })
}

/// Serves the store at `dir` and runs the three phases against it.
fn serve_and_measure(dir: &Path, city: &Arc<City>, seconds: u64) -> Result<Vec<Phase>> {
    let server_runtime = spade_cli::remote::runtime()?;
    let client_runtime = spade_cli::remote::runtime()?;
    let listener = server_runtime
        .block_on(tokio::net::TcpListener::bind(SocketAddr::from((
            [127, 0, 0, 1],
            0,
        ))))
        .context("cannot listen on 127.0.0.1")?;
    let addr = listener.local_addr()?;
    let metrics = server_runtime
        .block_on(tokio::net::TcpListener::bind(SocketAddr::from((
            [127, 0, 0, 1],
            0,
        ))))
        .context("cannot listen on 127.0.0.1")?;
    let metrics_addr = metrics.local_addr()?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let config = spade_server::Config::new(dir);
    let server = server_runtime.spawn(async move {
        spade_server::Server::open(config)
            .await?
            .with_metrics(metrics)
            .serve(listener, async {
                let _ = stopped.await;
            })
            .await
    });
    let url = format!("http://{addr}");
    let phases = client_runtime.block_on(async {
        let mut phases = Vec::new();
        let mut next_id = city.nodes.len() as u64 + 1;
        for writer in [Writer::None, Writer::Feature, Writer::Pose, Writer::None] {
            let before = index_updates(metrics_addr).await?;
            let mut measured = phase(&url, city, writer, seconds, &mut next_id).await?;
            let after = index_updates(metrics_addr).await?;
            (measured.index_patched, measured.index_rebuilt) =
                (after.0 - before.0, after.1 - before.1);
            phases.push(measured);
        }
        anyhow::Ok(phases)
    });
    let _ = stop.send(());
    server_runtime
        .block_on(server)
        .context("the benchmark server panicked")?
        .context("the benchmark server failed")?;
    phases
}

/// One phase: the clients plan for `seconds` while `writer` writes.
async fn phase(
    url: &str,
    city: &Arc<City>,
    writer: Writer,
    seconds: u64,
    next_id: &mut u64,
) -> Result<Phase> {
    let mut clients = Vec::new();
    for index in 0..CLIENTS {
        let mut client = Client::connect(url).await?;
        let mut rng = ChaCha8Rng::seed_from_u64(index as u64);
        client.plan_with(plan_request(city, &mut rng)).await?;
        clients.push((client, rng));
    }
    let until = Instant::now() + Duration::from_secs(seconds);
    let started = Instant::now();
    let planners: Vec<_> = clients
        .into_iter()
        .map(|(mut client, mut rng)| {
            let city = city.clone();
            tokio::spawn(async move {
                let mut times = Vec::new();
                while Instant::now() < until {
                    let request = plan_request(&city, &mut rng);
                    let asked = Instant::now();
                    client.plan_with(request).await?;
                    times.push(asked.elapsed().as_micros() as u64);
                }
                anyhow::Ok(times)
            })
        })
        .collect();
    let batches = write_until(url, city, writer, until, next_id).await?;
    let mut times = Vec::new();
    for planner in planners {
        times.extend(planner.await.context("a planning client failed")??);
    }
    let took = started.elapsed().as_secs_f64();
    let sorted = Sorted::from_slice(&times);
    Ok(Phase {
        targets: 0,
        writer,
        plans: times.len(),
        plans_per_s: times.len() as f64 / took,
        p50_us: sorted.median().unwrap_or(0),
        p99_us: sorted.percentile(99).unwrap_or(0),
        batches,
        share_of_no_writer: f64::NAN,
        index_patched: 0.0,
        index_rebuilt: 0.0,
    })
}

/// The server's count of index updates so far, patched and rebuilt, from its metrics at `addr`.
async fn index_updates(addr: SocketAddr) -> Result<(f64, f64)> {
    let scrape = crate::soak::scrape(addr).await?;
    let count = |outcome: &str| {
        let series = format!("spade_cache_total{{cache=\"pose_index\",outcome=\"{outcome}\"}}");
        scrape.samples.get(&series).copied().unwrap_or(0.0)
    };
    Ok((count("patched"), count("rebuilt")))
}

/// A plan from a random pose to a random target.
fn plan_request(city: &City, rng: &mut ChaCha8Rng) -> v1::PlanRequest {
    let pick = |layer: Layer, rng: &mut ChaCha8Rng| loop {
        let node = &city.nodes[rng.random_range(0..city.nodes.len())];
        if node.layer() == layer {
            return node;
        }
    };
    let [x, y, z] = pick(Layer::Pose, rng).position;
    v1::PlanRequest {
        start: Some(v1::RobotPose {
            position: Some(v1::Vec3 { x, y, z }),
            yaw_rad: 0.0,
        }),
        goal: format!("GoTo {}", pick(Layer::Target, rng).name),
        ..v1::PlanRequest::default()
    }
}

/// Writes one batch of `writer`'s kind every [`WRITE_EVERY`] until `until`; the batches
/// committed.
async fn write_until(
    url: &str,
    city: &City,
    writer: Writer,
    until: Instant,
    next_id: &mut u64,
) -> Result<usize> {
    let mut client = Client::connect(url).await?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x3a99);
    let poses: Vec<&Node> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Pose)
        .collect();
    let mut batches = 0;
    while Instant::now() < until {
        tokio::time::sleep(WRITE_EVERY).await;
        let pose = poses[rng.random_range(0..poses.len())];
        let id = NodeId(*next_id);
        *next_id += 1;
        let node = match writer {
            Writer::None => continue,
            Writer::Feature => Node::feature(
                id,
                pose.id,
                &format!("seen-{}", id.0),
                "crack",
                pose.position,
            ),
            Writer::Pose => {
                let mut node = pose.clone();
                node.id = id;
                node.name = format!("pose-seen-{}", id.0);
                node.position[0] += 0.5;
                node
            }
        };
        client
            .apply(v1::ApplyBatchRequest {
                session: "mapping".to_owned(),
                reason: String::new(),
                ops: vec![v1::BatchOp {
                    op: Some(v1::batch_op::Op::UpsertNode(node_to_wire(&node))),
                }],
            })
            .await?;
        batches += 1;
    }
    Ok(batches)
}
