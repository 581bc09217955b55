//! The one layer in front of every service that gives each call its request id, runs it in an
//! `rpc` span carrying the id and the method, and counts it by method and code with its latency.
//!
//! The id is the client's `x-request-id` when that is 1 to 64 letters, digits, `-`, `_`, `.` or
//! `:` (so that a caller's trace id follows the call into our logs), else a new one unique to this
//! process; either way it goes back in the response's `x-request-id` header. A call's code is
//! read where gRPC puts it: the response headers for an answer without a body (a refusal), else
//! the trailers at the end of the body; a body dropped before its end (the client went away) is
//! counted `CANCELLED`. The `method` label is the rpc's path for the rpcs the server serves and
//! `other` for any other path, so that no client can grow the label set.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use http::HeaderValue;
use tonic::body::Body;
use tracing::Instrument;

use super::{RPC_REQUESTS, RPC_SECONDS};

/// The request id's header, in requests and responses.
pub const REQUEST_ID: &str = "x-request-id";

/// The longest request id taken from a client.
const MAX_CLIENT_ID: usize = 64;

/// The request id of a response (or request), if it has one.
pub fn request_id_of(headers: &http::HeaderMap) -> Option<&str> {
    headers.get(REQUEST_ID)?.to_str().ok()
}

/// The ids this process makes: a prefix from its start time, then a sequence number.
#[derive(Debug)]
struct Ids {
    prefix: String,
    next: AtomicU64,
}

impl Ids {
    fn new() -> Ids {
        let started = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |since| since.as_micros());
        // The low bits of the start time in microseconds, and the process: two servers started
        // in the same second still differ.
        let prefix = format!("{:08x}{:04x}", started as u32, std::process::id() as u16);
        Ids {
            prefix,
            next: AtomicU64::new(1),
        }
    }

    /// The client's id if it is a usable one, else a new one.
    fn of(&self, headers: &http::HeaderMap) -> String {
        if let Some(id) = request_id_of(headers)
            && (1..=MAX_CLIENT_ID).contains(&id.len())
            && id
                .bytes()
                .all(|byte| byte.is_ascii_alphanumeric() || b"-_.:".contains(&byte))
        {
            return id.to_owned();
        }
        let seq = self.next.fetch_add(1, Ordering::Relaxed);
        format!("{}-{seq}", self.prefix)
    }
}

/// The layer of [`RequestIds`].
#[derive(Clone, Debug)]
pub struct RequestLayer {
    ids: Arc<Ids>,
}

impl RequestLayer {
    /// Ids made fresh for this server.
    pub fn new() -> RequestLayer {
        RequestLayer {
            ids: Arc::new(Ids::new()),
        }
    }
}

impl Default for RequestLayer {
    fn default() -> RequestLayer {
        RequestLayer::new()
    }
}

impl<S> tower_layer::Layer<S> for RequestLayer {
    type Service = RequestIds<S>;

    fn layer(&self, inner: S) -> RequestIds<S> {
        RequestIds {
            inner,
            ids: self.ids.clone(),
        }
    }
}

/// The services behind the layer.
#[derive(Clone, Debug)]
pub struct RequestIds<S> {
    inner: S,
    ids: Arc<Ids>,
}

impl<S, B> tower_service::Service<http::Request<B>> for RequestIds<S>
where
    S: tower_service::Service<http::Request<B>, Response = http::Response<Body>>,
{
    type Response = http::Response<Body>;
    type Error = S::Error;
    type Future = Answered<tracing::instrument::Instrumented<S::Future>>;

    fn poll_ready(&mut self, context: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(context)
    }

    fn call(&mut self, request: http::Request<B>) -> Self::Future {
        let id = self.ids.of(request.headers());
        let method = method_label(request.uri().path());
        let span = tracing::info_span!("rpc", method, request_id = %id);
        let inner = {
            let _entered = span.enter();
            self.inner.call(request)
        };
        Answered {
            inner: inner.instrument(span),
            id: HeaderValue::from_str(&id).ok(),
            meter: Some(Meter {
                method,
                id,
                started: Instant::now(),
                done: false,
            }),
        }
    }
}

/// The label of the rpc at `path`: its path without the leading `/` for a served rpc, `other`
/// for any other path.
fn method_label(path: &str) -> &'static str {
    crate::auth::access::RPCS
        .iter()
        .find(|(rpc, _)| *rpc == path)
        .map_or("other", |(rpc, _)| rpc.trim_start_matches('/'))
}

/// Counts one call when its code is known, once, and logs it (at debug: one line per call).
#[derive(Debug)]
struct Meter {
    method: &'static str,
    id: String,
    started: Instant,
    done: bool,
}

impl Meter {
    fn finish(&mut self, code: &'static str) {
        if std::mem::replace(&mut self.done, true) {
            return;
        }
        let took = self.started.elapsed();
        let labels = [("method", self.method), ("code", code)];
        metrics::counter!(RPC_REQUESTS, &labels).increment(1);
        metrics::histogram!(RPC_SECONDS, &labels).record(took.as_secs_f64());
        tracing::debug!(
            method = self.method,
            request_id = %self.id,
            code,
            took_us = took.as_micros() as u64,
            "answered"
        );
    }
}

impl Drop for Meter {
    fn drop(&mut self) {
        self.finish("CANCELLED");
    }
}

