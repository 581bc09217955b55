//! `spade.v1.Planner`: one-shot plans and navigation streams, and their refusals.

use std::pin::Pin;

use spade_proto::v1::{
    self, navigate_request::Request as In, navigate_response::Response as Out,
    planner_server::Planner,
};
use spade_server::Limits;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::{Stream, StreamExt};
use tonic::codec::{EncodeBody, Streaming};
use tonic::{Code, Request, Status};
use tonic_prost::{ProstDecoder, ProstEncoder};

use crate::support::{Fixture, answer, failure, pose_at, refused};

fn plan_request(fixture: &Fixture, goal: &str) -> v1::PlanRequest {
    v1::PlanRequest {
        start: Some(fixture.start_at(fixture.targets()[0])),
        goal: goal.to_owned(),
        ..v1::PlanRequest::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plan_answers_a_route_to_the_goal_on_the_async_worker_and_on_the_blocking_pool() {
    let fixture = Fixture::new();
    let last = fixture.targets()[3];
    for planner in [v1::PlannerKind::Spade, v1::PlannerKind::Flat] {
        let request = v1::PlanRequest {
            planner: planner.into(),
            ..plan_request(&fixture, &format!("GoTo {}", last.name))
        };
        let planned = answer(
            fixture.services.planner.plan(Request::new(request)).await,
            "a route",
        );
        let route = planned.route.expect("a route");
        assert_eq!(route.terminal_target_id, last.id.0, "{planner:?}");
        assert_eq!(planned.revision, 1);
    }
}

#[tokio::test]
async fn plan_refuses_with_the_code_and_typed_failure_of_what_is_wrong() {
    let fixture = Fixture::new();
    let planner = &fixture.services.planner;
    let misspelt = format!("GoTo {}zz", fixture.targets()[1].name);
    let status = refused(
        planner
            .plan(Request::new(plan_request(&fixture, &misspelt)))
            .await,
        Code::NotFound,
        "unknown target",
    );
    let unknown = failure(&status);
    assert_eq!(unknown.reason(), v1::FailureReason::GoalUnknown);
    assert!(unknown.candidates.contains(&fixture.targets()[1].name));

    let flat_alternatives = v1::PlanRequest {
        planner: v1::PlannerKind::Flat.into(),
        alternatives: 2,
        ..plan_request(&fixture, "GoTo anything")
    };
    refused(
        planner.plan(Request::new(flat_alternatives)).await,
        Code::InvalidArgument,
        "spade.v1.PlanRequest.alternatives: only the spade and paper planners give alternatives",
    );
    let far = v1::PlanRequest {
        start: Some(pose_at([1e5, 1e5, 0.0])),
        ..plan_request(&fixture, "GoTo anything")
    };
    let status = refused(
        planner.plan(Request::new(far)).await,
        Code::FailedPrecondition,
        "nearest pose",
    );
    assert_eq!(
        failure(&status).reason(),
        v1::FailureReason::StartNotLocalizable
    );
}

#[tokio::test]
async fn a_plan_past_its_deadline_is_refused_as_a_timeout() {
    let fixture = Fixture::new();
    let goal = format!("GoTo {}", fixture.targets()[3].name);
    let mut request = Request::new(plan_request(&fixture, &goal));
    request
        .metadata_mut()
        .insert("grpc-timeout", "1n".parse().expect("a timeout"));
    let status = refused(
        fixture.services.planner.plan(request).await,
        Code::DeadlineExceeded,
        "the plan did not finish within the deadline of 1ns",
    );
    assert_eq!(failure(&status).reason(), v1::FailureReason::Timeout);
}

/// The server's side of a navigation stream.
type Responses = Pin<Box<dyn Stream<Item = Result<v1::NavigateResponse, Status>> + Send>>;

/// A navigation stream driven in lockstep, as a client over the network would: each request is
/// answered by messages that end with one feedback, result or rejection.
struct Navigator {
    requests: mpsc::Sender<Result<v1::NavigateRequest, Status>>,
    responses: Responses,
}

/// The request stream of `receiver`, encoded and decoded as the transport would.
fn inbound(
    receiver: mpsc::Receiver<Result<v1::NavigateRequest, Status>>,
) -> Streaming<v1::NavigateRequest> {
    let body = EncodeBody::new_client(
        ProstEncoder::<v1::NavigateRequest>::default(),
        ReceiverStream::new(receiver),
        None,
        None,
    );
    Streaming::new_request(
        ProstDecoder::<v1::NavigateRequest>::default(),
        body,
        None,
        None,
    )
}

impl Navigator {
    /// Opens a stream, or answers the refusal.
    async fn open(fixture: &Fixture) -> Result<Navigator, Status> {
        let (requests, receiver) = mpsc::channel(8);
        let responses = fixture
            .services
            .planner
            .navigate(Request::new(inbound(receiver)))
            .await?
            .into_inner();
        Ok(Navigator {
            requests,
            responses,
        })
    }

    /// Sends `request` and answers every message up to the one that ends its answer.
    async fn exchange(&mut self, request: In) -> Vec<Out> {
        let request = v1::NavigateRequest {
            request: Some(request),
        };
        self.requests
            .send(Ok(request))
            .await
            .expect("the stream is open");
        let mut answer = Vec::new();
        while let Some(message) = self.responses.next().await {
            let message = message.expect("a message, not an error");
            let response = message.response.expect("a response");
            let ends = matches!(
                response,
                Out::Feedback(_) | Out::Result(_) | Out::Rejected(_)
            );
            answer.push(response);
            if ends {
                return answer;
            }
        }
        panic!("the stream ended after {answer:?}");
    }
}

fn goal(fixture: &Fixture, goal: &str) -> In {
    In::Goal(v1::NavigateGoal {
        goal: goal.to_owned(),
        start: Some(fixture.start_at(fixture.targets()[0])),
        ..v1::NavigateGoal::default()
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navigate_plans_a_goal_and_ends_it_on_cancel() {
    let fixture = Fixture::new();
    let mut navigator = Navigator::open(&fixture).await.expect("a stream");
    let last = &fixture.targets()[3].name;
    let started = navigator
        .exchange(goal(&fixture, &format!("GoTo {last}")))
        .await;
    assert!(
        matches!(started.first(), Some(Out::Event(event)) if event.kind() == v1::EventKind::Plan),
        "{started:?}"
    );
    assert!(
        started
            .iter()
            .any(|message| matches!(message, Out::Route(_)))
    );
    assert!(
        matches!(started.last(), Some(Out::Feedback(_))),
        "{started:?}"
    );
    let cancelled = navigator.exchange(In::Cancel(v1::Cancel {})).await;
    let Some(Out::Result(result)) = cancelled.last() else {
        panic!("no result: {cancelled:?}");
    };
    assert_eq!(result.code(), v1::ResultCode::Canceled);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navigate_rejects_a_request_without_a_goal_and_fails_a_goal_naming_nothing() {
    let fixture = Fixture::new();
    let mut navigator = Navigator::open(&fixture).await.expect("a stream");
    let start = fixture.start_at(fixture.targets()[0]);
    let rejected = navigator.exchange(In::RobotState(start)).await;
    let Some(Out::Rejected(rejection)) = rejected.last() else {
        panic!("not rejected: {rejected:?}");
    };
    let failure = rejection.failure.as_ref().expect("a failure");
    assert_eq!(failure.reason(), v1::FailureReason::RequestInvalid);
    assert_eq!(failure.field, "robot_state");
    let misspelt = format!("GoTo {}zz", fixture.targets()[1].name);
    let failed = navigator.exchange(goal(&fixture, &misspelt)).await;
    let Some(Out::Result(result)) = failed.last() else {
        panic!("no result: {failed:?}");
    };
    assert_eq!(result.code(), v1::ResultCode::Failed);
    let failure = result.failure.as_ref().expect("a failure");
    assert_eq!(failure.reason(), v1::FailureReason::GoalUnknown);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navigate_refuses_a_stream_over_the_limit_and_ends_streams_on_shutdown() {
    let fixture = Fixture::with_limits(Limits {
        max_navigations: 1,
        ..Limits::default()
    });
    let mut open = Navigator::open(&fixture).await.expect("the one stream");
    let Err(status) = Navigator::open(&fixture).await else {
        panic!("a second stream over the limit of one");
    };
    assert_eq!(status.code(), Code::ResourceExhausted);
    assert!(
        status.message().contains("1 navigation streams are open"),
        "{}",
        status.message()
    );
    fixture.services.shut_down();
    let ended = open.responses.next().await.expect("a last message");
    let status = ended.expect_err("the stream ends with a status");
    assert_eq!(status.code(), Code::Unavailable);
    assert!(
        status.message().contains("shutting down"),
        "{}",
        status.message()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navigate_closes_idle_streams_and_serves_a_new_navigation_in_their_slots() {
    let fixture = Fixture::with_limits(Limits {
        max_navigations: 2,
        navigation_idle_timeout_ms: 200,
        ..Limits::default()
    });
    let mut idle = Vec::new();
    for _ in 0..2 {
        idle.push(Navigator::open(&fixture).await.expect("a stream"));
    }
    let Err(status) = Navigator::open(&fixture).await else {
        panic!("a third stream over the limit of two");
    };
    assert_eq!(status.code(), Code::ResourceExhausted);
    for navigator in &mut idle {
        let ended = navigator.responses.next().await.expect("a last message");
        let status = ended.expect_err("the stream ends with a status");
        assert_eq!(status.code(), Code::ResourceExhausted);
        assert!(
            status
                .message()
                .contains("for 200 ms, this server's limits.navigation_idle_timeout_ms"),
            "{}",
            status.message()
        );
    }
    // The slots are freed as the streams' tasks end, just after their last message.
    let mut navigator = None;
    for _ in 0..100 {
        if let Ok(open) = Navigator::open(&fixture).await {
            navigator = Some(open);
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    let mut navigator = navigator.expect("a slot freed by the idle timeout");
    let last = &fixture.targets()[3].name;
    let started = navigator
        .exchange(goal(&fixture, &format!("GoTo {last}")))
        .await;
    assert!(
        matches!(started.last(), Some(Out::Feedback(_))),
        "{started:?}"
    );
}

/// A navigation's obstruction reports and cleared regions cost what a `ReportObstacle` or a
/// `ClearRegion` of the same box and robot may: over the extent or voxel limit, rejected by name
/// and the goal goes on; within them, checked.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navigate_rejects_obstructions_over_the_extent_or_voxel_limits_and_goes_on() {
    let fixture = Fixture::with_limits(Limits {
        max_obstacle_voxels: 20_000,
        ..Limits::default()
    });
    let mut navigator = Navigator::open(&fixture).await.expect("a stream");
    let last = &fixture.targets()[3].name;
    let mut robot_goal = goal(&fixture, &format!("GoTo {last}"));
    if let In::Goal(goal) = &mut robot_goal {
        goal.robot_radius_m = 2.0;
    }
    let started = navigator.exchange(robot_goal).await;
    assert!(
        matches!(started.last(), Some(Out::Feedback(_))),
        "{started:?}"
    );
    let at = |x: f64, y: f64, z: f64| Some(v1::Vec3 { x, y, z });
    let cube = |half_m: f64| v1::Aabb {
        min: at(-half_m, -half_m, -half_m),
        max: at(half_m, half_m, half_m),
    };
    let obstruction = |aabb: v1::Aabb| {
        In::Obstruction(v1::ObstructionReport {
            obstruction: Some(v1::obstruction_report::Obstruction::Box(aabb)),
        })
    };
    let cases = [
        (
            obstruction(cube(20.0)),
            "obstruction",
            "limits.max_obstacle_extent_m of 30 m",
        ),
        (
            obstruction(cube(2.0)),
            "obstruction",
            "limits.max_obstacle_voxels of 20000",
        ),
        (
            In::Clear(cube(2.0)),
            "clear",
            "limits.max_obstacle_voxels of 20000",
        ),
    ];
    for (request, field, limit) in cases {
        let answer = navigator.exchange(request).await;
        let Some(Out::Rejected(rejection)) = answer.last() else {
            panic!("not rejected: {answer:?}");
        };
        let failure = rejection.failure.as_ref().expect("a failure");
        assert_eq!(failure.field, field);
        assert!(failure.message.contains(limit), "{}", failure.message);
    }
    // The goal goes on, and a report within the limits is checked.
    let small = navigator.exchange(obstruction(cube(0.05))).await;
    assert!(matches!(small.last(), Some(Out::Feedback(_))), "{small:?}");
}

/// A batch that adds a feature or a pose does not make the next plan rebuild the planner's
/// index: the change is applied to it, and a goal naming the feature's class finds it at once.
/// A batch that adds a level rebuilds it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn feature_and_pose_batches_update_the_index_in_place_and_a_level_batch_rebuilds_it() {
    use spade_proto::convert::node_to_wire;
    use spade_proto::v1::{batch_op::Op, scene_graph_server::SceneGraph};

    let fixture = Fixture::new();
    let plan = |goal: &str| plan_request(&fixture, goal);
    let far = &fixture.targets()[3];
    answer(
        fixture
            .services
            .planner
            .plan(Request::new(plan(&format!("GoTo {}", far.name))))
            .await,
        "a first plan",
    );
    let before = fixture.services.index_updates();
    let pose = fixture
        .nodes_in(spade_model::Layer::Pose)
        .into_iter()
        .find(|pose| fixture.node(pose.parent.expect("a level")).parent == Some(far.id))
        .expect("a pose of the far target")
        .clone();
    let feature = spade_model::Node::feature(
        spade_model::NodeId(fixture.free_id()),
        pose.id,
        "the-new-crack",
        "hairline-crack",
        pose.position,
    );
    let batch = |node: &spade_model::Node| {
        Request::new(v1::ApplyBatchRequest {
            session: "mapping".to_owned(),
            reason: String::new(),
            ops: vec![v1::BatchOp {
                op: Some(Op::UpsertNode(node_to_wire(node))),
            }],
        })
    };
    answer(
        fixture
            .services
            .scene_graph
            .apply_batch(batch(&feature))
            .await,
        "a feature",
    );
    let route = answer(
        fixture
            .services
            .planner
            .plan(Request::new(plan("Inspect hairline-crack")))
            .await,
        "a plan to the new feature's class",
    );
    let route = route.route.expect("a route");
    assert_eq!(route.terminal_pose_id, pose.id.0, "{route:?}");
    let (patched, rebuilt) = fixture.services.index_updates();
    assert_eq!((patched - before.0, rebuilt - before.1), (1, 0));

    let mut new_pose = pose.clone();
    new_pose.id = spade_model::NodeId(fixture.free_id() + 1);
    new_pose.name = "pose-new".to_owned();
    answer(
        fixture
            .services
            .scene_graph
            .apply_batch(batch(&new_pose))
            .await,
        "a pose",
    );
    answer(
        fixture
            .services
            .planner
            .plan(Request::new(plan(&format!("GoTo {}", far.name))))
            .await,
        "a plan after the pose",
    );
    let (patched, rebuilt) = fixture.services.index_updates();
    assert_eq!((patched - before.0, rebuilt - before.1), (2, 0));

    let mut level = fixture.node(pose.parent.expect("a level")).clone();
    level.id = spade_model::NodeId(fixture.free_id() + 2);
    level.name = "level-new".to_owned();
    level.fields = spade_model::LayerFields::Level { index: 7 };
    level.attributes.clear();
    answer(
        fixture
            .services
            .scene_graph
            .apply_batch(batch(&level))
            .await,
        "a level",
    );
    answer(
        fixture
            .services
            .planner
            .plan(Request::new(plan(&format!("GoTo {}", far.name))))
            .await,
        "a plan after the level",
    );
    let (patched, rebuilt) = fixture.services.index_updates();
    assert_eq!((patched - before.0, rebuilt - before.1), (2, 1));
}
