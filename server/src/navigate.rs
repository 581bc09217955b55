//! The `Navigate` stream: one task per stream, holding at most one [`Navigation`] (the current
//! goal). Each request is handled off the async executor; what it produced is sent in order:
//! the new events, a route update when the route changed, feedback after a robot state, and a
//! result when the goal ended. The task ends, and its session with it, when the client closes or
//! drops its side, when the client stops reading, when the client sends nothing for
//! [`Limits::navigation_idle_timeout_ms`](crate::Limits) (RESOURCE_EXHAUSTED: its slot is
//! freed for another robot), or when the server shuts down.
//!
//! A route is sent as soon as it is planned, its status write committed but maybe not yet
//! durable. A second task per stream ([`confirm_durable`]) waits for each such write on a
//! blocking thread, in order, and sends its `durable` message once the store's flush is done
//! (or failed), while the first goes on answering requests.

use std::sync::Arc;
use std::time::Instant;

use spade_geometry::Robot;
use spade_navigation::{
    EventKind, Navigation, NavigationConfig, NavigationError, Outcome, PendingDurable,
};
use spade_planner::{PlannerKind, RoutePose};
use spade_proto::WireError;
use spade_proto::convert::{
    aabb_from_wire, event_to_wire, global_route_to_wire, obstruction_from_wire, plan_failure,
    point_to_wire, robot_pose_from_wire, route_pose_to_wire, shown,
};
use spade_proto::v1::{self, navigate_request::Request as In, navigate_response::Response as Out};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Status, Streaming};
use tracing::Instrument;

use crate::error::{RpcError, store_code};
use crate::obstructions::{over_cost, points_bounds};
use crate::planning::options;
use crate::state::{NavigationSlot, State};

/// Messages buffered towards a client that reads slowly.
const OUTBOX: usize = 64;
const DEFAULT_RADIUS_M: f64 = 0.3;
const DEFAULT_HEIGHT_M: f64 = 1.2;
const DEFAULT_SPEED_M_PER_S: f64 = 1.0;
const MAP_HALF_EXTENTS_M: [f64; 3] = [30.0, 30.0, 20.0];
/// The local layer's budget: a way around that needs more expansions is no detour, and the
/// cascade goes on to replan.
const DETOUR_MAX_EXPANSIONS: u64 = 2_000;

/// Opens a navigation stream.
///
/// # Errors
/// RESOURCE_EXHAUSTED when [`crate::Limits::max_navigations`] streams are open.
pub(crate) fn open(
    state: Arc<State>,
    inbound: Streaming<v1::NavigateRequest>,
) -> Result<ReceiverStream<Result<v1::NavigateResponse, Status>>, RpcError> {
    let slot = state
        .navigation_slot()
        .ok_or(RpcError::TooManyNavigations {
            limit: state.navigations_limit(),
        })?;
    let (outbox, receiver) = mpsc::channel(OUTBOX);
    let (writes, to_confirm) = mpsc::unbounded_channel();
    let flushes = state.clone();
    let wait = move |write: PendingDurable| write.wait(&mut flushes.scene());
    // In the stream's span: what the navigation logs carries its request id.
    tokio::spawn(confirm_durable(wait, to_confirm, outbox.clone()).in_current_span());
    tokio::spawn(run(state, slot, inbound, outbox, writes).in_current_span());
    Ok(ReceiverStream::new(receiver))
}

/// The goal being navigated to.
struct Goal {
    seq: u64,
    navigation: Navigation,
    /// The robot its obstructions are checked for (their cost bounded as a `ReportObstacle`'s).
    robot: Robot,
    accepted: Instant,
    speed_m_per_s: f64,
    /// Events of the log already sent.
    sent: usize,
}

/// What one request leaves: the goal (if one is still active), the messages to send, and the
/// status writes their routes follow from, still to be made durable.
struct Handled {
    goal: Option<Goal>,
    messages: Vec<v1::NavigateResponse>,
    pending: Vec<Pending>,
}