pin_project_lite::pin_project! {
    /// A call on its way: the service's answer, then its id and its meter put on the response.
    pub struct Answered<F> {
        #[pin]
        inner: F,
        meter: Option<Meter>,
        id: Option<HeaderValue>,
    }
}

impl<F, E> Future for Answered<F>
where
    F: Future<Output = Result<http::Response<Body>, E>>,
{
    type Output = Result<http::Response<Body>, E>;

    fn poll(self: Pin<&mut Self>, context: &mut Context<'_>) -> Poll<Self::Output> {
        let this = self.project();
        let answer = match this.inner.poll(context) {
            Poll::Pending => return Poll::Pending,
            Poll::Ready(answer) => answer,
        };
        let Some(mut meter) = this.meter.take() else {
            return Poll::Ready(answer);
        };
        let mut response = match answer {
            Ok(response) => response,
            Err(error) => {
                meter.finish("INTERNAL");
                return Poll::Ready(Err(error));
            }
        };
        if let Some(id) = this.id.take() {
            response.headers_mut().insert(REQUEST_ID, id);
        }
        if let Some(code) = code_of(response.headers()) {
            // An answer without a body: the code is in the headers.
            meter.finish(code);
            return Poll::Ready(Ok(response));
        }
        Poll::Ready(Ok(
            response.map(|body| Body::new(Metered { inner: body, meter }))
        ))
    }
}

pin_project_lite::pin_project! {
    /// A response body that counts its call when its trailers (or its end) come.
    struct Metered {
        #[pin]
        inner: Body,
        meter: Meter,
    }
}

impl http_body::Body for Metered {
    type Data = <Body as http_body::Body>::Data;
    type Error = <Body as http_body::Body>::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        context: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        let this = self.project();
        let frame = this.inner.poll_frame(context);
        match &frame {
            Poll::Ready(Some(Ok(frame))) => {
                if let Some(trailers) = frame.trailers_ref() {
                    this.meter.finish(code_of(trailers).unwrap_or("UNKNOWN"));
                }
            }
            Poll::Ready(Some(Err(status))) => this.meter.finish(code_name(status.code())),
            // The end without trailers: gRPC always sends them, so the answer was cut short.
            Poll::Ready(None) => this.meter.finish("UNKNOWN"),
            Poll::Pending => {}
        }
        frame
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

/// The gRPC code in `headers` (a `grpc-status`), by name.
fn code_of(headers: &http::HeaderMap) -> Option<&'static str> {
    let status = headers.get("grpc-status")?;
    Some(code_name(tonic::Code::from_bytes(status.as_bytes())))
}

/// A code's canonical name, as gRPC's documentation spells it.
pub fn code_name(code: tonic::Code) -> &'static str {
    use tonic::Code;
    match code {
        Code::Ok => "OK",
        Code::Cancelled => "CANCELLED",
        Code::Unknown => "UNKNOWN",
        Code::InvalidArgument => "INVALID_ARGUMENT",
        Code::DeadlineExceeded => "DEADLINE_EXCEEDED",
        Code::NotFound => "NOT_FOUND",
        Code::AlreadyExists => "ALREADY_EXISTS",
        Code::PermissionDenied => "PERMISSION_DENIED",
        Code::ResourceExhausted => "RESOURCE_EXHAUSTED",
        Code::FailedPrecondition => "FAILED_PRECONDITION",
        Code::Aborted => "ABORTED",
        Code::OutOfRange => "OUT_OF_RANGE",
        Code::Unimplemented => "UNIMPLEMENTED",
        Code::Internal => "INTERNAL",
        Code::Unavailable => "UNAVAILABLE",
        Code::DataLoss => "DATA_LOSS",
        Code::Unauthenticated => "UNAUTHENTICATED",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_id(value: &str) -> http::HeaderMap {
        let mut headers = http::HeaderMap::new();
        headers.insert(REQUEST_ID, value.parse().expect("a header value"));
        headers
    }

    #[test]
    fn a_clients_id_is_kept_when_usable_and_replaced_when_not() {
        let ids = Ids::new();
        assert_eq!(
            ids.of(&with_id("trace-4bf92f35.00f0:7")),
            "trace-4bf92f35.00f0:7"
        );
        let made = ids.of(&http::HeaderMap::new());
        assert!(made.starts_with(&ids.prefix), "{made}");
        let next = ids.of(&http::HeaderMap::new());
        assert_ne!(made, next, "each call gets its own id");
        for unusable in ["", "has space", "semi;colon", &"x".repeat(65)] {
            let id = ids.of(&with_id(unusable));
            assert!(
                id.starts_with(&ids.prefix),
                "{unusable:?} was kept as {id:?}"
            );
        }
    }

    #[test]
    fn only_served_rpcs_are_labelled_by_path() {
        assert_eq!(
            method_label("/spade.v1.Planner/Plan"),
            "spade.v1.Planner/Plan"
        );
        assert_eq!(method_label("/spade.v1.Planner/Nope"), "other");
        assert_eq!(method_label("/"), "other");
    }

    #[test]
    fn codes_are_read_from_grpc_status() {
        let mut headers = http::HeaderMap::new();
        assert_eq!(code_of(&headers), None);
        headers.insert("grpc-status", HeaderValue::from_static("8"));
        assert_eq!(code_of(&headers), Some("RESOURCE_EXHAUSTED"));
        headers.insert("grpc-status", HeaderValue::from_static("junk"));
        assert_eq!(code_of(&headers), Some("UNKNOWN"));
    }
}
