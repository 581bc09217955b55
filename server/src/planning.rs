//! `spade.v1.Planner`: one-shot plans, and the navigation streams ([`crate::navigate`]).

use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use spade_planner::{PlanError, PlanOptions, Planner, PlannerKind};
use spade_proto::convert::{planner_from_wire, robot_pose_from_wire, route_to_wire};
use spade_proto::v1::{self, planner_server::Planner as PlannerRpc};
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

use crate::error::{InRequest, RpcError};
use crate::state::State;
use crate::{blocking, navigate};

/// `spade.v1.Planner` over one server's state.
pub struct PlannerService {
    state: Arc<State>,
}

impl PlannerService {
    pub(crate) fn new(state: Arc<State>) -> PlannerService {
        PlannerService { state }
    }
}

/// Options of a plan request: 0 means the default.
pub(crate) fn options(max_distance_m: f64, alternatives: u32) -> PlanOptions {
    let defaults = PlanOptions::default();
    PlanOptions {
        max_distance_m: if max_distance_m == 0.0 {
            defaults.max_distance_m
        } else {
            max_distance_m
        },
        alternatives: usize::try_from(alternatives).unwrap_or(usize::MAX),
        ..defaults
    }
}

/// The time a call may take: the client's `grpc-timeout`, else the server's default.
pub(crate) fn deadline<T>(request: &Request<T>, default_ms: u64) -> Duration {
    request
        .metadata()
        .get("grpc-timeout")
        .and_then(|value| value.to_str().ok())
        .and_then(parse_grpc_timeout)
        .unwrap_or(Duration::from_millis(default_ms))
}

/// `grpc-timeout` as the gRPC spec writes it: at most 8 digits and a unit (H, M, S, m, u, n).
fn parse_grpc_timeout(text: &str) -> Option<Duration> {
    let split = text.len().checked_sub(1)?;
    let (digits, unit) = (text.get(..split)?, text.get(split..)?);
    if digits.is_empty() || digits.len() > 8 {
        return None;
    }
    let value: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(value.saturating_mul(3600)),
        "M" => Duration::from_secs(value.saturating_mul(60)),
        "S" => Duration::from_secs(value),
        "m" => Duration::from_millis(value),
        "u" => Duration::from_micros(value),
        "n" => Duration::from_nanos(value),
        _ => return None,
    })
}

/// Plans `goal` from `start` with the planner `take` answers, gives the planner back to `state`
/// (a planner dropped on a store error is only a planner not reused), and answers with the route
/// and the revision it was planned at.
fn plan_with(
    state: &State,
    take: impl FnOnce() -> Result<Planner, PlanError>,
    start: [f64; 4],
    goal: &str,
    options: &PlanOptions,
) -> Result<v1::PlanResponse, RpcError> {
    let mut planner = take()?;
    let revision = state.store.revision()?;
    let route = planner.plan(&state.scene(), start, goal, options);
    state.give_back(planner);
    let route = route?;
    Ok(v1::PlanResponse {
        route: Some(route_to_wire(&route)),
        revision,
    })
}

#[tonic::async_trait]
impl PlannerRpc for PlannerService {
    async fn plan(
        &self,
        request: Request<v1::PlanRequest>,
    ) -> Result<Response<v1::PlanResponse>, Status> {
        const MESSAGE: &str = "PlanRequest";
        let limit = deadline(&request, self.state.limits.default_timeout_ms);
        let request = request.into_inner();
        let start = robot_pose_from_wire(&request.start, "start").in_request(MESSAGE)?;
        let kind = planner_from_wire(request.planner, "planner").in_request(MESSAGE)?;
        let options = options(request.max_distance_m, request.alternatives);
        if !kind.is_hierarchical() && options.alternatives > 0 {
            return Err(RpcError::invalid(
                MESSAGE,
                "alternatives",
                "only the spade and paper planners give alternatives",
            )
            .into());
        }
        // A plan that ends past the deadline is refused like one the deadline cut short: the
        // client has stopped waiting.
        let started = Instant::now();
        let late = |answer: v1::PlanResponse| {
            if started.elapsed() > limit {
                Err(RpcError::Timeout { limit }.into())
            } else {
                Ok(Response::new(answer))
            }
        };
        if kind == PlannerKind::Spade
            && options.alternatives == 0
            && let Some((_slot, index)) = self.state.inline_plan()
        {
            // The fast path: a spade plan on this worker (see `State::inline_plan`).
            let take = || self.state.planner_over(index, kind);
            return late(plan_with(
                &self.state,
                take,
                start,
                &request.goal,
                &options,
            )?);
        }
        let state = self.state.clone();
        let work = blocking(move || {
            plan_with(
                &state,
                || state.planner(kind),
                start,
                &request.goal,
                &options,
            )
        });
        match tokio::time::timeout(limit, work).await {
            Ok(answer) => late(answer?),
            Err(_) => Err(RpcError::Timeout { limit }.into()),
        }
    }

    type NavigateStream =
        Pin<Box<dyn Stream<Item = Result<v1::NavigateResponse, Status>> + Send + 'static>>;

    async fn navigate(
        &self,
        request: Request<Streaming<v1::NavigateRequest>>,
    ) -> Result<Response<Self::NavigateStream>, Status> {
        let stream = navigate::open(self.state.clone(), request.into_inner())?;
        Ok(Response::new(Box::pin(stream)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeouts_parse_as_the_spec_writes_them() {
        assert_eq!(parse_grpc_timeout("100m"), Some(Duration::from_millis(100)));
        assert_eq!(parse_grpc_timeout("2S"), Some(Duration::from_secs(2)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("5u"), Some(Duration::from_micros(5)));
        assert_eq!(parse_grpc_timeout("m"), None);
        assert_eq!(parse_grpc_timeout("123456789S"), None);
        assert_eq!(parse_grpc_timeout("10x"), None);
        assert_eq!(parse_grpc_timeout(""), None);
    }
}
