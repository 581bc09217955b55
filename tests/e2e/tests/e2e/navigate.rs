//! The Navigate stream over loopback: replanning, durability of its writes, pre-emption,
//! cancel, limits, disconnects.

use std::time::{Duration, Instant};

use spade_client::{Navigator, v1};
use spade_server::Limits;
use v1::navigate_request::Request as In;
use v1::navigate_response::Response as Out;

use crate::support::{Server, city, ingest, pose, target_names, target_start};

/// [`Navigator::exchange`], within 30 s.
async fn exchange(navigator: &mut Navigator, request: In) -> Vec<v1::NavigateResponse> {
    tokio::time::timeout(Duration::from_secs(30), navigator.exchange(request))
        .await
        .expect("an answer within 30 s")
        .expect("the stream goes on")
}

fn events(messages: &[v1::NavigateResponse]) -> Vec<v1::EventKind> {
    messages
        .iter()
        .filter_map(|message| match &message.response {
            Some(Out::Event(event)) => Some(event.kind()),
            _ => None,
        })
        .collect()
}

fn route(messages: &[v1::NavigateResponse]) -> Option<v1::RouteUpdate> {
    messages
        .iter()
        .rev()
        .find_map(|message| match &message.response {
            Some(Out::Route(update)) => Some(update.clone()),
            _ => None,
        })
}

fn last(messages: &[v1::NavigateResponse]) -> &Out {
    messages
        .last()
        .and_then(|message| message.response.as_ref())
        .expect("a last message")
}

