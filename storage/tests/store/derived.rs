//! The nodes revision and the derived-data cache stamped with it.

use spade_model::{Edge, EdgeId, Node, NodeId, Relation, TraversalStatus};
use spade_storage::{Error, WriteBatch};

use crate::fixtures::{open_temp, small_city};

#[test]
fn the_nodes_revision_moves_with_node_writes_only() {
    let (_dir, store) = open_temp();
    assert_eq!(store.nodes_revision().expect("empty"), 0);
    store.apply(&small_city()).expect("valid batch");
    assert_eq!(store.nodes_revision().expect("rev"), 1);

    // An edge write and a status-only write move the revision, not the nodes revision.
    let mut batch = WriteBatch::new("edge");
    batch.upsert_edge(Edge::new(
        EdgeId(40),
        NodeId(3),
        NodeId(4),
        Relation::traversable(11.0),
    ));
    assert_eq!(store.apply(&batch).expect("edge").revision, 2);
    let revision = store
        .set_edge_status(EdgeId(3), TraversalStatus::Blocked, "test")
        .expect("status");
    assert_eq!(revision, 3);
    assert_eq!(store.nodes_revision().expect("rev"), 1);

    // A batch that changes nothing moves neither.
    let mut batch = WriteBatch::new("same");
    batch.upsert_node(store.node(NodeId(3)).expect("read").expect("pose"));
    assert_eq!(store.apply(&batch).expect("no-op").revision, 3);
    assert_eq!(store.nodes_revision().expect("rev"), 1);

    // A node update, insertion or deletion does.
    let mut pose = store.node(NodeId(3)).expect("read").expect("pose");
    pose.position[0] += 1.0;
    let mut batch = WriteBatch::new("moved");
    batch.upsert_node(pose);
    assert_eq!(store.apply(&batch).expect("update").revision, 4);
    assert_eq!(store.nodes_revision().expect("rev"), 4);
    let mut batch = WriteBatch::new("new pose");
    batch.upsert_node(Node::pose(
        NodeId(50),
        NodeId(2),
        "pose-9",
        [0.0, 3.0, 1.5],
        0.0,
    ));
    store.apply(&batch).expect("insert");
    let mut batch = WriteBatch::new("gone");
    batch.delete_node(NodeId(50));
    assert_eq!(store.apply(&batch).expect("delete").revision, 6);
    assert_eq!(store.nodes_revision().expect("rev"), 6);
}

#[test]
fn a_derived_value_reads_back_with_its_stamp_after_reopen() {
    let (dir, store) = open_temp();
    assert_eq!(store.get_derived::<Vec<u64>>("ids").expect("absent"), None);
    // One value short enough for sled to store inline (2 mod 16), one long.
    let short: Vec<u64> = vec![7];
    let long: Vec<u64> = (0..10_000).collect();
    store.put_derived("short", 3, &short).expect("put");
    store.put_derived("long", 4, &long).expect("put");
    assert_eq!(
        store.get_derived::<Vec<u64>>("short").expect("get"),
        Some((3, short.clone()))
    );
    store.put_derived("short", 5, &vec![8u64]).expect("replace");
    store.flush().expect("flush");
    drop(store);

    let store = spade_migrations::open(dir.path()).expect("reopen");
    assert_eq!(
        store.get_derived::<Vec<u64>>("short").expect("get"),
        Some((5, vec![8]))
    );
    assert_eq!(
        store.get_derived::<Vec<u64>>("long").expect("get"),
        Some((4, long))
    );
    store.remove_derived("long").expect("remove");
    assert_eq!(store.get_derived::<Vec<u64>>("long").expect("get"), None);
}

#[test]
fn a_damaged_derived_value_is_reported_corrupt() {
    let (_dir, store) = open_temp();
    let derived = store.raw().cache_tree("derived").expect("tree");
    derived.insert(b"short", &[0, 0, 0]).expect("insert");
    let mut garbage = 9u64.to_be_bytes().to_vec();
    garbage.extend_from_slice(&[0xff; 40]);
    derived.insert(b"garbage", &garbage).expect("insert");
    for name in ["short", "garbage"] {
        let error = store.get_derived::<Vec<String>>(name).expect_err("damaged");
        assert!(matches!(error, Error::Corrupt { .. }), "{name}: {error}");
    }
}

#[test]
fn derived_data_is_no_index_mismatch_and_an_index_rebuild_clears_it() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    store.put_derived("ids", 1, &vec![1u64, 2]).expect("put");
    let report = store.check_consistency().expect("check");
    assert!(report.is_consistent(), "{report:#?}");
    store.rebuild_indexes().expect("rebuild");
    assert_eq!(store.get_derived::<Vec<u64>>("ids").expect("get"), None);
    assert_eq!(store.nodes_revision().expect("rev"), 1);
}
