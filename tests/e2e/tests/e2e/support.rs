//! A server on a free loopback port over a fresh store, and a city ingested through the API.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use spade_client::{Client, v1};
use spade_proto::convert::{edge_to_wire, node_to_wire};
use spade_server::{Config, Limits, Security};
use spade_sim::{City, CityConfig};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// A running server; dropping it does not stop it: call [`Server::stop`].
pub struct Server {
    pub addr: SocketAddr,
    pub db: tempfile::TempDir,
    tls: bool,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<(), spade_server::ServerError>>,
}

impl Server {
    /// Starts a server over an empty store with these limits.
    pub async fn start(limits: Limits) -> Server {
        let db = tempfile::tempdir().expect("temporary folder");
        Server::start_at(db, limits).await
    }

    /// Starts a server over the store in `db`.
    pub async fn start_at(db: tempfile::TempDir, limits: Limits) -> Server {
        Server::start_secured(db, limits, Security::default()).await
    }

    /// Starts a server over the store in `db` with TLS and tokens as `security` says.
    pub async fn start_secured(
        db: tempfile::TempDir,
        limits: Limits,
        security: Security,
    ) -> Server {
        Server::start_on("127.0.0.1:0", db, limits, security).await
    }

    /// Starts a server listening on `bind` (a port of 0 picks one); clients reach a server on
    /// every interface (`0.0.0.0`) over loopback.
    pub async fn start_on(
        bind: &str,
        db: tempfile::TempDir,
        limits: Limits,
        security: Security,
    ) -> Server {
        let listener = tokio::net::TcpListener::bind(bind)
            .await
            .expect("bind a port");
        let bound = listener.local_addr().expect("local address");
        let addr = if bound.ip().is_unspecified() {
            SocketAddr::from(([127, 0, 0, 1], bound.port()))
        } else {
            bound
        };
        let tls = security.tls();
        let config = Config {
            addr: bound,
            limits,
            security,
            ..Config::new(db.path())
        };
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(spade_server::serve(config, listener, async {
            let _ = stopped.await;
        }));
        Server {
            addr,
            db,
            tls,
            stop: Some(stop),
            task,
        }
    }

    pub fn url(&self) -> String {
        let scheme = if self.tls { "https" } else { "http" };
        format!("{scheme}://{}", self.addr)
    }

    pub async fn client(&self) -> Client {
        Client::connect(&self.url()).await.expect("connect")
    }

    /// Shuts the server down gracefully; answers the store's folder.
    pub async fn stop(mut self) -> tempfile::TempDir {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        tokio::time::timeout(Duration::from_secs(60), self.task)
            .await
            .expect("the server stops within a minute")
            .expect("the server task")
            .expect("the server ends without error");
        self.db
    }
}

/// A small generated city.
pub fn city(targets: usize) -> City {
    City::generate(&CityConfig {
        targets,
        seed: 3,
        extra_edges: 1,
    })
}

/// Ingests `city` through `ApplyBatch`: the nodes in one batch (every Target comes with the
/// Level it names), the edges in batches of 1,000.
pub async fn ingest(client: &mut Client, city: &City) -> u64 {
    let ops = city
        .nodes
        .iter()
        .map(|node| v1::BatchOp {
            op: Some(v1::batch_op::Op::UpsertNode(node_to_wire(node))),
        })
        .collect();
    let mut revision = client
        .apply(v1::ApplyBatchRequest {
            session: "e2e".to_owned(),
            reason: "ingest nodes".to_owned(),
            ops,
        })
        .await
        .expect("nodes ingested")
        .revision;
    for chunk in city.edges.chunks(1_000) {
        let ops = chunk
            .iter()
            .map(|edge| v1::BatchOp {
                op: Some(v1::batch_op::Op::UpsertEdge(edge_to_wire(edge))),
            })
            .collect();
        revision = client
            .apply(v1::ApplyBatchRequest {
                session: "e2e".to_owned(),
                reason: String::new(),
                ops,
            })
            .await
            .expect("edges ingested")
            .revision;
    }
    revision
}

/// A robot pose.
pub fn pose(position: [f64; 3]) -> v1::RobotPose {
    let [x, y, z] = position;
    v1::RobotPose {
        position: Some(v1::Vec3 { x, y, z }),
        yaw_rad: 0.0,
    }
}

/// The position of the first pose (pose-0) of the first level of the target named `name`.
pub async fn target_start(client: &mut Client, name: &str) -> [f64; 3] {
    let target = client
        .scene_graph
        .find_by_name(v1::FindByNameRequest {
            parent_id: 0,
            name: name.to_owned(),
        })
        .await
        .expect("target found")
        .into_inner();
    let Some(v1::node::Fields::Target(fields)) = target.fields else {
        panic!("{name} is not a target");
    };
    let pose = client
        .scene_graph
        .find_by_name(v1::FindByNameRequest {
            parent_id: fields.transition_level_id,
            name: "pose-0".to_owned(),
        })
        .await
        .expect("pose-0 found")
        .into_inner();
    let position = pose.position.expect("a position");
    [position.x, position.y, position.z]
}

/// The names of the city's targets, sorted by id.
pub fn target_names(city: &City) -> Vec<String> {
    city.nodes
        .iter()
        .filter(|node| node.layer() == spade_model::Layer::Target)
        .map(|node| node.name.clone())
        .collect()
}

/// A `tracing` writer into a shared buffer.
#[derive(Clone, Default)]
pub struct Captured(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        if let Ok(mut buffer) = self.0.lock() {
            buffer.extend_from_slice(bytes);
        }
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Captured {
    pub fn text(&self) -> String {
        self.0
            .lock()
            .map(|buffer| String::from_utf8_lossy(&buffer).into_owned())
            .unwrap_or_default()
    }
}
