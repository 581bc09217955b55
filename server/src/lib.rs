//! SPADE's gRPC service over one store.
//!
//! [`serve`] opens the store (migrating it if it is of an older schema), gets the planner's
//! index (from its stored parts when they are current: [`pose_index::load_or_build_index`]), and answers the `spade.v1` services on a bound listener until `shutdown` resolves:
//!
//! * `SceneGraph`: batch upserts and deletes (the store's validation), node and edge reads,
//!   children, find by name, class or layer, nodes within a radius.
//! * `Planner`: `Plan`, and the `Navigate` stream (one [`spade_navigation::Navigation`] per
//!   stream).
//! * `Obstructions`: edge statuses and obstacles reported outside a navigation.
//! * `Tasks`: `Subsample`, a scope's projection for one task mode, in chunks.
//! * `Store`: stats, revision, change records.
//!
//! plus `grpc.health.v1.Health` and server reflection (v1), so that `grpcurl` and any gRPC
//! client work without the protos at hand.
//!
//! Handlers read as validate -> convert (in `spade-proto`) -> call the core off the async
//! executor ([`blocking`]) -> convert back. Shutdown stops accepting calls, ends navigation
//! streams, lets in-flight calls finish, waits for every write in flight, and flushes the store.
//!
//! ```no_run
//! # async fn run() -> Result<(), spade_server::ServerError> {
//! let config = spade_server::Config::new(std::path::Path::new("./spade-city"));
//! let listener = tokio::net::TcpListener::bind(config.addr).await.map_err(spade_server::ServerError::Bind)?;
//! spade_server::serve(config, listener, async {
//!     let _ = tokio::signal::ctrl_c().await;
//! })
//! .await
//! # }
//! ```

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use spade_proto::v1::{
    obstructions_server::ObstructionsServer, planner_server::PlannerServer,
    scene_graph_server::SceneGraphServer, store_server::StoreServer, tasks_server::TasksServer,
};
use tokio::net::TcpListener;
use tokio::sync::watch;
use tonic::Status;
use tonic::transport::server::TcpIncoming;

pub mod config;
mod navigate;
mod obstructions;
mod planning;
pub mod pose_index;
mod scene_graph;
mod state;
mod status;
mod store_service;
mod tasks;

pub use config::{Config, DEFAULT_ADDR, Limits};

/// How long shutdown waits for writes in flight before it flushes anyway.
const WRITE_DRAIN: Duration = Duration::from_secs(30);