impl Handled {
    fn new(goal: Option<Goal>, messages: Vec<v1::NavigateResponse>) -> Handled {
        Handled {
            goal,
            messages,
            pending: Vec::new(),
        }
    }
}

/// A status write a route was sent before it was durable, and the goal it was written for.
struct Pending {
    goal_seq: u64,
    write: PendingDurable,
}

/// The writes `goal`'s session committed and has not handed over yet.
fn take_pending(goal: &mut Goal) -> Vec<Pending> {
    let goal_seq = goal.seq;
    goal.navigation
        .take_pending_durable()
        .into_iter()
        .map(|write| Pending { goal_seq, write })
        .collect()
}

/// The status a navigation ends with when its next message cannot be read: INVALID_ARGUMENT for
/// a message that does not decode, tonic's own code for one over the size limit.
fn malformed(status: &Status) -> Status {
    let code = status.code();
    if code == tonic::Code::OutOfRange || code == tonic::Code::ResourceExhausted {
        return status.clone();
    }
    RpcError::invalid(
        "NavigateRequest",
        "request",
        format!("the message does not decode: {}", shown(status.message())),
    )
    .into()
}

async fn run(
    state: Arc<State>,
    slot: NavigationSlot,
    mut inbound: Streaming<v1::NavigateRequest>,
    outbox: mpsc::Sender<Result<v1::NavigateResponse, Status>>,
    writes: mpsc::UnboundedSender<Pending>,
) {
    let _slot = slot;
    let mut shutdown = state.shutdown.clone();
    let mut goal: Option<Goal> = None;
    let mut last_seq = 0;
    let idle_ms = state.limits.navigation_idle_timeout_ms;
    let idle = std::time::Duration::from_millis(idle_ms);
    loop {
        let message = tokio::select! {
            message = inbound.message() => message,
            _ = shutdown.changed() => {
                let _ = outbox.send(Err(RpcError::ShuttingDown.into())).await;
                break;
            }
            () = outbox.closed() => break,
            () = tokio::time::sleep(idle) => {
                tracing::debug!(idle_ms, "navigation stream idle: closed");
                // A client that reads nothing either is not waited for: the slot is freed.
                let _ = outbox.try_send(Err(RpcError::NavigationIdle { idle_ms }.into()));
                break;
            }
        };
        let request = match message {
            Ok(Some(request)) => request,
            // The client closed its side: the session ends.
            Ok(None) => break,
            // A message that does not decode (or a stream that broke, whose client reads no
            // more): the session ends with the client's error.
            Err(status) => {
                let _ = outbox.send(Err(malformed(&status))).await;
                break;
            }
        };
        let Some(request) = request.request else {
            let rejected = rejected(
                goal.as_ref().map_or(last_seq, |goal| goal.seq),
                "request",
                "required: one of goal, robot_state, obstruction, clear, cancel",
            );
            if outbox.send(Ok(rejected)).await.is_err() {
                break;
            }
            continue;
        };
        if let In::Goal(_) = &request {
            last_seq += 1;
        }
        let seq = last_seq;
        let worker = state.clone();
        let span = tracing::Span::current();
        let handled = tokio::task::spawn_blocking(move || {
            span.in_scope(|| handle(&worker, goal, request, seq))
        })
        .await;
        let handled = match handled {
            Ok(handled) => handled,
            Err(error) => {
                let _ = outbox.send(Err(RpcError::from(error).into())).await;
                break;
            }
        };
        goal = handled.goal;
        for message in handled.messages {
            // A client that stopped reading for as long as the idle timeout frees its slot.
            match tokio::time::timeout(idle, outbox.send(Ok(message))).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) | Err(_) => return,
            }
        }
        // After the answer that announced them: each `durable` follows its route.
        for pending in handled.pending {
            if writes.send(pending).is_err() {
                return;
            }
        }
    }
    tracing::debug!("navigation stream ended");
}

