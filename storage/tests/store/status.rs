//! Status writes through `SceneWrite`: durable, versioned, with their reason.

use spade_model::read::StatusWrite;
use spade_model::{EdgeId, Relation, Scope, TaskMode, TraversalStatus};
use spade_storage::{Error, STATUS_SESSION};

use crate::fixtures::{open_temp, small_city};

fn status_of(store: &spade_storage::Store, edge_id: EdgeId) -> Option<TraversalStatus> {
    match store.edge(edge_id).expect("read edge")?.relation {
        Relation::Traversable { status, .. } => Some(status),
        Relation::Symbolic { .. } | Relation::Observational { .. } => None,
    }
}

#[test]
fn a_blocked_status_lands_in_the_change_record_with_its_reason_and_clearing_restores_it() {
    let (dir, store) = open_temp();
    let base = store.apply(&small_city()).expect("valid batch").revision;
    let crossing = EdgeId(5);
    let reason = "box [10.0, -1.0, 0.0]..[11.0, 1.0, 2.0] across the crossing, no detour";

    let blocked_at = store
        .set_edge_status(crossing, TraversalStatus::Blocked, reason)
        .expect("block");
    assert_eq!(blocked_at, base + 1);
    assert_eq!(status_of(&store, crossing), Some(TraversalStatus::Blocked));
    let record = store.change(blocked_at).expect("read").expect("a record");
    assert_eq!(record.session, STATUS_SESSION);
    assert_eq!(record.reason.as_deref(), Some(reason));
    assert_eq!(record.edges.len(), 1);
    assert_eq!(record.edges[0].edge_id, crossing);
    // The planner's view follows the write: the CSR of the crossing's scope is rebuilt.
    let scope = Scope::between(spade_model::NodeId(1), spade_model::NodeId(6));
    let graph = store
        .local_graph(scope, TaskMode::PathFinding)
        .expect("graph");
    assert_eq!(graph.revision, blocked_at);

    // Setting the same status again writes nothing.
    let again = store
        .set_edge_status(crossing, TraversalStatus::Blocked, "seen again")
        .expect("block again");
    assert_eq!(again, blocked_at);

    let cleared_at = store
        .set_edge_status(crossing, TraversalStatus::Traversable, "obstacle gone")
        .expect("clear");
    assert_eq!(cleared_at, blocked_at + 1);
    assert_eq!(
        status_of(&store, crossing),
        Some(TraversalStatus::Traversable)
    );
    let record = store.change(cleared_at).expect("read").expect("a record");
    assert_eq!(record.reason.as_deref(), Some("obstacle gone"));

    // Durable: a reopened store holds both the status and the reasons.
    drop(store);
    let store = spade_migrations::open(dir.path()).expect("reopen");
    assert_eq!(
        status_of(&store, crossing),
        Some(TraversalStatus::Traversable)
    );
    let record = store.change(blocked_at).expect("read").expect("a record");
    assert_eq!(record.reason.as_deref(), Some(reason));
}

#[test]
fn a_status_write_names_a_missing_or_non_traversable_edge() {
    let (_dir, store) = open_temp();
    let base = store.apply(&small_city()).expect("valid batch").revision;
    let error = store
        .set_edge_status(EdgeId(1234), TraversalStatus::Blocked, "wall")
        .expect_err("no such edge");
    assert!(
        matches!(
            error,
            Error::EdgeNotFound {
                edge_id: EdgeId(1234)
            }
        ),
        "{error}"
    );
    // Edge 2 is the observational Target-Target edge.
    let error = store
        .set_edge_status(EdgeId(2), TraversalStatus::Blocked, "wall")
        .expect_err("not traversable");
    assert!(
        matches!(
            error,
            Error::NotTraversable {
                edge_id: EdgeId(2),
                ..
            }
        ),
        "{error}"
    );
    assert!(error.to_string().contains("edge 2"), "{error}");
    assert_eq!(store.revision().expect("revision"), base);
}

