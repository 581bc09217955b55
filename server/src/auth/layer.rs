//! The one check of every call: a tower layer in front of all services, which reads the rpc's
//! path (a tonic `Interceptor` does not see it) and the `authorization: Bearer TOKEN` header,
//! and answers a refusal itself, before any service decodes the request.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, RwLock};
use std::task::{Context, Poll};

use tonic::Status;
use tonic::body::Body;

use super::access::{Access, access};
use super::tokens::{Roles, Tokens};

/// The tokens in force; swapped whole when the tokens file is reloaded.
#[derive(Debug, Default)]
pub struct Gate {
    tokens: RwLock<Arc<Tokens>>,
}

impl Gate {
    /// A gate that takes `tokens`.
    pub fn new(tokens: Tokens) -> Gate {
        Gate {
            tokens: RwLock::new(Arc::new(tokens)),
        }
    }

    /// The tokens in force.
    pub fn tokens(&self) -> Arc<Tokens> {
        match self.tokens.read() {
            Ok(tokens) => tokens.clone(),
            // A writer panicked while swapping an `Arc`: the value is whole either way.
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }

    /// Puts `tokens` in force: later calls are checked against them.
    pub fn replace(&self, tokens: Tokens) {
        let tokens = Arc::new(tokens);
        match self.tokens.write() {
            Ok(mut current) => *current = tokens,
            Err(poisoned) => *poisoned.into_inner() = tokens,
        }
    }

    /// Whether a call of `path` with these headers may go on: UNAUTHENTICATED without a token
    /// or with one the server does not know, PERMISSION_DENIED for a token of a role that may
    /// not call the rpc. No message repeats the token.
    pub fn check(&self, path: &str, headers: &http::HeaderMap) -> Result<(), Status> {
        let needed = match access(path) {
            Access::Open => return Ok(()),
            Access::Roles(roles) => roles,
        };
        let Some(token) = bearer(headers) else {
            return Err(Status::unauthenticated(
                "no bearer token: send the header `authorization: Bearer TOKEN`",
            ));
        };
        let roles = self.tokens().roles_of(token);
        if roles.is_empty() {
            return Err(Status::unauthenticated(
                "the bearer token is not valid here",
            ));
        }
        if roles.contains(super::Role::Admin) || needed.iter().any(|role| roles.contains(*role)) {
            return Ok(());
        }
        Err(Status::permission_denied(refusal(path, roles, needed)))
    }
}

/// The token of an `authorization: Bearer TOKEN` header (the scheme in any case).
fn bearer(headers: &http::HeaderMap) -> Option<&[u8]> {
    let value = headers.get(http::header::AUTHORIZATION)?.as_bytes();
    let (scheme, token) = value.split_at_checked(7)?;
    scheme
        .eq_ignore_ascii_case(b"bearer ")
        .then(|| token.trim_ascii())
}

/// Why a token's roles do not let it call `path`.
fn refusal(path: &str, roles: Roles, needed: &[super::Role]) -> String {
    let held: Vec<&str> = roles.iter().map(super::Role::as_str).collect();
    let needed: Vec<&str> = needed
        .iter()
        .copied()
        .chain([super::Role::Admin])
        .map(super::Role::as_str)
        .collect();
    format!(
        "a token of role {} may not call {}: it needs one of {}",
        held.join(", "),
        path.trim_start_matches('/'),
        needed.join(", ")
    )
}

/// The layer of [`Check`]; without a gate (no tokens configured) every call goes through.
#[derive(Clone, Debug, Default)]
pub struct CheckLayer {
    gate: Option<Arc<Gate>>,
}

impl CheckLayer {
    /// Calls checked by `gate`, or none checked.
    pub fn new(gate: Option<Arc<Gate>>) -> CheckLayer {
        CheckLayer { gate }
    }
}

impl<S> tower_layer::Layer<S> for CheckLayer {
    type Service = Check<S>;

