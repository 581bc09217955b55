//! SPADE's gRPC service over one store.
//!
//! [`serve`] opens the store (migrating it if it is of an older schema), gets the planner's
//! index (from its stored parts when they are current: [`pose_index::load_or_build_index`]),
//! and answers the `spade.v1` services on a bound listener until `shutdown` resolves
//! ([`Server::open`] then [`Server::serve`], for a caller that announces the server once its
//! store is open):
//!
//! * `SceneGraph`: batch upserts and deletes (the store's validation), node and edge reads,
//!   children, find by name, class or layer, nodes within a radius.
//! * `Planner`: `Plan`, and the `Navigate` stream (one [`spade_navigation::Navigation`] per
//!   stream).
//! * `Obstructions`: edge statuses and obstacles reported outside a navigation.
//! * `Tasks`: `Subsample`, a scope's projection for one task mode, in chunks.
//! * `Store`: stats, revision, change records.
//!
//! plus `grpc.health.v1.Health` and server reflection (`grpc.reflection.v1` and the
//! `v1alpha` that grpcurl 1.8 and Python's `grpcio-reflection` speak), so that `grpcurl` and
//! any gRPC client work without the protos at hand.
//!
//! Who may call what is [`auth`]'s: TLS when the config gives a certificate, bearer tokens with
//! roles checked by one layer in front of every service, and loopback only unless both are on
//! (or `insecure` is set).
//!
//! Handlers read as validate -> convert (in `spade-proto`) -> call the core off the async
//! executor ([`blocking`]) -> convert back; every error they answer is an `RpcError`, which one
//! exhaustive map in `error.rs` turns into a gRPC status (code, message, typed details).
//! Shutdown stops accepting calls, ends navigation streams, lets in-flight calls finish, waits
//! for every write in flight, and flushes the store.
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
use tonic::transport::server::TcpIncoming;

pub mod auth;
pub mod config;
mod deadline;
mod error;
mod import;
mod navigate;
mod obstructions;
pub mod overlay;
mod planning;
pub mod pose_index;
mod scene_graph;
mod scrub;
mod state;
mod store_service;
mod tasks;
pub mod telemetry;

pub use config::{Config, DEFAULT_ADDR, Limits, Operations, Security};
pub use error::{Result, ServerError};

use error::RpcError;

/// How long shutdown waits for writes in flight before it flushes anyway.
const WRITE_DRAIN: Duration = Duration::from_secs(30);

/// Runs `work` on tokio's blocking pool: sled and the planner never run on the async executor.
pub(crate) async fn blocking<T, F>(work: F) -> Result<T, RpcError>
where
    T: Send + 'static,
    F: FnOnce() -> Result<T, RpcError> + Send + 'static,
{
    // In the call's span: what the work logs carries the request id.
    let span = tracing::Span::current();
    tokio::task::spawn_blocking(move || span.in_scope(work)).await?
}

/// The connections of `listener`, with `TCP_NODELAY` set on each. `Server::tcp_nodelay` does not
/// apply to a listener given to `serve_with_incoming`, and with Nagle's algorithm on, a response
/// written in more than one piece waits for the client's delayed ACK (the gRPC suite,
/// BENCHMARKS.md).
fn incoming(listener: TcpListener) -> TcpIncoming {
    TcpIncoming::from(listener).with_nodelay(Some(true))
}

/// Plans that may run on the async workers at once: at most all but one of them (none outside a
/// runtime), and at most [`Limits::plans_on_workers`].
fn inline_plans(limits: &Limits) -> usize {
    let spare_workers = tokio::runtime::Handle::try_current().map_or(0, |runtime| {
        runtime.metrics().num_workers().saturating_sub(1)
    });
    limits
        .plans_on_workers
        .map_or(spare_workers, |most| most.min(spare_workers))
}

