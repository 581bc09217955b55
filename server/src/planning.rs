//! `spade.v1.Planner`: one-shot plans, and the navigation streams ([`crate::navigate`]).

use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use spade_planner::{PlanError, PlanOptions, Planner, PlannerKind};
use spade_proto::convert::{planner_from_wire, robot_pose_from_wire, route_to_wire};
use spade_proto::v1::{self, planner_server::Planner as PlannerRpc};
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

use crate::deadline::Deadline;
use crate::error::{InRequest, RpcError};
use crate::state::State;
use crate::{blocking, navigate, telemetry};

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

/// Refuses alternatives that would cost more than [`crate::Limits::max_yen_work`]: Yen's k
/// (`alternatives + 1`) times the map's targets.
///
/// # Errors
/// [`RpcError::OverLimit`]; the index's errors.
fn yen_within(state: &State, alternatives: usize) -> Result<(), RpcError> {
    if alternatives == 0 {
        return Ok(());
    }
    let targets = state.index()?.target_ids().len();
    let k = alternatives.saturating_add(1);
    let work = u64::try_from(k.saturating_mul(targets)).unwrap_or(u64::MAX);
    let limit = state.limits.max_yen_work;
    if work > limit {
        return Err(RpcError::OverLimit {
            message: "PlanRequest",
            field: "alternatives",
            cost: format!("{k} routes (Yen's k) x {targets} targets = {work}"),
            limit: "max_yen_work",
            value: limit,
        });
    }
    Ok(())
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

impl PlannerService {
    /// A plan's answer: the route, or the refusal.
    async fn answer_plan(
        &self,
        request: Request<v1::PlanRequest>,
    ) -> Result<Response<v1::PlanResponse>, Status> {
        const MESSAGE: &str = "PlanRequest";
        let limit = Deadline::of(&request, self.state.limits.default_timeout_ms).limit;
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
            yen_within(&state, options.alternatives)?;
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
}

#[tonic::async_trait]
impl PlannerRpc for PlannerService {
    async fn plan(
        &self,
        request: Request<v1::PlanRequest>,
    ) -> Result<Response<v1::PlanResponse>, Status> {
        let planner = planner_from_wire(request.get_ref().planner, "planner")
            .map_or("invalid", PlannerKind::as_str);
        let answer = self.answer_plan(request).await;
        telemetry::plan(planner, answer.as_ref().map(|_| ()).map_err(Status::code));
        answer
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