    fn layer(&self, inner: S) -> Check<S> {
        Check {
            inner,
            gate: self.gate.clone(),
        }
    }
}

/// The services behind the check.
#[derive(Clone, Debug)]
pub struct Check<S> {
    inner: S,
    gate: Option<Arc<Gate>>,
}

impl<S, B> tower_service::Service<http::Request<B>> for Check<S>
where
    S: tower_service::Service<http::Request<B>, Response = http::Response<Body>>,
{
    type Response = http::Response<Body>;
    type Error = S::Error;
    type Future = Checked<S::Future>;

    fn poll_ready(&mut self, context: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(context)
    }

    fn call(&mut self, request: http::Request<B>) -> Self::Future {
        let refused = self
            .gate
            .as_ref()
            .and_then(|gate| gate.check(request.uri().path(), request.headers()).err());
        match refused {
            None => Checked::Passed {
                inner: self.inner.call(request),
            },
            Some(status) => {
                tracing::debug!(
                    path = request.uri().path(),
                    code = ?status.code(),
                    "call refused"
                );
                Checked::Refused {
                    response: Some(status.into_http()),
                }
            }
        }
    }
}

pin_project_lite::pin_project! {
    /// A call that passed the check (the service's answer), or its refusal.
    #[project = CheckedProjection]
    pub enum Checked<F> {
        /// The service answers.
        Passed { #[pin] inner: F },
        /// The refusal, until it is taken.
        Refused { response: Option<http::Response<Body>> },
    }
}

impl<F, E> Future for Checked<F>
where
    F: Future<Output = Result<http::Response<Body>, E>>,
{
    type Output = Result<http::Response<Body>, E>;

    fn poll(self: Pin<&mut Self>, context: &mut Context<'_>) -> Poll<Self::Output> {
        match self.project() {
            CheckedProjection::Passed { inner } => inner.poll(context),
            CheckedProjection::Refused { response } => match response.take() {
                Some(response) => Poll::Ready(Ok(response)),
                // Polled again after it answered: a caller's bug, answered the same way.
                None => Poll::Ready(Ok(Status::internal("polled after completion").into_http())),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const READER: &str = "reader-token-0123456789";

    fn headers(value: &str) -> http::HeaderMap {
        let mut headers = http::HeaderMap::new();
        headers.insert(
            http::header::AUTHORIZATION,
            value.parse().expect("a header value"),
        );
        headers
    }

    #[test]
    fn the_gate_refuses_by_code_and_names_the_role_needed() {
        let gate = Gate::new(Tokens::parse(&format!("read {READER}")).expect("tokens"));
        let health = "/grpc.health.v1.Health/Check";
        let plan = "/spade.v1.Planner/Plan";
        let batch = "/spade.v1.SceneGraph/ApplyBatch";
        assert!(gate.check(health, &http::HeaderMap::new()).is_ok());
        let none = gate
            .check(plan, &http::HeaderMap::new())
            .expect_err("no token");
        assert_eq!(none.code(), tonic::Code::Unauthenticated);
        let wrong = gate
            .check(plan, &headers("Bearer reader-token-9999999999"))
            .expect_err("a wrong token");
        assert_eq!(wrong.code(), tonic::Code::Unauthenticated);
        assert!(
            gate.check(plan, &headers(&format!("bearer {READER}")))
                .is_ok()
        );
        let denied = gate
            .check(batch, &headers(&format!("Bearer {READER}")))
            .expect_err("a reader cannot write");
        assert_eq!(denied.code(), tonic::Code::PermissionDenied);
        assert!(
            denied.message().contains("needs one of write, admin"),
            "{denied:?}"
        );
        assert!(!denied.message().contains(READER));
        let basic = gate
            .check(plan, &headers(&format!("Basic {READER}")))
            .expect_err("not a bearer token");
        assert_eq!(basic.code(), tonic::Code::Unauthenticated);
    }
}