/// The five `spade.v1` services over one server's state: what [`serve`] answers, and what the
/// handler tests call without the network.
#[doc(hidden)]
pub struct Services {
    /// `spade.v1.SceneGraph`.
    pub scene_graph: scene_graph::SceneGraphService,
    /// `spade.v1.Planner`.
    pub planner: planning::PlannerService,
    /// `spade.v1.Obstructions`.
    pub obstructions: obstructions::ObstructionsService,
    /// `spade.v1.Tasks`.
    pub tasks: tasks::TasksService,
    /// `spade.v1.Store`.
    pub store: store_service::StoreService,
    /// Sends true when the server shuts down: navigation streams end.
    stop: watch::Sender<bool>,
}

impl Services {
    /// The services over `store` with `limits`, as [`serve`] builds them, for tests that call
    /// the handlers directly.
    ///
    /// # Errors
    /// [`ServerError::Config`] for unusable limits; [`ServerError::Index`] if the map is
    /// inconsistent.
    #[doc(hidden)]
    pub fn open(store: spade_storage::Store, limits: Limits) -> Result<Services> {
        limits.validate()?;
        let (stop, stopping) = watch::channel(false);
        let inline_plans = inline_plans(&limits);
        let state = state::State::new(store, limits, stopping, inline_plans)?;
        Ok(Services::over(&Arc::new(state), stop))
    }

    /// The most bytes of request messages held in the memory budget at once so far
    /// ([`Limits::max_inflight_bytes`]), for tests that check the budget holds.
    #[doc(hidden)]
    pub fn peak_inflight_bytes(&self) -> usize {
        self.scene_graph.state().peak_inflight_bytes()
    }

    /// How many times the planner's index was brought up to date by applying a batch's
    /// feature changes, and by a rebuild, for tests that check which.
    #[doc(hidden)]
    pub fn index_updates(&self) -> (u64, u64) {
        self.scene_graph.state().index_updates()
    }

    /// Ends the navigation streams, as shutdown does.
    #[doc(hidden)]
    pub fn shut_down(&self) {
        let _ = self.stop.send(true);
    }

    fn over(state: &Arc<state::State>, stop: watch::Sender<bool>) -> Services {
        Services {
            scene_graph: scene_graph::SceneGraphService::new(state.clone()),
            planner: planning::PlannerService::new(state.clone()),
            obstructions: obstructions::ObstructionsService::new(state.clone()),
            tasks: tasks::TasksService::new(state.clone()),
            store: store_service::StoreService::new(state.clone()),
            stop,
        }
    }
}

