//! What operations see: Prometheus metrics on an opt-in HTTP port, and a request id on every
//! call and on every log line it causes.
//!
//! * [`layer`]: the one tower layer in front of every service that gives each call its id (the
//!   client's `x-request-id`, or a new one, sent back in the response headers), runs the call in
//!   a `rpc` span carrying the id and the method, and counts it by method and code with its
//!   latency.
//! * Here: the names of every metric, the few functions the server records through, the
//!   recorder ([`recorder`]) and the `/metrics` endpoint ([`serve_metrics`]).
//!
//! The store records its own (commit and flush times, the stored caches' hits and rebuilds)
//! through the same `metrics` facade: without a recorder installed, every record is a no-op, so
//! a server without a metrics port pays nothing for them.

pub mod layer;

use std::future::Future;
use std::sync::{Arc, OnceLock};

use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};
use tokio::net::TcpListener;

pub use layer::{RequestLayer, code_name, request_id_of};

use crate::state::State;
use crate::{Result, ServerError};

/// Calls answered, by `method` and `code`.
pub const RPC_REQUESTS: &str = "spade_rpc_requests_total";
/// Seconds from a call's arrival to the end of its answer (a stream's whole life), by `method`
/// and `code`.
pub const RPC_SECONDS: &str = "spade_rpc_duration_seconds";
/// Plans answered and refused, by `planner` and `outcome` (`ok` or the refusal's code).
pub const PLANS: &str = "spade_plans_total";
/// A navigation's planning and repair decisions, by `event`: `plan`, `geometric-detour`,
/// `local-replan`, `global-replan` (the replanning cascade's steps), `reached`, `unreachable`.
pub const NAVIGATION_EVENTS: &str = "spade_navigation_events_total";
/// Navigation streams open now.
pub const NAVIGATIONS_OPEN: &str = "spade_navigation_streams_open";
/// Bytes of request messages held in the memory budget now.
pub const INFLIGHT_BYTES: &str = "spade_inflight_bytes";
/// The store's size on disk, bytes (records and cache).
pub const STORE_BYTES: &str = "spade_store_size_bytes";
/// The store's last committed revision.
pub const STORE_REVISION: &str = "spade_store_revision";
/// The in-memory planner caches (`cache` = `pose_index`), by `outcome`: `hit` or `rebuilt`.
/// The store's stored caches count under the same name (see `spade_storage`).
pub const CACHE: &str = spade_storage::metric::CACHE;
/// Records the last scrub found damaged (0 after a clean one).
pub const SCRUB_DAMAGED: &str = "spade_scrub_damaged_records";
/// Scrubs finished, by `outcome`: `clean`, `damaged`, `failed`.
pub const SCRUBS: &str = "spade_scrubs_total";

/// Histogram buckets, seconds: from 50 µs (a cached query) to a minute (a bulk load).
const BUCKETS: [f64; 16] = [
    0.000_05, 0.000_1, 0.000_25, 0.000_5, 0.001, 0.002_5, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5,
    1.0, 5.0, 60.0,
];

/// The process's Prometheus recorder, installed by the first server with a metrics port; every
/// later one (tests run several servers in one process) renders the same figures.
///
/// # Errors
/// [`ServerError::Config`] if another recorder was installed in this process first (a program
/// embedding the server with its own `metrics` recorder: it exports the figures itself).
pub fn recorder() -> Result<PrometheusHandle> {
    static HANDLE: OnceLock<std::result::Result<PrometheusHandle, String>> = OnceLock::new();
    HANDLE
        .get_or_init(|| {
            PrometheusBuilder::new()
                .set_buckets_for_metric(Matcher::Suffix("_seconds".to_owned()), &BUCKETS)
                .and_then(PrometheusBuilder::install_recorder)
                .map_err(|error| error.to_string())
        })
        .clone()
        .map_err(|reason| ServerError::Config {
            reason: format!(
                "operations.metrics_addr: cannot install the metrics recorder: {reason}"
            ),
        })
}

/// Serves `GET /metrics` (Prometheus text) on `listener` until `shutdown` resolves; the gauges
/// of `state` (store size and revision, navigations open, budget in use) are read at each scrape.
pub(crate) async fn serve_metrics(
    listener: TcpListener,
    handle: PrometheusHandle,
    state: Arc<State>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let render = move || {
        let handle = handle.clone();
        let state = state.clone();
        async move {
            // The store's size walks its folder: off the async workers.
            let _ = tokio::task::spawn_blocking(move || gauges(&state)).await;
            handle.render()
        }
    };
    let app = axum::Router::new().route("/metrics", axum::routing::get(render));
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown)
        .await
}

/// Sets the gauges read at a scrape.
fn gauges(state: &State) {
    metrics::gauge!(NAVIGATIONS_OPEN).set(state.navigations_open() as f64);
    metrics::gauge!(INFLIGHT_BYTES).set(state.inflight_bytes() as f64);
    if let Ok(bytes) = state.store.size_on_disk() {
        metrics::gauge!(STORE_BYTES).set(bytes as f64);
    }
    if let Ok(revision) = state.store.revision() {
        metrics::gauge!(STORE_REVISION).set(revision as f64);
    }
}

/// Counts a plan of `planner` (its wire name), `ok` or refused with `code`.
pub(crate) fn plan(planner: &'static str, outcome: std::result::Result<(), tonic::Code>) {
    let outcome = match outcome {
        Ok(()) => "ok",
        Err(code) => layer::code_name(code),
    };
    metrics::counter!(PLANS, "planner" => planner, "outcome" => outcome).increment(1);
}

/// Counts a navigation's event, by its kind's name.
pub(crate) fn navigation_event(event: &'static str) {
    metrics::counter!(NAVIGATION_EVENTS, "event" => event).increment(1);
}

/// Counts an in-memory cache's `hit` or `rebuilt`.
pub(crate) fn cache(cache: &'static str, outcome: &'static str) {
    metrics::counter!(CACHE, "cache" => cache, "outcome" => outcome).increment(1);
}