#[test]
fn a_status_write_patches_the_cached_local_graph_as_a_rebuild_would_make_it() {
    let (dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let crossing = EdgeId(5);
    let scope = Scope::between(spade_model::NodeId(1), spade_model::NodeId(6));
    // Cached before the write, and still held by a reader (the patch must not change it).
    let held = store
        .local_graph(scope, TaskMode::PathFinding)
        .expect("graph");
    let blocked_at = store
        .set_edge_status(crossing, TraversalStatus::Blocked, "a crate")
        .expect("block");
    let patched = store
        .local_graph(scope, TaskMode::PathFinding)
        .expect("graph");
    assert_eq!(patched.revision, blocked_at);
    let arcs: Vec<usize> = (0..patched.edge_ids.len())
        .filter(|arc| patched.edge_ids[*arc] == crossing.0)
        .collect();
    assert!(!arcs.is_empty());
    assert!(arcs.iter().all(|arc| !patched.is_passable(*arc)));
    assert!(
        arcs.iter().all(|arc| held.is_passable(*arc)),
        "a held graph is not changed"
    );

    // What a reopened store rebuilds from its projection index is the same graph.
    drop(store);
    let store = spade_migrations::open(dir.path()).expect("reopen");
    let rebuilt = store
        .local_graph(scope, TaskMode::PathFinding)
        .expect("graph");
    assert_eq!(*rebuilt, *patched);
}

#[test]
fn a_cached_graph_already_stale_is_not_patched_but_rebuilt() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let crossing = EdgeId(5);
    let scope = Scope::between(spade_model::NodeId(1), spade_model::NodeId(6));
    store
        .local_graph(scope, TaskMode::PathFinding)
        .expect("graph");
    // A cost change (not a status-only write) leaves the cached graph stale...
    let mut edge = store.edge(crossing).expect("read").expect("the crossing");
    if let Relation::Traversable { cost, .. } = &mut edge.relation {
        *cost += 5.0;
    }
    let mut batch = spade_storage::WriteBatch::new("remap");
    batch.upsert_edge(edge);
    store.apply(&batch).expect("valid batch");
    // ...so the status writes after it do not patch it: the read rebuilds it, with both.
    store
        .set_edge_status(crossing, TraversalStatus::Blocked, "a crate")
        .expect("block");
    let cleared_at = store
        .set_edge_status(crossing, TraversalStatus::Traversable, "gone")
        .expect("clear");
    let graph = store
        .local_graph(scope, TaskMode::PathFinding)
        .expect("graph");
    assert_eq!(graph.revision, cleared_at);
    let arcs: Vec<usize> = (0..graph.edge_ids.len())
        .filter(|arc| graph.edge_ids[*arc] == crossing.0)
        .collect();
    assert!(arcs.iter().all(|arc| graph.is_passable(*arc)));
    let fresh = store.edge(crossing).expect("read").expect("the crossing");
    assert!(
        arcs.iter()
            .all(|arc| graph.weights[*arc] == fresh.relation.weight())
    );
}

/// One decision's two writes: the crossing (a pose edge, 5) Blocked and the Target-Target
/// edge it takes down (1), each with its reason.
fn crossing_and_its_target_edge_blocked() -> [StatusWrite<'static>; 2] {
    [
        StatusWrite {
            edge_id: EdgeId(5),
            status: TraversalStatus::Blocked,
            reason: "a crate across the crossing",
        },
        StatusWrite {
            edge_id: EdgeId(1),
            status: TraversalStatus::Blocked,
            reason: "the local layers have no way around",
        },
    ]
}

#[test]
fn two_status_changes_of_one_decision_are_one_revision_keeping_each_reason() {
    let (dir, store) = open_temp();
    let base = store.apply(&small_city()).expect("valid batch").revision;
    let writes = crossing_and_its_target_edge_blocked();
    let (crossing, target_edge) = (writes[0].edge_id, writes[1].edge_id);
    let written = store.set_edge_statuses(&writes).expect("block both");
    assert_eq!(written, base + 1, "one revision for both");
    assert_eq!(status_of(&store, crossing), Some(TraversalStatus::Blocked));
    assert_eq!(
        status_of(&store, target_edge),
        Some(TraversalStatus::Blocked)
    );
    let record = store.change(written).expect("read").expect("a record");
    assert_eq!(record.session, STATUS_SESSION);
    let edges: Vec<EdgeId> = record.edges.iter().map(|change| change.edge_id).collect();
    assert_eq!(edges, [target_edge, crossing]);
    assert_eq!(
        record.reason.as_deref(),
        Some(
            "edge 5 Blocked: a crate across the crossing; \
             edge 1 Blocked: the local layers have no way around"
        )
    );
    // Again: nothing changes, nothing is written.
    assert_eq!(store.set_edge_statuses(&writes).expect("again"), written);

    // All or nothing: an unknown edge in the write leaves the pose edge as it was.
    let error = store
        .set_edge_statuses(&[
            StatusWrite {
                edge_id: EdgeId(3),
                status: TraversalStatus::Blocked,
                reason: "wall",
            },
            StatusWrite {
                edge_id: EdgeId(1234),
                status: TraversalStatus::Blocked,
                reason: "wall",
            },
        ])
        .expect_err("no such edge");
    assert!(
        matches!(
            error,
            Error::EdgeNotFound {
                edge_id: EdgeId(1234)
            }
        ),
        "{error}"
    );
    assert_eq!(
        status_of(&store, EdgeId(3)),
        Some(TraversalStatus::Traversable)
    );
    assert_eq!(store.revision().expect("revision"), written);

    // Durable: a reopened store has both.
    drop(store);
    let store = spade_migrations::open(dir.path()).expect("reopen");
    assert_eq!(status_of(&store, crossing), Some(TraversalStatus::Blocked));
    assert_eq!(
        status_of(&store, target_edge),
        Some(TraversalStatus::Blocked)
    );
}

