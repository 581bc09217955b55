//! An in-process server over a store folder, the batches the tests write, and what a reopened
//! store holds of them.

use std::path::Path;

use spade_client::Client;
use spade_crash::workload::Batch;
use spade_server::{Config, ServerError};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tonic::Code;

/// sled's failpoints are process-wide, and every test here opens sled: one test at a time.
static FAULTS: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Holds the fault tests' lock (a test that fails holding it does not poison it).
pub async fn one_at_a_time() -> tokio::sync::MutexGuard<'static, ()> {
    FAULTS.lock().await
}

/// A server on a loopback port; stop it with [`Served::stop`].
pub struct Served {
    pub client: Client,
    stop: oneshot::Sender<()>,
    task: JoinHandle<Result<(), ServerError>>,
}

/// Opens the store at `db` and serves it.
///
/// # Errors
/// The server's, if the store does not open.
pub async fn start(db: &Path) -> Result<Served, ServerError> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind a loopback port");
    let addr = listener.local_addr().expect("local address");
    let config = Config {
        addr,
        ..Config::new(db)
    };
    let server = spade_server::Server::open(config).await?;
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(server.serve(listener, async {
        let _ = stopped.await;
    }));
    let client = Client::connect(&format!("http://{addr}"))
        .await
        .expect("connect");
    Ok(Served { client, stop, task })
}

impl Served {
    /// Shuts the server down; its answer (the final flush may fail after a fault).
    pub async fn stop(self) -> Result<(), ServerError> {
        drop(self.client);
        let _ = self.stop.send(());
        self.task.await.expect("the server task")
    }
}

/// Sends `batch`; the code of its refusal.
pub async fn apply(client: &Client, batch: &Batch) -> Result<(), Code> {
    let mut client = client.clone();
    client
        .scene_graph
        .apply_batch(batch.request())
        .await
        .map(drop)
        .map_err(|status| status.code())
}

/// What a store holds of a batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Found {
    Whole,
    Absent,
    /// Some of it, or other values: a broken promise.
    Partial,
}

/// What the store behind `client` holds of each batch.
pub async fn found(client: &Client, batches: &[&Batch]) -> Vec<Found> {
    let universes: Vec<_> = batches
        .iter()
        .map(|batch| (batch.key, batch.universe.clone()))
        .collect();
    let stored = spade_crash::verify::read(client, &universes)
        .await
        .expect("read the batches back");
    batches
        .iter()
        .map(|batch| match stored.get(&batch.key) {
            Some(snapshot) if *snapshot == batch.content => Found::Whole,
            Some(snapshot) if snapshot.is_absent() => Found::Absent,
            None => Found::Absent,
            Some(_) => Found::Partial,
        })
        .collect()
}

/// `spade check` on the store at `db`: consistent.
pub fn consistent(db: &Path) -> bool {
    let store = spade_migrations::open(db).expect("the store opens for the check");
    store
        .check_consistency()
        .expect("the check runs")
        .is_consistent()
}
