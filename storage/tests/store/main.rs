//! Integration tests of the store: one binary, a module per concern.

mod atomicity;
mod concurrency;
mod derived;
mod fixtures;
mod lineage;
mod model_based;
mod projection;
mod scrub;
mod snapshots;
mod status;
mod validation;

use fixtures::{open_temp, small_city};
use spade_model::{NodeId, Scope, TaskMode};

#[test]
fn a_reopened_store_holds_what_was_committed() {
    let (dir, store) = open_temp();
    let commit = store.apply(&small_city()).expect("valid batch");
    assert_eq!(commit.revision, 1);
    let before_nodes: Vec<_> = store.nodes().collect::<Result<_, _>>().expect("nodes");
    let before_edges: Vec<_> = store.edges().collect::<Result<_, _>>().expect("edges");
    let before_stats = store.stats().expect("stats");
    drop(store);

    let store = spade_migrations::open(dir.path()).expect("reopen");
    let after_nodes: Vec<_> = store.nodes().collect::<Result<_, _>>().expect("nodes");
    let after_edges: Vec<_> = store.edges().collect::<Result<_, _>>().expect("edges");
    assert_eq!(after_nodes, before_nodes);
    assert_eq!(after_edges, before_edges);
    assert_eq!(store.stats().expect("stats"), before_stats);
    assert_eq!(store.revision().expect("revision"), 1);
    assert_eq!(
        store
            .child_by_name(Scope::Global, "building-1")
            .expect("lookup"),
        Some(NodeId(1))
    );
    assert!(store.check_consistency().expect("check").is_consistent());
    let record = store
        .change(1)
        .expect("read")
        .expect("record of revision 1");
    assert_eq!(record.session, "fixture");
    assert_eq!(record.nodes.len(), after_nodes.len());
    assert!(record.nodes.iter().all(|change| change.before.is_none()));
    assert!(
        store
            .project(Scope::Global, TaskMode::PathFinding)
            .expect("project")
            .edges
            .len()
            == 1
    );
}

#[test]
fn a_closed_store_reopens_with_everything_committed_and_takes_writes() {
    let (dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let before = fixtures::dump(&store);
    store.close().expect("close");

    let store = spade_migrations::open(dir.path()).expect("reopen after close");
    assert_eq!(fixtures::dump(&store), before);
    let mut batch = spade_storage::WriteBatch::new("after-close");
    let mut renamed = store.node(NodeId(9)).expect("read").expect("exists");
    renamed.name = "pose-9".to_owned();
    batch.upsert_node(renamed);
    assert_eq!(store.apply(&batch).expect("write after close").revision, 2);
    drop(store);
    let store = spade_migrations::open(dir.path()).expect("reopen");
    assert_eq!(store.revision().expect("revision"), 2);
    assert!(store.check_consistency().expect("check").is_consistent());
}

#[test]
fn the_change_record_keeps_the_previous_value() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let old = store.node(NodeId(1)).expect("read").expect("exists");
    let mut renamed = old.clone();
    renamed.name = "town-hall".to_owned();
    let mut batch = spade_storage::WriteBatch::new("session-2");
    batch.upsert_node(renamed.clone());
    let commit = store.apply(&batch).expect("rename");
    assert_eq!(commit.revision, 2);
    let record = store.change(2).expect("read").expect("record");
    assert_eq!(record.session, "session-2");
    assert_eq!(record.nodes.len(), 1);
    assert_eq!(record.nodes[0].before.as_ref(), Some(&old));
    assert_eq!(record.nodes[0].after.as_ref(), Some(&renamed));
    assert!(record.wall_time_ms > 1_700_000_000_000);
    // The name index follows the rename.
    assert_eq!(
        store
            .child_by_name(Scope::Global, "town-hall")
            .expect("lookup"),
        Some(NodeId(1))
    );
    assert_eq!(
        store
            .child_by_name(Scope::Global, "building-1")
            .expect("lookup"),
        None
    );
}

#[test]
fn a_batch_that_changes_nothing_takes_no_revision() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let again = store.apply(&small_city()).expect("same batch again");
    assert_eq!(again.revision, 1);
    assert_eq!(again.nodes_changed + again.edges_changed, 0);
    assert!(store.change(2).expect("read").is_none());
}

#[test]
fn a_store_newer_than_the_code_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    {
        let store = spade_migrations::open(dir.path()).expect("create");
        store
            .raw()
            .set_schema_version(spade_storage::SCHEMA_VERSION + 7)
            .expect("bump");
    }
    let error = spade_migrations::open(dir.path())
        .err()
        .expect("must refuse");
    assert!(
        matches!(error, spade_storage::Error::SchemaTooNew { found, supported }
            if found == spade_storage::SCHEMA_VERSION + 7 && supported == spade_storage::SCHEMA_VERSION),
        "{error}"
    );
    assert!(error.to_string().contains("newer"), "{error}");
}

#[test]
fn a_damaged_record_is_data_loss_and_an_io_failure_or_a_refusal_is_not() {
    use spade_storage::keys::{self, meta, tree};
    use spade_storage::{Error, WriteBatch};

    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let mut batch = WriteBatch::new("test");
    batch.delete_node(NodeId(999));
    let refused = store.apply(&batch).expect_err("no such node");
    assert!(!refused.is_data_loss(), "{refused}");
    let io = Error::Engine(sled::Error::Io(std::io::Error::other("disk gone")));
    assert!(!io.is_data_loss(), "{io}");
    let corrupt_file = Error::Engine(sled::Error::Corruption { at: None, bt: () });
    assert!(corrupt_file.is_data_loss(), "{corrupt_file}");

    let nodes = store.raw().tree(tree::NODES).expect("tree");
    nodes
        .insert(&keys::id(1), &[0xff; 3])
        .expect("damage a node");
    let node = store.node(NodeId(1)).expect_err("undecodable node");
    assert!(node.is_data_loss(), "{node}");
    let meta_tree = store.raw().tree(tree::META).expect("tree");
    meta_tree
        .insert(meta::REVISION, &[1])
        .expect("damage the revision");
    let revision = store.revision().expect_err("short revision counter");
    assert!(revision.is_data_loss(), "{revision}");
}
