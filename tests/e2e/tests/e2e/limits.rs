//! Issue 15, item 8 over the network: idle navigation streams give their slots back, and a
//! write whose client deadline passed is never committed.

use std::time::{Duration, Instant};

use spade_client::{ClientError, v1};
use spade_proto::convert::node_to_wire;
use spade_server::Limits;

use crate::support::{Server, city, ingest, pose, target_names, target_start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn max_navigations_idle_streams_are_closed_by_the_idle_timeout_and_a_new_one_is_served() {
    let limits = Limits {
        navigation_idle_timeout_ms: 500,
        ..Limits::default()
    };
    let slots = limits.max_navigations;
    let server = Server::start(limits).await;
    let mut client = server.client().await;
    let city = city(4);
    ingest(&mut client, &city).await;
    let names = target_names(&city);
    let start = target_start(&mut client, &names[0]).await;

    // Every slot taken by a stream that never sends a message.
    let mut idle = Vec::new();
    for _ in 0..slots {
        idle.push(client.navigate().await.expect("a navigation stream"));
    }
    let refused = client.navigate().await.expect_err("every slot is taken");
    let ClientError::Rpc(status) = refused else {
        panic!("not a status: {refused:?}");
    };
    assert_eq!(status.code(), tonic::Code::ResourceExhausted);

    for navigator in &mut idle {
        let ended = tokio::time::timeout(Duration::from_secs(30), navigator.next())
            .await
            .expect("closed within 30 s");
        let Err(ClientError::Rpc(status)) = ended else {
            panic!("not ended with a status: {ended:?}");
        };
        assert_eq!(status.code(), tonic::Code::ResourceExhausted);
        assert!(
            status
                .message()
                .contains("this server's limits.navigation_idle_timeout_ms"),
            "{}",
            status.message()
        );
    }

    // A slot is free once a stream's task has ended, just after its last message.
    let until = Instant::now() + Duration::from_secs(10);
    let mut navigator = loop {
        match client.navigate().await {
            Ok(navigator) => break navigator,
            Err(error) => assert!(Instant::now() < until, "no slot freed: {error:?}"),
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let goal = v1::navigate_request::Request::Goal(v1::NavigateGoal {
        goal: format!("GoTo {}", names[3]),
        start: Some(pose(start)),
        ..v1::NavigateGoal::default()
    });
    let answer = tokio::time::timeout(Duration::from_secs(30), navigator.exchange(goal))
        .await
        .expect("an answer within 30 s")
        .expect("the new navigation is served");
    assert!(
        matches!(
            answer.last().and_then(|message| message.response.as_ref()),
            Some(v1::navigate_response::Response::Feedback(_))
        ),
        "{answer:?}"
    );
    drop(idle);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_whose_client_deadline_passes_first_is_never_committed() {
    let server = Server::start(Limits::default()).await;
    let mut client = server.client().await;
    let city = city(4);
    let revision = ingest(&mut client, &city).await;
    let template = city
        .nodes
        .iter()
        .find(|node| node.layer() == spade_model::Layer::Target)
        .expect("a target");
    let first = (city.nodes.len() + city.edges.len()) as u64 + 100;
    // 5,000 targets to convert and validate: more than a millisecond of the server's work.
    let ops = (first..first + 5_000)
        .map(|id| {
            let mut node = template.clone();
            node.id = spade_model::NodeId(id);
            node.name = format!("kiosk-{id}");
            node.fields = spade_model::LayerFields::Target {
                inspection: spade_model::InspectionStatus::Pending,
                transition_level: None,
            };
            v1::BatchOp {
                op: Some(v1::batch_op::Op::UpsertNode(node_to_wire(&node))),
            }
        })
        .collect();
    let mut request = tonic::Request::new(v1::ApplyBatchRequest {
        session: "e2e".to_owned(),
        reason: "too late".to_owned(),
        ops,
    });
    request.set_timeout(Duration::from_millis(1));
    let status = client
        .scene_graph
        .apply_batch(request)
        .await
        .expect_err("the deadline passes first");
    // tonic's server answers a call it dropped at its `grpc-timeout` CANCELLED ("Timeout
    // expired"); the client's own timer, DEADLINE_EXCEEDED. Either way the client was told no.
    assert!(
        matches!(
            status.code(),
            tonic::Code::DeadlineExceeded | tonic::Code::Cancelled
        ),
        "{status:?}"
    );

    // Whatever the server was doing when the client gave up, it does not commit it later.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let now = client
        .store
        .get_revision(v1::GetRevisionRequest {})
        .await
        .expect("the revision")
        .into_inner()
        .revision;
    assert_eq!(now, revision, "the late batch was committed");
    let missing = client
        .scene_graph
        .get_node(v1::GetNodeRequest { node_id: first })
        .await
        .expect_err("the node is absent");
    assert_eq!(missing.code(), tonic::Code::NotFound);
    server.stop().await;
}