#[test]
fn a_bulk_record_and_a_status_record_go_to_separate_trees_and_both_read_back() {
    // A status write's record must not share sled leaves with a bulk load's records of
    // megabytes (keys::LARGE_CHANGE_BYTES).
    let (_dir, store) = open_temp();
    let mut bulk = small_city();
    for index in 0..200u64 {
        bulk.upsert_node(spade_model::Node::target(
            spade_model::NodeId(1_000 + index),
            &format!("extra-{index}"),
            "car",
            [index as f64, 50.0, 0.0],
        ));
    }
    let bulk_revision = store.apply(&bulk).expect("bulk").revision;
    let status_revision = store
        .set_edge_status(EdgeId(5), TraversalStatus::Blocked, "a parked car")
        .expect("status");
    let raw = store.raw();
    let key = |revision: u64| revision.to_be_bytes();
    let large = raw.tree("large_changes").expect("tree");
    let small = raw.tree("changes").expect("tree");
    assert!(large.get(&key(bulk_revision)).expect("get").is_some());
    assert!(small.get(&key(bulk_revision)).expect("get").is_none());
    assert!(small.get(&key(status_revision)).expect("get").is_some());
    assert!(large.get(&key(status_revision)).expect("get").is_none());
    let bulk_record = store
        .change(bulk_revision)
        .expect("read")
        .expect("bulk record");
    assert!(bulk_record.nodes.len() > 200);
    let status_record = store
        .change(status_revision)
        .expect("read")
        .expect("status record");
    assert_eq!(status_record.edges.len(), 1);
    assert_eq!(status_record.reason.as_deref(), Some("a parked car"));
    assert!(store.change(status_revision + 1).expect("read").is_none());
}

/// Copies the store's folder (records and cache) as it is on disk now, as a crash would
/// leave it: the store stays open.
fn copy_as_crashed(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).expect("create copy");
    for entry in std::fs::read_dir(from).expect("read store folder") {
        let entry = entry.expect("entry");
        let target = to.join(entry.file_name());
        if entry.file_type().expect("file type").is_dir() {
            copy_as_crashed(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).expect("copy file");
        }
    }
}

#[test]
fn a_committed_status_is_read_at_once_and_on_disk_once_waited_for() {
    let (dir, store) = open_temp();
    let base = store.apply(&small_city()).expect("valid batch").revision;
    // Durable at once: nothing to wait for.
    store.wait_flushed(base).expect("a flushed batch");
    let writes = crossing_and_its_target_edge_blocked();
    let (crossing, target_edge) = (writes[0].edge_id, writes[1].edge_id);
    let scope = Scope::between(spade_model::NodeId(1), spade_model::NodeId(6));
    let before = store
        .local_graph(scope, TaskMode::PathFinding)
        .expect("graph");

    let revision = store.commit_edge_statuses(&writes).expect("commit");
    assert_eq!(revision, base + 1, "one revision for both");
    // Every read sees it before it is durable: the records, the change log, the planner's
    // graph of the crossing's scope.
    assert_eq!(status_of(&store, crossing), Some(TraversalStatus::Blocked));
    assert_eq!(store.revision().expect("revision"), revision);
    assert!(store.change(revision).expect("read").is_some());
    let after = store
        .local_graph(scope, TaskMode::PathFinding)
        .expect("graph");
    assert!(after.revision > before.revision);

    store.wait_flushed(revision).expect("flushed");
    store
        .wait_flushed(revision)
        .expect("a second wait returns at once");
    // On disk once waited for: a copy taken now, with the store still open, has it.
    let copy = tempfile::tempdir().expect("tempdir");
    copy_as_crashed(dir.path(), copy.path());
    let crashed = spade_migrations::open(copy.path()).expect("open the copy");
    assert_eq!(crashed.revision().expect("revision"), revision);
    assert_eq!(
        status_of(&crashed, crossing),
        Some(TraversalStatus::Blocked)
    );
    assert_eq!(
        status_of(&crashed, target_edge),
        Some(TraversalStatus::Blocked)
    );
    let record = crashed.change(revision).expect("read").expect("a record");
    assert_eq!(record.edges.len(), 2);
    let report = crashed.check_consistency().expect("check");
    assert!(report.is_consistent(), "{report:?}");

    // Writing the same statuses again commits nothing; its wait returns too.
    let again = store
        .commit_edge_statuses(&[StatusWrite {
            edge_id: crossing,
            status: TraversalStatus::Blocked,
            reason: "seen again",
        }])
        .expect("again");
    assert_eq!(again, revision);
    store.wait_flushed(again).expect("flushed");
}

#[test]
fn toggling_a_status_keeps_every_index_whole() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let incidence_before = store.edges_of(spade_model::NodeId(1)).expect("incidence");
    for status in [TraversalStatus::Blocked, TraversalStatus::Traversable] {
        store
            .set_edge_status(EdgeId(5), status, "toggled")
            .expect("status");
        let report = store.check_consistency().expect("check");
        assert!(report.is_consistent(), "after {status:?}: {report:?}");
    }
    assert_eq!(
        store.edges_of(spade_model::NodeId(1)).expect("incidence"),
        incidence_before
    );
}