/// Waits with `wait` ([`PendingDurable::wait`] on the store), in the order written, until each
/// status write a route was sent before is durable (on a blocking thread: a flush is disk
/// work), and sends its `durable` message; ends when the stream's task has ended and every
/// write it handed over is confirmed, or the client is gone.
async fn confirm_durable<W>(
    wait: W,
    mut writes: mpsc::UnboundedReceiver<Pending>,
    outbox: mpsc::Sender<Result<v1::NavigateResponse, Status>>,
) where
    W: Fn(PendingDurable) -> spade_navigation::Result<u64> + Clone + Send + 'static,
{
    while let Some(pending) = writes.recv().await {
        let wait = wait.clone();
        let write = pending.write.clone();
        let waited = tokio::task::spawn_blocking(move || wait(write)).await;
        let durable = match waited {
            Ok(Ok(_micros)) => durable(pending.write.revision, None),
            Ok(Err(error)) => durable(pending.write.revision, Some(&error)),
            Err(error) => {
                let _ = outbox.send(Err(RpcError::from(error).into())).await;
                return;
            }
        };
        if outbox
            .send(Ok(message(pending.goal_seq, Out::Durable(durable))))
            .await
            .is_err()
        {
            return;
        }
    }
}

/// The `durable` message of the write of `revision`: durable, or its flush failed with `error`.
fn durable(revision: u64, error: Option<&NavigationError>) -> v1::Durable {
    let Some(error) = error else {
        return v1::Durable {
            revision,
            failure: None,
            code: 0,
        };
    };
    tracing::error!(error = %error, "a navigation's status write was not made durable");
    let code = std::error::Error::source(error)
        .and_then(|source| source.downcast_ref::<spade_storage::Error>())
        .map_or(tonic::Code::Internal, store_code);
    v1::Durable {
        revision,
        failure: Some(v1::PlanFailure {
            reason: v1::FailureReason::Internal.into(),
            message: with_sources(error),
            ..v1::PlanFailure::default()
        }),
        code: code as i32,
    }
}

