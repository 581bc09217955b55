//! The `durable` messages of a navigation stream, without the network: what a failed flush
//! answers, and that the waiter reports each write it is handed.

use spade_geometry::Robot;
use spade_model::{Edge, EdgeId, InspectionStatus, LayerFields, Node, NodeId, Relation};
use spade_navigation::{Navigation, NavigationConfig, NavigationError, Obstruction};
use spade_planner::{MemoryScene, Planner, PlannerKind};
use spade_storage::Error as StoreError;
use tokio::sync::mpsc;

use super::{Out, Pending, confirm_durable, durable};
use spade_proto::v1;

/// One kiosk, one level, three poses: 3 and 4 joined directly (edge 1) and through 5 (edges 2
/// and 3).
fn kiosk() -> MemoryScene {
    let fields = LayerFields::Target {
        inspection: InspectionStatus::Pending,
        transition_level: Some(NodeId(2)),
    };
    let nodes = vec![
        Node::with_fields(NodeId(1), None, "kiosk", "kiosk", [0.0, 0.0, 0.0], fields),
        Node::level(NodeId(2), NodeId(1), "level-0", 0, [0.0, 0.0, 0.0]),
        Node::pose(NodeId(3), NodeId(2), "pose-0", [0.0, 0.0, 1.0], 0.0),
        Node::pose(NodeId(4), NodeId(2), "pose-1", [8.0, 0.0, 1.0], 0.0),
        Node::pose(NodeId(5), NodeId(2), "pose-2", [4.0, 6.0, 1.0], 0.0),
    ];
    let edge = |id: u64, a: u64, b: u64, cost: f64| {
        Edge::new(
            EdgeId(id),
            NodeId(a),
            NodeId(b),
            Relation::traversable(cost),
        )
    };
    let edges = vec![edge(1, 3, 4, 8.0), edge(2, 3, 5, 7.3), edge(3, 5, 4, 7.3)];
    MemoryScene::new(nodes, edges).expect("a consistent scene")
}

/// The write of a repair around the direct edge, as the session hands it to the host.
fn pending_write() -> Pending {
    let mut scene = kiosk();
    let planner = Planner::new(&scene, PlannerKind::Spade).expect("a planner");
    let config = NavigationConfig::for_robot(Robot::capsule(0.3, 1.2).expect("a robot"));
    let mut navigation =
        Navigation::start(&mut scene, planner, config, "GoTo #4", [0.0, 0.0, 1.0, 0.0])
            .expect("started");
    navigation
        .report_obstruction(&mut scene, &Obstruction::Edge(EdgeId(1)))
        .expect("replanned through pose 5");
    let mut pending = navigation.take_pending_durable();
    assert_eq!(pending.len(), 1, "{pending:?}");
    Pending {
        goal_seq: 1,
        write: pending.remove(0),
    }
}

fn not_durable(revision: u64, source: StoreError) -> NavigationError {
    NavigationError::NotDurable {
        revision,
        edge_id: EdgeId(1),
        source: Box::new(source),
    }
}

#[test]
fn a_durable_write_says_only_its_revision() {
    let message = durable(7, None);
    assert_eq!(message.revision, 7);
    assert_eq!(message.failure, None);
    assert_eq!(message.code, 0);
}

#[test]
fn a_failed_flush_says_the_write_is_not_durable_with_the_store_s_code() {
    let failed = not_durable(
        7,
        StoreError::Transaction {
            reason: "the disk is gone".to_owned(),
        },
    );
    let message = durable(7, Some(&failed));
    assert_eq!(message.revision, 7);
    assert_eq!(message.code, tonic::Code::Unavailable as i32);
    let failure = message.failure.expect("a failure");
    assert_eq!(failure.reason(), v1::FailureReason::Internal);
    assert!(
        failure.message.contains("revision 7") && failure.message.contains("not made durable"),
        "{}",
        failure.message
    );
    assert!(
        failure.message.contains("the disk is gone"),
        "{}",
        failure.message
    );

    let corrupt = not_durable(
        8,
        StoreError::Corrupt {
            what: "a page".to_owned(),
            reason: "checksum".to_owned(),
        },
    );
    assert_eq!(
        durable(8, Some(&corrupt)).code,
        tonic::Code::DataLoss as i32
    );
}

#[tokio::test]
async fn the_waiter_reports_a_failed_flush_for_the_write_it_was_handed() {
    let pending = pending_write();
    let revision = pending.write.revision;
    let (writes, to_confirm) = mpsc::unbounded_channel();
    let (outbox, mut sent) = mpsc::channel(4);
    let fails = |write: spade_navigation::PendingDurable| {
        Err(not_durable(
            write.revision,
            StoreError::Transaction {
                reason: "no space left on device".to_owned(),
            },
        ))
    };
    let waiter = tokio::spawn(confirm_durable(fails, to_confirm, outbox));
    writes.send(pending).expect("the waiter is listening");
    drop(writes);
    waiter
        .await
        .expect("the waiter ends once its writes are confirmed");
    let message = sent
        .recv()
        .await
        .expect("one message")
        .expect("not a stream error");
    assert_eq!(message.goal_seq, 1);
    let Some(Out::Durable(confirmed)) = message.response else {
        panic!("not a durable message: {message:?}");
    };
    assert_eq!(confirmed.revision, revision);
    assert_eq!(confirmed.code, tonic::Code::Unavailable as i32);
    let failure = confirmed.failure.expect("the flush failed");
    assert!(
        failure.message.contains("not made durable"),
        "{}",
        failure.message
    );
    assert!(sent.recv().await.is_none(), "nothing else is sent");
}

#[tokio::test]
async fn the_waiter_confirms_writes_in_the_order_handed() {
    let first = pending_write();
    let second = Pending {
        goal_seq: 2,
        write: first.write.clone(),
    };
    let (writes, to_confirm) = mpsc::unbounded_channel();
    let (outbox, mut sent) = mpsc::channel(4);
    let waiter = tokio::spawn(confirm_durable(|_| Ok(0), to_confirm, outbox));
    writes.send(first).expect("listening");
    writes.send(second).expect("listening");
    drop(writes);
    waiter.await.expect("ends");
    let mut seqs = Vec::new();
    while let Some(message) = sent.recv().await {
        let message = message.expect("not a stream error");
        assert!(
            matches!(&message.response, Some(Out::Durable(durable)) if durable.failure.is_none()),
            "{message:?}"
        );
        seqs.push(message.goal_seq);
    }
    assert_eq!(seqs, [1, 2]);
}