fn goal(goal: &str, start: [f64; 3]) -> In {
    In::Goal(v1::NavigateGoal {
        goal: goal.to_owned(),
        start: Some(pose(start)),
        ..v1::NavigateGoal::default()
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ingest_plan_obstruct_and_replan_through_the_navigate_stream() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(12);
    ingest(&mut client, &city).await;
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;
    let mut navigator = client.navigate().await.expect("a navigation stream");

    let first = exchange(&mut navigator, goal(&format!("GoTo {}", names[11]), start)).await;
    assert_eq!(events(&first), [v1::EventKind::Plan]);
    let mut local = route(&first).expect("a route update").local;
    assert!(local.len() >= 2, "{local:?}");
    assert!(matches!(last(&first), Out::Feedback(_)));

    // A closed door on the next edge: marked Blocked, and the session replans around it.
    let door = local[1].via_edge_id;
    let answer = exchange(
        &mut navigator,
        In::Obstruction(v1::ObstructionReport {
            obstruction: Some(v1::obstruction_report::Obstruction::EdgeId(door)),
        }),
    )
    .await;
    let kinds = events(&answer);
    assert_eq!(kinds.len(), 1, "{kinds:?}");
    assert!(
        matches!(
            kinds[0],
            v1::EventKind::LocalReplan | v1::EventKind::GlobalReplan
        ),
        "{kinds:?}"
    );
    local = route(&answer).expect("a new route").local;
    assert!(local.iter().all(|pose| pose.via_edge_id != door));
    let edge = client
        .scene_graph
        .get_edge(v1::GetEdgeRequest { edge_id: door })
        .await
        .expect("the door edge")
        .into_inner();
    let Some(v1::edge::Relation::Traversable(traversable)) = edge.relation else {
        panic!("not traversable: {edge:?}");
    };
    assert_eq!(traversable.status(), v1::TraversalStatus::Blocked);

    // The robot walks the route pose by pose to the goal.
    let mut current = local[0].pose_id;
    for _ in 0..10_000 {
        let at = local.iter().position(|pose| pose.pose_id == current);
        let next = at.and_then(|at| local.get(at + 1)).expect("a next pose");
        assert_ne!(
            next.via_edge_id, door,
            "the route never takes the Blocked edge"
        );
        let answer = exchange(
            &mut navigator,
            In::RobotState(v1::RobotPose {
                position: next.position,
                yaw_rad: 0.0,
            }),
        )
        .await;
        if let Some(update) = route(&answer) {
            local = update.local;
        }
        match last(&answer) {
            Out::Feedback(feedback) => {
                current = feedback.current_pose_id;
                assert!(feedback.distance_remaining_m >= 0.0);
                assert_eq!(feedback.number_of_replans, 1);
            }
            Out::Result(result) => {
                assert_eq!(result.code(), v1::ResultCode::Reached);
                assert!(events(&answer).contains(&v1::EventKind::Reached));
                server.stop().await;
                return;
            }
            other @ (Out::Route(_) | Out::Event(_) | Out::Rejected(_) | Out::Durable(_)) => {
                panic!("unexpected {other:?}")
            }
        }
    }
    panic!("the robot never reached the goal");
}

/// The next message of the stream, within 30 s.
async fn next(navigator: &mut Navigator) -> v1::NavigateResponse {
    tokio::time::timeout(Duration::from_secs(30), navigator.next())
        .await
        .expect("a message within 30 s")
        .expect("the stream goes on")
        .expect("the stream has not ended")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replan_s_route_comes_before_its_write_is_confirmed_durable_with_the_write_s_revision() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(12);
    ingest(&mut client, &city).await;
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;
    let mut navigator = client.navigate().await.expect("a navigation stream");
    let first = exchange(&mut navigator, goal(&format!("GoTo {}", names[11]), start)).await;
    let local = route(&first).expect("a route update").local;
    let pending: Vec<u64> = first
        .iter()
        .filter_map(|message| match &message.response {
            Some(Out::Event(event)) => Some(event.pending_revision),
            _ => None,
        })
        .collect();
    assert_eq!(pending, [0], "a plan writes nothing");

    let door = local[1].via_edge_id;
    let answer = exchange(
        &mut navigator,
        In::Obstruction(v1::ObstructionReport {
            obstruction: Some(v1::obstruction_report::Obstruction::EdgeId(door)),
        }),
    )
    .await;
    // The answer carries the new route and the revision of the write it follows from, and no
    // word of durability yet: that comes after it.
    let replan = answer
        .iter()
        .find_map(|message| match &message.response {
            Some(Out::Event(event)) => Some(*event),
            _ => None,
        })
        .expect("a replan event");
    let revision = replan.pending_revision;
    assert_ne!(revision, 0, "{replan:?}");
    assert!(route(&answer).is_some(), "{answer:?}");
    assert!(
        !answer
            .iter()
            .any(|message| matches!(message.response, Some(Out::Durable(_)))),
        "{answer:?}"
    );
    let confirmed = next(&mut navigator).await;
    assert_eq!(confirmed.goal_seq, 1);
    let Some(Out::Durable(durable)) = confirmed.response else {
        panic!("not a durable message: {confirmed:?}");
    };
    assert_eq!(durable.revision, revision);
    assert_eq!(durable.failure, None);
    assert_eq!(durable.code, 0);

    // That revision is the write: the door edge Blocked by this navigation, with its reason.
    let change = client
        .store
        .get_change(v1::GetChangeRequest { revision })
        .await
        .expect("the change record")
        .into_inner();
    assert_eq!(change.edge_ids, [door], "{change:?}");
    assert!(change.reason.contains("reported blocked"), "{change:?}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_goal_preempts_the_old_and_cancel_ends_the_goal() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(6);
    ingest(&mut client, &city).await;
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;
    let mut navigator = client.navigate().await.expect("a navigation stream");
    let first = exchange(&mut navigator, goal(&format!("GoTo {}", names[5]), start)).await;
    assert!(first.iter().all(|message| message.goal_seq == 1));
    let second = exchange(&mut navigator, goal(&format!("GoTo {}", names[3]), start)).await;
    let Some(Out::Result(preempted)) = &second[0].response else {
        panic!("no result first: {second:?}");
    };
    assert_eq!(second[0].goal_seq, 1);
    assert_eq!(preempted.code(), v1::ResultCode::Preempted);
    assert!(second[1..].iter().all(|message| message.goal_seq == 2));
    let cancelled = exchange(&mut navigator, In::Cancel(v1::Cancel {})).await;
    let Out::Result(result) = last(&cancelled) else {
        panic!("no result: {cancelled:?}");
    };
    assert_eq!(result.code(), v1::ResultCode::Canceled);
    // With no goal, a robot state is rejected, naming what is missing; the stream goes on.
    let rejected = exchange(&mut navigator, In::RobotState(pose(start))).await;
    let Out::Rejected(rejection) = last(&rejected) else {
        panic!("not rejected: {rejected:?}");
    };
    let failure = rejection.failure.as_ref().expect("a failure");
    assert_eq!(failure.reason(), v1::FailureReason::RequestInvalid);
    assert!(failure.message.contains("no goal is active"), "{failure:?}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_that_names_nothing_fails_with_its_candidates() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(4);
    ingest(&mut client, &city).await;
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;
    let mut navigator = client.navigate().await.expect("a navigation stream");
    let misspelt = format!("GoTo {}x", names[1]);
    let answer = exchange(&mut navigator, goal(&misspelt, start)).await;
    let Out::Result(result) = last(&answer) else {
        panic!("no result: {answer:?}");
    };
    assert_eq!(result.code(), v1::ResultCode::Failed);
    let failure = result.failure.as_ref().expect("a failure");
    assert_eq!(failure.reason(), v1::FailureReason::GoalUnknown);
    assert!(failure.candidates.contains(&names[1]), "{failure:?}");
    // Too far from the map to be localised.
    let far = exchange(
        &mut navigator,
        goal(&format!("GoTo {}", names[1]), [1e5, 1e5, 0.0]),
    )
    .await;
    let Out::Result(result) = last(&far) else {
        panic!("no result: {far:?}");
    };
    let failure = result.failure.as_ref().expect("a failure");
    assert_eq!(failure.reason(), v1::FailureReason::StartNotLocalizable);
    server.stop().await;
}

async fn active_navigations(client: &mut spade_client::Client) -> u64 {
    client.stats().await.expect("stats").active_navigations
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_disconnects_mid_stream_leaves_no_session_behind() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(6);
    ingest(&mut client, &city).await;
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;
    {
        // Its own connection, dropped mid-navigation.
        let mut robot = server.client().await;
        let mut navigator = robot.navigate().await.expect("a navigation stream");
        exchange(&mut navigator, goal(&format!("GoTo {}", names[5]), start)).await;
        assert_eq!(active_navigations(&mut client).await, 1);
        drop(navigator);
        drop(robot);
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    while active_navigations(&mut client).await != 0 {
        assert!(Instant::now() < deadline, "the session outlived its client");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navigations_beyond_the_limit_are_resource_exhausted() {
    let limits = Limits {
        max_navigations: 1,
        ..Limits::default()
    };
    let server = Server::start(limits).await;
    let mut client = server.client().await;
    let _open = client.navigate().await.expect("the first stream");
    let refused = client
        .navigate()
        .await
        .expect_err("the second stream is refused");
    assert_eq!(refused.code(), tonic::Code::ResourceExhausted);
    server.stop().await;
}

/// A message that is not a `NavigateRequest`: its field 1 (`goal`, a message there) is a
/// varint, so the server cannot decode it.
#[derive(Clone, PartialEq, prost::Message)]
struct NotANavigateRequest {
    #[prost(uint64, tag = "1")]
    goal: u64,
}

/// How a Navigate stream that got one malformed message (and whose client keeps its side open)
/// ends: the status the client reads, or `None` if it ended OK.
async fn end_of_a_malformed_navigation(server: &Server) -> Option<tonic::Status> {
    use tokio_stream::StreamExt;
    let channel = tonic::transport::Endpoint::from_shared(server.url())
        .expect("url")
        .connect()
        .await
        .expect("connect");
    let mut grpc = tonic::client::Grpc::new(channel);
    grpc.ready().await.expect("ready");
    let codec = tonic_prost::ProstCodec::<NotANavigateRequest, v1::NavigateResponse>::default();
    let requests =
        tokio_stream::iter([NotANavigateRequest { goal: 7 }]).chain(tokio_stream::pending());
    let path = tonic::codegen::http::uri::PathAndQuery::from_static("/spade.v1.Planner/Navigate");
    let mut answers = match grpc
        .streaming(tonic::Request::new(requests), path, codec)
        .await
    {
        Ok(answers) => answers.into_inner(),
        Err(status) => return Some(status),
    };
    loop {
        let next = tokio::time::timeout(Duration::from_secs(30), answers.message())
            .await
            .expect("the stream ends within 30 s");
        match next {
            Ok(Some(_)) => {}
            Ok(None) => return None,
            Err(status) => return Some(status),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_malformed_message_ends_the_navigation_with_invalid_argument_and_frees_its_slot() {
    let limits = Limits {
        max_navigations: 1,
        ..Limits::default()
    };
    let server = Server::start(limits).await;
    let status = end_of_a_malformed_navigation(&server)
        .await
        .expect("the stream ends with an error, not OK");
    assert_eq!(status.code(), tonic::Code::InvalidArgument, "{status:?}");
    assert!(
        status.message().contains("NavigateRequest") && status.message().contains("decode"),
        "{status:?}"
    );
    // The one navigation slot is free again.
    let mut client = server.client().await;
    let deadline = Instant::now() + Duration::from_secs(10);
    while let Err(refused) = client.navigate().await {
        assert_eq!(
            refused.code(),
            tonic::Code::ResourceExhausted,
            "{refused:?}"
        );
        assert!(
            Instant::now() < deadline,
            "the slot is still held after 10 s"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    server.stop().await;
}