/// The reflection services, v1 and v1alpha, each describing the spade, health and both
/// reflection services.
fn reflection() -> Result<(
    tonic_reflection::server::v1::ServerReflectionServer<
        impl tonic_reflection::server::v1::ServerReflection,
    >,
    tonic_reflection::server::v1alpha::ServerReflectionServer<
        impl tonic_reflection::server::v1alpha::ServerReflection,
    >,
)> {
    let builder = || {
        tonic_reflection::server::Builder::configure()
            .include_reflection_service(false)
            .register_encoded_file_descriptor_set(spade_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_reflection::pb::v1::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(
                tonic_reflection::pb::v1alpha::FILE_DESCRIPTOR_SET,
            )
    };
    Ok((builder().build_v1()?, builder().build_v1alpha()?))
}

/// Serves metrics on `listener` until the server starts shutting down.
///
/// # Errors
/// As [`telemetry::recorder`].
fn spawn_metrics(listener: TcpListener, state: &Arc<state::State>) -> Result<()> {
    let handle = telemetry::recorder()?;
    for (cache, outcome) in state.loaded {
        telemetry::cache(cache, outcome);
    }
    let addr = listener.local_addr().map_err(ServerError::Bind)?;
    let mut stopping = state.shutdown.clone();
    let stopped = async move {
        let _ = stopping.wait_for(|stopping| *stopping).await;
    };
    // Histograms keep their samples until upkeep folds them in: without it, a port nobody
    // scrapes would grow with every call.
    let upkeep = handle.clone();
    let mut upkeep_stopping = state.shutdown.clone();
    tokio::spawn(async move {
        let mut every = tokio::time::interval(std::time::Duration::from_secs(5));
        loop {
            tokio::select! {
                _ = every.tick() => upkeep.run_upkeep(),
                _ = upkeep_stopping.wait_for(|stopping| *stopping) => return,
            }
        }
    });
    let served = telemetry::serve_metrics(listener, handle, state.clone(), stopped);
    tokio::spawn(async move {
        if let Err(error) = served.await {
            tracing::error!(%error, "the metrics endpoint stopped");
        }
    });
    tracing::info!(%addr, "metrics at http://{addr}/metrics");
    Ok(())
}

/// The transport's error with its causes, on one line (a bad certificate or key).
fn chain(error: &tonic::transport::Error) -> String {
    let mut text = error.to_string();
    let mut source = std::error::Error::source(error);
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

/// Serves the store of `config` on `listener` until `shutdown` resolves; then finishes the calls
/// and writes in flight, ends navigation streams, and flushes the store. [`Server::open`] then
/// [`Server::serve`], for a caller with nothing to do between the two; a listener that may not
/// be served as `config.security` says is refused before the store is opened.
///
/// # Errors
/// As [`auth::check_exposure`], [`Server::open`] and [`Server::serve`].
pub async fn serve(
    config: Config,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let bound = listener.local_addr().map_err(ServerError::Bind)?;
    auth::check_exposure(bound, &config.security)?;
    Server::open(config).await?.serve(listener, shutdown).await
}

/// A server whose store is open and whose planner's index is ready, not yet answering calls. A
/// caller that announces the server (`spade serve`'s serving line) does so between
/// [`Server::open`] and [`Server::serve`], so that the announcement means the store opened.
pub struct Server {
    config: Config,
    state: Arc<state::State>,
    stop: watch::Sender<bool>,
    /// The transport, with TLS when the config gives a certificate.
    builder: tonic::transport::Server,
    /// The tokens in force and the task that reloads them.
    guard: auth::Guard,
    /// Where to serve metrics, if anywhere: bound by [`Server::with_metrics`], or here from
    /// `config.operations.metrics_addr` when [`Server::serve`] starts.
    metrics: Option<TcpListener>,
}

impl Server {
    /// Reads the TLS certificate and the tokens of `config`, then opens its store (migrating it
    /// if it is of an older schema) and gets the planner's index.
    ///
    /// # Errors
    /// [`ServerError::Config`] for unusable limits or security settings (a certificate, key or
    /// tokens file that cannot be read or used); [`ServerError::Store`] if the store cannot be
    /// opened (another process holds it, a newer schema, a corrupt file);
    /// [`ServerError::Index`] if the map is inconsistent.
    pub async fn open(config: Config) -> Result<Server> {
        config.limits.validate()?;
        config.security.validate()?;
        let mut builder = tonic::transport::Server::builder();
        if let Some(tls) = auth::tls_config(&config.security)? {
            builder = builder
                .tls_config(tls)
                .map_err(|error| ServerError::Config {
                    reason: format!("security.tls_cert / tls_key: {}", chain(&error)),
                })?;
        }
        let guard = auth::Guard::start(&config.security)?;
        let (stop, stopping) = watch::channel(false);
        let db = config.db.clone();
        let limits = config.limits.clone();
        let inline_plans = inline_plans(&config.limits);
        let state = tokio::task::spawn_blocking(move || -> Result<state::State> {
            let store = spade_migrations::open(&db)?;
            Ok(state::State::new(store, limits, stopping, inline_plans)?)
        })
        .await??;
        Ok(Server {
            config,
            state: Arc::new(state),
            stop,
            builder,
            guard,
            metrics: None,
        })
    }

    /// Serves Prometheus metrics on `listener` (rather than on `config.operations.metrics_addr`)
    /// once [`Server::serve`] starts: for a caller that binds its listeners itself, or binds
    /// port 0 and must know the port.
    pub fn with_metrics(mut self, listener: TcpListener) -> Server {
        self.metrics = Some(listener);
        self
    }

    /// The metrics listener: the one given, or `config.operations.metrics_addr` bound now.
    async fn metrics_listener(&mut self) -> Result<Option<TcpListener>> {
        if let Some(listener) = self.metrics.take() {
            return Ok(Some(listener));
        }
        let Some(addr) = self.config.operations.metrics_addr else {
            return Ok(None);
        };
        Ok(Some(
            TcpListener::bind(addr).await.map_err(ServerError::Bind)?,
        ))
    }

    /// Answers calls on `listener` until `shutdown` resolves; then finishes the calls and writes
    /// in flight, ends navigation streams, and flushes the store.
    ///
    /// # Errors
    /// [`ServerError::Config`] for a listener that may not be served without TLS and client
    /// authentication ([`auth::check_exposure`]); [`ServerError::Transport`] if serving fails;
    /// [`ServerError::Store`] if the final flush fails.
    pub async fn serve(
        mut self,
        listener: TcpListener,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<()> {
        let bound = listener.local_addr().map_err(ServerError::Bind)?;
        auth::check_exposure(bound, &self.config.security)?;
        let metrics = self.metrics_listener().await?;
        let Server {
            config,
            state,
            stop,
            builder,
            guard,
            metrics: _,
        } = self;
        if let Some(metrics) = metrics {
            spawn_metrics(metrics, &state)?;
        }
        scrub::spawn(&state, &config.operations);
        tracing::info!(
            db = %config.db.display(),
            addr = %bound,
            tls = config.security.tls(),
            tokens = guard.gate.is_some(),
            "serving"
        );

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
        let (reflection, reflection_v1alpha) = reflection()?;

        let bytes = config.limits.max_message_bytes;
        macro_rules! sized {
            ($server:expr) => {
                $server
                    .max_decoding_message_size(bytes)
                    .max_encoding_message_size(bytes)
            };
        }
        let Services {
            scene_graph,
            planner,
            obstructions,
            tasks,
            store,
            stop,
        } = Services::over(&state, stop);
        let signal = async move {
            shutdown.await;
            tracing::info!("shutting down: finishing calls in flight");
            let _ = stop.send(true);
        };
        builder
            .max_concurrent_streams(Some(config.limits.max_concurrent_streams))
            // First, so that it sees every call, refused ones too: a request id and a span per
            // call (every event a handler logs carries both), counted by method and code.
            .layer(telemetry::RequestLayer::new())
            // The one check of every call: token and role (none without tokens).
            .layer(auth::CheckLayer::new(guard.gate.clone()))
            .add_service(health_service)
            .add_service(reflection)
            .add_service(reflection_v1alpha)
            .add_service(sized!(SceneGraphServer::new(scene_graph)))
            .add_service(sized!(PlannerServer::new(planner)))
            .add_service(sized!(ObstructionsServer::new(obstructions)))
            .add_service(sized!(TasksServer::new(tasks)))
            .add_service(sized!(StoreServer::new(store)))
            .serve_with_incoming_shutdown(incoming(listener), signal)
            .await?;
        drop(guard);

        if tokio::time::timeout(WRITE_DRAIN, state.writes_finished())
            .await
            .is_err()
        {
            tracing::warn!(
                "writes still in flight after {WRITE_DRAIN:?}; flushing what is committed"
            );
        }
        let flushing = state.clone();
        tokio::task::spawn_blocking(move || {
            flushing.save_overlay();
            flushing.store.flush()
        })
        .await??;
        tracing::info!("stopped; the store is flushed");
        Ok(())
    }
}
