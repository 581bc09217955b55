//! A batch with one bad item changes nothing, indexes included.

use spade_model::{Edge, EdgeId, Node, NodeId, Relation};
use spade_storage::{Error, WriteBatch};

use crate::fixtures::{dump, open_temp, small_city};

#[test]
fn one_bad_item_at_the_end_of_a_batch_writes_nothing() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let before = dump(&store);

    let mut batch = WriteBatch::new("bad");
    // Good items that touch every index: a new target with a level, a rename, a deletion.
    batch
        .upsert_node(crate::fixtures::target_with_transition(
            20, "kiosk-1", "kiosk", 80.0, 21,
        ))
        .upsert_node(Node::level(
            NodeId(21),
            NodeId(20),
            "level-0",
            0,
            [80.0, 0.0, 0.0],
        ))
        .upsert_edge(Edge::new(
            EdgeId(20),
            NodeId(6),
            NodeId(20),
            Relation::traversable(40.0),
        ))
        .delete_edge(EdgeId(4));
    let mut renamed = store.node(NodeId(9)).expect("read").expect("exists");
    renamed.name = "pose-9".to_owned();
    batch.upsert_node(renamed);
    // ... and one edge whose cost is negative.
    batch.upsert_edge(Edge::new(
        EdgeId(21),
        NodeId(3),
        NodeId(4),
        Relation::traversable(-1.0),
    ));

    let error = store.apply(&batch).expect_err("must refuse");
    assert!(
        matches!(
            error,
            Error::Negative {
                edge_id: EdgeId(21),
                field: "cost",
                ..
            }
        ),
        "{error}"
    );
    assert_eq!(dump(&store), before, "a refused batch changed the store");
    assert_eq!(store.revision().expect("revision"), 1);
}

#[test]
fn a_batch_refused_by_a_cross_item_check_writes_nothing() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let before = dump(&store);
    let mut batch = WriteBatch::new("bad");
    batch
        .delete_edge(EdgeId(7))
        .upsert_node(Node::pose(
            NodeId(30),
            NodeId(7),
            "pose-2",
            [40.0, 5.0, 1.5],
            0.0,
        ))
        // the level still has poses 8 and 9
        .delete_node(NodeId(7));
    let error = store.apply(&batch).expect_err("must refuse");
    assert!(
        matches!(
            error,
            Error::NodeHasChildren {
                node_id: NodeId(7),
                ..
            }
        ),
        "{error}"
    );
    assert_eq!(dump(&store), before);
}

#[test]
fn cascade_deletes_a_subtree_and_its_edges_in_one_revision() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let mut batch = WriteBatch::new("demolition");
    batch.delete_node_cascade(NodeId(6));
    let commit = store.apply(&batch).expect("cascade");
    assert_eq!(commit.nodes_changed, 4, "car, its level and two poses");
    // edges 1, 2 (T-T), 5 (crossing), 7 (poses of the car)
    assert_eq!(commit.edges_changed, 4);
    for id in [6, 7, 8, 9] {
        assert_eq!(store.node(NodeId(id)).expect("read"), None);
    }
    assert!(store.check_consistency().expect("check").is_consistent());
    let counts = store.counts().expect("counts");
    assert_eq!(counts.nodes, [1, 1, 2, 1]);
}

#[test]
fn a_cascade_and_explicit_deletions_inside_it_commute() {
    for explicit_first in [false, true] {
        let (_dir, store) = open_temp();
        store.apply(&small_city()).expect("valid batch");
        let mut batch = WriteBatch::new("demolition");
        if explicit_first {
            batch
                .delete_edge(EdgeId(7))
                .delete_node(NodeId(9))
                .delete_node_cascade(NodeId(6));
        } else {
            batch
                .delete_node_cascade(NodeId(6))
                .delete_edge(EdgeId(7))
                .delete_node(NodeId(9));
        }
        let commit = store.apply(&batch).expect("either order is valid");
        assert_eq!((commit.nodes_changed, commit.edges_changed), (4, 4));
    }
}

#[test]
fn a_batch_whose_deadline_passed_before_its_commit_writes_nothing() {
    let (_dir, store) = open_temp();
    let passed = std::time::Instant::now();
    let late = store
        .apply_before(&small_city(), passed)
        .expect("a valid batch");
    assert_eq!(late, None, "committed after its deadline");
    assert_eq!(store.revision().expect("revision"), 0);

    let soon = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let commit = store
        .apply_before(&small_city(), soon)
        .expect("a valid batch")
        .expect("committed before its deadline");
    assert_eq!(commit.revision, 1);
}