/// `error` and its sources, `: `-separated.
fn with_sources(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

fn message(goal_seq: u64, response: Out) -> v1::NavigateResponse {
    v1::NavigateResponse {
        goal_seq,
        response: Some(response),
    }
}

fn rejected(goal_seq: u64, field: &str, reason: &str) -> v1::NavigateResponse {
    let failure = v1::PlanFailure {
        reason: v1::FailureReason::RequestInvalid.into(),
        message: format!("spade.v1.NavigateRequest.{field}: {reason}"),
        field: field.to_owned(),
        ..v1::PlanFailure::default()
    };
    message(
        goal_seq,
        Out::Rejected(v1::RequestRejected {
            failure: Some(failure),
        }),
    )
}

/// The rejection of a request field that does not convert.
fn wire_rejected(goal_seq: u64, error: &WireError) -> Box<v1::NavigateResponse> {
    Box::new(rejected(goal_seq, &error.field, &error.kind.to_string()))
}

fn result(
    goal_seq: u64,
    code: v1::ResultCode,
    failure: Option<v1::PlanFailure>,
) -> v1::NavigateResponse {
    message(
        goal_seq,
        Out::Result(v1::NavigationResult {
            code: code.into(),
            pose_id: 0,
            failure,
        }),
    )
}

/// The typed failure of a navigation error, and whether the goal can go on after it.
fn navigation_failure(error: &NavigationError, field: &str) -> (v1::PlanFailure, bool) {
    match error {
        NavigationError::Plan(plan) => {
            let mut failure = plan_failure(plan);
            if failure.field.is_empty() {
                field.clone_into(&mut failure.field);
            }
            (failure, true)
        }
        NavigationError::Geometry(geometry) => (
            v1::PlanFailure {
                reason: v1::FailureReason::RequestInvalid.into(),
                message: format!("spade.v1.NavigateRequest.{field}: {geometry}"),
                field: field.to_owned(),
                ..v1::PlanFailure::default()
            },
            true,
        ),
        NavigationError::Ended { .. } => (
            v1::PlanFailure {
                reason: v1::FailureReason::RequestInvalid.into(),
                message: error.to_string(),
                field: field.to_owned(),
                ..v1::PlanFailure::default()
            },
            false,
        ),
        NavigationError::Write { .. }
        | NavigationError::NotDurable { .. }
        | NavigationError::Inconsistent { .. } => {
            tracing::error!(error = %error, "navigation failed");
            (
                v1::PlanFailure {
                    reason: v1::FailureReason::Internal.into(),
                    message: error.to_string(),
                    ..v1::PlanFailure::default()
                },
                false,
            )
        }
    }
}

fn handle(state: &State, goal: Option<Goal>, request: In, seq: u64) -> Handled {
    match request {
        In::Goal(new_goal) => {
            let mut messages = Vec::new();
            if let Some(old) = goal {
                messages.push(result(old.seq, v1::ResultCode::Preempted, None));
            }
            let started = start(state, &new_goal, seq);
            messages.extend(started.messages);
            Handled {
                goal: started.goal,
                messages,
                pending: started.pending,
            }
        }
        In::Cancel(_) => match goal {
            Some(goal) => {
                Handled::new(None, vec![result(goal.seq, v1::ResultCode::Canceled, None)])
            }
            None => Handled::new(None, vec![rejected(seq, "cancel", "no goal is active")]),
        },
        In::RobotState(pose) => with_goal(goal, seq, "robot_state", |goal| {
            let pose = robot_pose_from_wire(&Some(pose), "robot_state")
                .map_err(|error| wire_rejected(goal.seq, &error))?;
            let mut scene = state.scene();
            let outcome = goal.navigation.robot_localised(&mut scene, pose);
            state.offer_overlay(goal.navigation.planner());
            Ok(outcome)
        }),
        In::Obstruction(report) => with_goal(goal, seq, "obstruction", |goal| {
            let obstruction = obstruction_from_wire(&report, "obstruction")
                .map_err(|error| wire_rejected(goal.seq, &error))?;
            if let spade_navigation::Obstruction::Points(points) = &obstruction
                && points.len() > state.limits.max_points_per_report
            {
                return Err(Box::new(rejected(
                    goal.seq,
                    "obstruction.points",
                    &format!(
                        "{} points, more than this server's limit of {}",
                        points.len(),
                        state.limits.max_points_per_report
                    ),
                )));
            }
            let bounds = match &obstruction {
                spade_navigation::Obstruction::Box { min_m, max_m } => Some((*min_m, *max_m)),
                spade_navigation::Obstruction::Points(points) => Some(points_bounds(points)),
                spade_navigation::Obstruction::Edge(_) => None,
            };
            if let Some(reason) =
                bounds.and_then(|bounds| over_cost(bounds, &goal.robot, &state.limits))
            {
                return Err(Box::new(rejected(goal.seq, "obstruction", &reason)));
            }
            let mut scene = state.scene();
            let outcome = goal
                .navigation
                .report_obstruction(&mut scene, &obstruction)
                .map(|_| ());
            state.offer_overlay(goal.navigation.planner());
            Ok(outcome)
        }),
        In::Clear(aabb) => with_goal(goal, seq, "clear", |goal| {
            let (min_m, max_m) = aabb_from_wire(&Some(aabb), "clear")
                .map_err(|error| wire_rejected(goal.seq, &error))?;
            if let Some(reason) = over_cost((min_m, max_m), &goal.robot, &state.limits) {
                return Err(Box::new(rejected(goal.seq, "clear", &reason)));
            }
            let mut scene = state.scene();
            let outcome = goal
                .navigation
                .report_clear(&mut scene, min_m, max_m)
                .map(|_| ());
            state.offer_overlay(goal.navigation.planner());
            Ok(outcome)
        }),
    }
}

/// Runs `act` on the active goal and reports what it did; a request without a goal is
/// rejected. `act` answers the navigation's result, or a message that rejects the request
/// before the navigation saw it.
fn with_goal(
    goal: Option<Goal>,
    seq: u64,
    field: &str,
    act: impl FnOnce(&mut Goal) -> Result<spade_navigation::Result<()>, Box<v1::NavigateResponse>>,
) -> Handled {
    let Some(mut goal) = goal else {
        return Handled::new(
            None,
            vec![rejected(seq, field, "no goal is active: send a goal first")],
        );
    };
    let outcome = match act(&mut goal) {
        Ok(done) => done,
        Err(rejection) => return Handled::new(Some(goal), vec![*rejection]),
    };
    let mut messages = Vec::new();
    if let Err(error) = outcome {
        let (failure, goes_on) = navigation_failure(&error, field);
        if goes_on {
            messages.push(message(
                goal.seq,
                Out::Rejected(v1::RequestRejected {
                    failure: Some(failure),
                }),
            ));
        } else {
            messages.push(result(goal.seq, v1::ResultCode::Failed, Some(failure)));
            // Writes the session committed before it failed are still made durable.
            return Handled {
                pending: take_pending(&mut goal),
                goal: None,
                messages,
            };
        }
    }
    report(goal, messages)
}

fn start(state: &State, request: &v1::NavigateGoal, seq: u64) -> Handled {
    let failed = |failure: v1::PlanFailure| {
        Handled::new(
            None,
            vec![result(seq, v1::ResultCode::Failed, Some(failure))],
        )
    };
    let invalid = |field: &str, reason: String| {
        failed(v1::PlanFailure {
            reason: v1::FailureReason::RequestInvalid.into(),
            message: format!("spade.v1.NavigateRequest.goal.{field}: {reason}"),
            field: format!("goal.{field}"),
            ..v1::PlanFailure::default()
        })
    };
    let start = match robot_pose_from_wire(&request.start, "start") {
        Ok(start) => start,
        Err(error) => return invalid(&error.field, error.kind.to_string()),
    };
    let or_default = |value: f64, default: f64| if value == 0.0 { default } else { value };
    let speed_m_per_s = or_default(request.speed_m_per_s, DEFAULT_SPEED_M_PER_S);
    if !(speed_m_per_s.is_finite() && speed_m_per_s > 0.0) {
        return invalid(
            "speed_m_per_s",
            format!("must be finite and > 0, got {speed_m_per_s}"),
        );
    }
    let radius_m = or_default(request.robot_radius_m, DEFAULT_RADIUS_M);
    let height_m = or_default(request.robot_height_m, DEFAULT_HEIGHT_M.max(2.0 * radius_m));
    let robot = match Robot::capsule(radius_m, height_m) {
        Ok(robot) => robot,
        Err(error) => return invalid("robot_radius_m", error.to_string()),
    };
    let mut config = NavigationConfig::for_robot(robot);
    config.plan = options(request.max_distance_m, 0);
    // A street crossing of a generated city is up to 32 m long: the window must hold it and
    // what the robot perceives beyond it (as the simulation's missions do).
    config.map.half_extents_m = MAP_HALF_EXTENTS_M;
    config.search.max_expansions = DETOUR_MAX_EXPANSIONS;
    let planner = match state.planner(PlannerKind::Spade) {
        Ok(planner) => planner,
        Err(error) => return failed(plan_failure(&error)),
    };
    let mut scene = state.scene();
    match Navigation::start(&mut scene, planner, config, &request.goal, start) {
        Ok(navigation) => {
            let goal = Goal {
                seq,
                navigation,
                robot,
                accepted: Instant::now(),
                speed_m_per_s,
                sent: 0,
            };
            report(goal, Vec::new())
        }
        Err(error) => failed(navigation_failure(&error, "goal").0),
    }
}

/// The goal's new events, a route update if the route changed, feedback, and the result if the
/// goal ended: every request is answered by messages that end with exactly one feedback (the goal
/// goes on), result (it ended) or rejection. The writes the new routes follow from go with them,
/// to be confirmed durable after.
fn report(mut goal: Goal, mut messages: Vec<v1::NavigateResponse>) -> Handled {
    let pending = take_pending(&mut goal);
    let events = goal.navigation.events();
    let new = events.get(goal.sent..).unwrap_or(&[]);
    let route_changed = new.iter().any(|event| match event.kind {
        EventKind::Plan { .. }
        | EventKind::GeometricDetour { .. }
        | EventKind::LocalReplan { .. }
        | EventKind::GlobalReplan { .. } => true,
        EventKind::Reached { .. } | EventKind::Unreachable { .. } => false,
    });
    for event in new {
        crate::telemetry::navigation_event(event.kind.name());
        messages.push(message(goal.seq, Out::Event(event_to_wire(event))));
    }
    goal.sent = events.len();
    let ended = goal.navigation.outcome().cloned();
    if route_changed && ended.is_none() {
        messages.push(message(
            goal.seq,
            Out::Route(route_update(&goal.navigation)),
        ));
    }
    if ended.is_none() {
        messages.push(message(goal.seq, Out::Feedback(progress(&goal))));
    }
    match ended {
        None => Handled {
            goal: Some(goal),
            messages,
            pending,
        },
        Some(Outcome::Reached { pose }) => {
            messages.push(message(
                goal.seq,
                Out::Result(v1::NavigationResult {
                    code: v1::ResultCode::Reached.into(),
                    pose_id: pose.0,
                    failure: None,
                }),
            ));
            Handled {
                goal: None,
                messages,
                pending,
            }
        }
        Some(Outcome::Unreachable {
            blocked_edges,
            reason,
        }) => {
            let failure = v1::PlanFailure {
                reason: v1::FailureReason::NoValidPath.into(),
                message: reason,
                blocked_edge_ids: blocked_edges.iter().map(|edge| edge.0).collect(),
                ..v1::PlanFailure::default()
            };
            messages.push(result(goal.seq, v1::ResultCode::Unreachable, Some(failure)));
            Handled {
                goal: None,
                messages,
                pending,
            }
        }
    }
}

fn route_update(navigation: &Navigation) -> v1::RouteUpdate {
    let remaining: &[RoutePose] = navigation.remaining_poses();
    let (targets, cost_m) = navigation.global_route();
    v1::RouteUpdate {
        global_route: Some(global_route_to_wire(targets, cost_m)),
        local: remaining.iter().map(route_pose_to_wire).collect(),
        waypoints: navigation
            .waypoints_m()
            .into_iter()
            .map(point_to_wire)
            .collect(),
    }
}

fn polyline_length_m(points: &[[f64; 3]]) -> f64 {
    points
        .windows(2)
        .map(|pair| match pair {
            [a, b] => {
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            }
            _ => 0.0,
        })
        .sum()
}

fn progress(goal: &Goal) -> v1::Feedback {
    let navigation = &goal.navigation;
    let mut replans = 0u32;
    let mut detours = 0u32;
    for event in navigation.events() {
        match event.kind {
            EventKind::LocalReplan { .. } | EventKind::GlobalReplan { .. } => replans += 1,
            EventKind::GeometricDetour { .. } => detours += 1,
            EventKind::Plan { .. } | EventKind::Reached { .. } | EventKind::Unreachable { .. } => {}
        }
    }
    let distance_remaining_m = if navigation.outcome().is_some() {
        0.0
    } else {
        polyline_length_m(&navigation.waypoints_m()) + navigation.global_cost_after_segment_m()
    };
    v1::Feedback {
        current_pose_id: navigation.at().pose.0,
        distance_remaining_m,
        estimated_time_remaining_s: distance_remaining_m / goal.speed_m_per_s,
        number_of_replans: replans,
        number_of_detours: detours,
        navigation_time_s: goal.accepted.elapsed().as_secs_f64(),
    }
}

#[cfg(test)]
mod tests;