/// What serving can fail at.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The configuration is unusable.
    #[error("config: {reason}")]
    Config {
        /// What is wrong, naming the field.
        reason: String,
    },
    /// The listener could not be bound.
    #[error("cannot listen")]
    Bind(#[source] std::io::Error),
    /// The store could not be opened, migrated, read or flushed.
    #[error("store")]
    Store(#[from] spade_storage::Error),
    /// The planner's index of the map could not be built.
    #[error("building the planner's index")]
    Index(#[from] spade_planner::PlanError),
    /// Server reflection could not be set up from the descriptors.
    #[error("server reflection")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The transport failed.
    #[error("transport")]
    Transport(#[from] tonic::transport::Error),
    /// A blocking task of the server failed.
    #[error("a server task failed")]
    Task(#[from] tokio::task::JoinError),
}

/// The server's result type.
pub type Result<T, E = ServerError> = std::result::Result<T, E>;

/// Runs `work` on tokio's blocking pool: sled and the planner never run on the async executor.
pub(crate) async fn blocking<T, F>(work: F) -> Result<T, Status>
where
    T: Send + 'static,
    F: FnOnce() -> Result<T, Status> + Send + 'static,
{
    tokio::task::spawn_blocking(work)
        .await
        .map_err(status::join)?
}

/// The connections of `listener`, with `TCP_NODELAY` set on each. `Server::tcp_nodelay` does not
/// apply to a listener given to `serve_with_incoming`, and with Nagle's algorithm on, a response
/// written in more than one piece waited for the client's delayed ACK: every unary call took
/// about 44 ms on loopback (`spade bench --suite grpc`, BENCHMARKS.md).
fn incoming(listener: TcpListener) -> TcpIncoming {
    TcpIncoming::from(listener).with_nodelay(Some(true))
}

/// Serves the store of `config` on `listener` until `shutdown` resolves; then finishes the calls
/// and writes in flight, ends navigation streams, and flushes the store.
///
/// # Errors
/// [`ServerError::Store`] if the store cannot be opened (another process holds it, a newer
/// schema, a corrupt file) or flushed; [`ServerError::Index`] if the map is inconsistent;
/// [`ServerError::Transport`] if serving fails.
pub async fn serve(
    config: Config,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<()> {
    config.limits.validate()?;
    let (stop, stopping) = watch::channel(false);
    let db = config.db.clone();
    let limits = config.limits.clone();
    // Plans that may run on the async workers at once: at most all but one of them.
    let spare_workers = tokio::runtime::Handle::current()
        .metrics()
        .num_workers()
        .saturating_sub(1);
    let inline_plans = config
        .limits
        .plans_on_workers
        .map_or(spare_workers, |most| most.min(spare_workers));
    let state = tokio::task::spawn_blocking(move || -> Result<state::State> {
        let store = spade_migrations::open(&db)?;
        Ok(state::State::new(store, limits, stopping, inline_plans)?)
    })
    .await??;
    let state = Arc::new(state);
    let local = listener.local_addr().ok();
    tracing::info!(db = %config.db.display(), addr = ?local, "serving");

    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_serving::<SceneGraphServer<scene_graph::SceneGraphService>>()
        .await;
    health
        .set_serving::<PlannerServer<planning::PlannerService>>()
        .await;
    health
        .set_serving::<ObstructionsServer<obstructions::ObstructionsService>>()
        .await;
    health
        .set_serving::<TasksServer<tasks::TasksService>>()
        .await;
    health
        .set_serving::<StoreServer<store_service::StoreService>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(spade_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;

    let bytes = config.limits.max_message_bytes;
    macro_rules! sized {
        ($server:expr) => {
            $server
                .max_decoding_message_size(bytes)
                .max_encoding_message_size(bytes)
        };
    }
    let signal = async move {
        shutdown.await;
        tracing::info!("shutting down: finishing calls in flight");
        let _ = stop.send(true);
    };
    tonic::transport::Server::builder()
        // A span per call: every event a handler logs carries the method.
        .trace_fn(|request| tracing::debug_span!("rpc", method = %request.uri().path()))
        .max_concurrent_streams(Some(config.limits.max_concurrent_streams))
        .add_service(health_service)
        .add_service(reflection)
        .add_service(sized!(SceneGraphServer::new(
            scene_graph::SceneGraphService {
                state: state.clone()
            }
        )))
        .add_service(sized!(PlannerServer::new(planning::PlannerService {
            state: state.clone()
        })))
        .add_service(sized!(ObstructionsServer::new(
            obstructions::ObstructionsService {
                state: state.clone()
            }
        )))
        .add_service(sized!(TasksServer::new(tasks::TasksService {
            state: state.clone()
        })))
        .add_service(sized!(StoreServer::new(store_service::StoreService {
            state: state.clone()
        })))
        .serve_with_incoming_shutdown(incoming(listener), signal)
        .await?;

    if tokio::time::timeout(WRITE_DRAIN, state.writes_finished())
        .await
        .is_err()
    {
        tracing::warn!("writes still in flight after {WRITE_DRAIN:?}; flushing what is committed");
    }
    let flushing = state.clone();
    tokio::task::spawn_blocking(move || flushing.store.flush()).await??;
    tracing::info!("stopped; the store is flushed");
    Ok(())
}
