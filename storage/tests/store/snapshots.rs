//! rkyv layer snapshots: CSR contents, rebuild on write, unaligned bytes.

use spade_model::{Edge, EdgeId, NodeId, Relation, Scope, TaskMode};
use spade_storage::{CsrGraph, LayerSnapshot, WriteBatch};

use crate::fixtures::{open_temp, small_city};

/// The snapshot of `level` (a level of the small city with two arcs) is rebuilt, not read,
/// and holds both arcs.
fn assert_rebuilt_with_both_arcs(store: &spade_storage::Store, level: Scope) {
    let snapshot = store
        .snapshot(level, TaskMode::PathFinding)
        .expect("rebuilt");
    assert!(snapshot.was_rebuilt());
    assert_eq!(snapshot.graph().expect("valid").targets.len(), 2);
}

#[test]
fn a_snapshot_is_the_projected_csr_and_is_reused_until_its_scope_changes() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let level = Scope::Within(NodeId(7));

    let cached = store
        .local_graph(level, TaskMode::PathFinding)
        .expect("load");
    let first = store
        .snapshot(level, TaskMode::PathFinding)
        .expect("stored by local_graph");
    assert!(!first.was_rebuilt());
    let first = {
        store
            .raw()
            .cache_tree("snapshots")
            .expect("tree")
            .clear()
            .expect("clear");
        store.snapshot(level, TaskMode::PathFinding).expect("build")
    };
    assert!(first.was_rebuilt());
    let graph = first.graph().expect("valid");
    let node_ids: Vec<u64> = graph.node_ids.iter().map(|id| id.to_native()).collect();
    assert_eq!(node_ids, [8, 9]);
    assert_eq!(graph.targets.len(), 2, "one undirected edge, two arcs");
    assert_eq!(graph.weights[0].to_native(), 10.0);
    assert_eq!(first.revision().expect("revision"), 1);

    let second = store.snapshot(level, TaskMode::PathFinding).expect("reuse");
    assert!(!second.was_rebuilt());

    // A write elsewhere leaves it alone ...
    let mut batch = WriteBatch::new("elsewhere");
    batch.upsert_edge(Edge::new(
        EdgeId(40),
        NodeId(3),
        NodeId(4),
        Relation::traversable(11.0),
    ));
    store.apply(&batch).expect("write");
    assert!(
        !store
            .snapshot(level, TaskMode::PathFinding)
            .expect("reuse")
            .was_rebuilt()
    );

    // ... a write in its scope rebuilds it.
    let mut batch = WriteBatch::new("here");
    batch.upsert_edge(Edge::new(
        EdgeId(41),
        NodeId(9),
        NodeId(8),
        Relation::traversable(12.0),
    ));
    let commit = store.apply(&batch).expect("write");
    let rebuilt = store
        .snapshot(level, TaskMode::PathFinding)
        .expect("rebuild");
    assert!(rebuilt.was_rebuilt());
    assert_eq!(rebuilt.revision().expect("revision"), commit.revision);
    assert_eq!(rebuilt.graph().expect("valid").targets.len(), 4);
    // The in-memory cache follows the same stamps.
    assert_eq!(cached.arc_count(), 2);
    let reloaded = store
        .local_graph(level, TaskMode::PathFinding)
        .expect("reload");
    assert_eq!(reloaded.arc_count(), 4);
    assert_eq!(reloaded.revision, commit.revision);
    assert!(std::sync::Arc::ptr_eq(
        &reloaded,
        &store
            .local_graph(level, TaskMode::PathFinding)
            .expect("hit")
    ));
}

#[test]
fn snapshots_read_from_deliberately_unaligned_bytes() {
    let edges = vec![
        Edge::new(
            EdgeId(1),
            NodeId(10),
            NodeId(11),
            Relation::traversable(1.5),
        ),
        Edge::new(
            EdgeId(2),
            NodeId(11),
            NodeId(12),
            Relation::traversable(2.5),
        ),
    ];
    let graph = CsrGraph::from_edges(7, TaskMode::PathFinding, &edges);
    let archived = rkyv::to_bytes::<rkyv::rancor::Error>(&graph).expect("encode");

    for offset in 1..16 {
        // The archive starts `offset` bytes into a 16-aligned buffer, as sled may hand it.
        let mut buffer = rkyv::util::AlignedVec::<16>::new();
        buffer.extend_from_slice(&vec![0u8; offset]);
        buffer.extend_from_slice(&archived);
        let unaligned = &buffer[offset..];
        if offset % 8 != 0 {
            // The root holds u64s: reading it in place from these bytes fails the checked
            // access, which is why the store never does.
            assert!(
                rkyv::access::<spade_storage::ArchivedCsrGraph, rkyv::rancor::Error>(unaligned)
                    .is_err(),
                "offset {offset}"
            );
        }
        // ... the snapshot copies and validates.
        let snapshot = LayerSnapshot::from_bytes(unaligned).expect("aligned copy validates");
        let read = snapshot.graph().expect("valid");
        assert_eq!(read.revision.to_native(), 7);
        let weights: Vec<f64> = read.weights.iter().map(|w| w.to_native()).collect();
        assert_eq!(weights, [1.5, 1.5, 2.5, 2.5]);
    }
}

#[test]
fn a_damaged_snapshot_is_an_error_not_a_crash() {
    let graph = CsrGraph::from_edges(
        1,
        TaskMode::PathFinding,
        &[Edge::new(
            EdgeId(1),
            NodeId(1),
            NodeId(2),
            Relation::traversable(1.0),
        )],
    );
    let mut archived = rkyv::to_bytes::<rkyv::rancor::Error>(&graph)
        .expect("encode")
        .to_vec();
    let len = archived.len();
    // Point the root's relative offsets somewhere else.
    for byte in &mut archived[len - 16..] {
        *byte = 0xff;
    }
    assert!(LayerSnapshot::from_bytes(&archived).is_err());
    assert!(LayerSnapshot::from_bytes(&[]).is_err());
}

#[test]
fn a_rebuild_drops_cached_graphs_and_snapshots() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let level = Scope::Within(NodeId(2));
    let before = store
        .local_graph(level, TaskMode::PathFinding)
        .expect("load");
    assert_eq!(before.arc_count(), 2);
    // Damage the projection index behind the store's back, and cache the damage.
    let projection = store.raw().tree("projection").expect("tree");
    for entry in projection.iter() {
        let (key, _) = entry.expect("entry");
        projection.remove(&key).expect("remove");
    }
    store
        .raw()
        .cache_tree("snapshots")
        .expect("tree")
        .clear()
        .expect("clear");
    store
        .raw()
        .tree("scope_rev")
        .expect("tree")
        .clear()
        .expect("clear");
    let damaged = store
        .snapshot(level, TaskMode::PathFinding)
        .expect("build from damage");
    assert_eq!(damaged.graph().expect("valid").targets.len(), 0);
    assert!(!store.check_consistency().expect("check").is_consistent());

    store.rebuild_indexes().expect("rebuild");
    assert!(store.check_consistency().expect("check").is_consistent());
    assert_rebuilt_with_both_arcs(&store, level);
    let graph = store
        .local_graph(level, TaskMode::PathFinding)
        .expect("reload");
    assert_eq!(graph.arc_count(), 2);
}

#[test]
fn a_damaged_stored_snapshot_is_rebuilt() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let level = Scope::Within(NodeId(2));
    store.snapshot(level, TaskMode::PathFinding).expect("build");
    let snapshots = store.raw().cache_tree("snapshots").expect("tree");
    let (key, _) = snapshots.iter().next().expect("one").expect("entry");
    snapshots.insert(&key, b"garbage").expect("damage");
    assert_rebuilt_with_both_arcs(&store, level);
}

#[test]
fn a_cached_graph_is_answered_until_a_write_touches_its_scope() {
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let level = Scope::Within(NodeId(7));
    let load = || {
        store
            .local_graph(level, TaskMode::PathFinding)
            .expect("load")
    };
    let first = load();
    // No write since: the cached graph, without a look at the scope's revision.
    assert!(std::sync::Arc::ptr_eq(&first, &load()));

    // A write elsewhere: the commit leaves the graph current (it restamps the graphs of the
    // scopes it did not touch), and it is answered as before.
    let mut batch = WriteBatch::new("elsewhere");
    batch.upsert_edge(Edge::new(
        EdgeId(40),
        NodeId(3),
        NodeId(4),
        Relation::traversable(11.0),
    ));
    store.apply(&batch).expect("write");
    assert!(std::sync::Arc::ptr_eq(&first, &load()));
    assert!(std::sync::Arc::ptr_eq(&first, &load()));

    // A write in its scope right after a read that needed no look: the new graph.
    let mut batch = WriteBatch::new("here");
    batch.upsert_edge(Edge::new(
        EdgeId(41),
        NodeId(9),
        NodeId(8),
        Relation::traversable(12.0),
    ));
    let commit = store.apply(&batch).expect("write");
    let after = load();
    assert!(!std::sync::Arc::ptr_eq(&first, &after));
    assert_eq!(after.arc_count(), 4);
    assert_eq!(after.revision, commit.revision);
    assert!(std::sync::Arc::ptr_eq(&after, &load()));
}

#[test]
fn snapshots_live_in_the_cache_and_survive_a_close() {
    let dir = tempfile::tempdir().expect("tempdir");
    let level = Scope::Within(NodeId(2));
    {
        let store = spade_migrations::open(dir.path()).expect("open");
        store.apply(&small_city()).expect("valid batch");
        assert!(
            store
                .snapshot(level, TaskMode::PathFinding)
                .expect("build")
                .was_rebuilt()
        );
        // Not a tree of the records: a write batch's flush never carries it.
        assert!(!store.raw().tree_names().contains(&"snapshots".to_owned()));
        assert_eq!(store.raw().cache_tree("snapshots").expect("tree").len(), 1);
        store.close().expect("close");
    }
    let store = spade_migrations::open(dir.path()).expect("reopen");
    assert!(
        !store
            .snapshot(level, TaskMode::PathFinding)
            .expect("stored")
            .was_rebuilt()
    );
}

#[test]
fn a_cache_that_does_not_open_is_started_again_and_the_records_are_untouched() {
    let dir = tempfile::tempdir().expect("tempdir");
    let level = Scope::Within(NodeId(2));
    let records = {
        let store = spade_migrations::open(dir.path()).expect("open");
        store.apply(&small_city()).expect("valid batch");
        store.snapshot(level, TaskMode::PathFinding).expect("build");
        store.put_derived("ids", 1, &vec![1u64]).expect("put");
        let records = store.raw().dump().expect("dump");
        store.close().expect("close");
        records
    };
    let cache = dir.path().join(spade_storage::raw::CACHE_DIR);
    std::fs::write(cache.join("conf"), b"not a sled config").expect("damage the cache");
    let store = spade_migrations::open(dir.path()).expect("opens with a new cache");
    assert_eq!(store.raw().dump().expect("dump"), records);
    assert!(store.check_consistency().expect("check").is_consistent());
    assert_eq!(store.get_derived::<Vec<u64>>("ids").expect("get"), None);
    assert_rebuilt_with_both_arcs(&store, level);
}

#[test]
fn a_snapshot_stamped_past_its_scope_is_rebuilt() {
    // As if the records were restored from an older copy while the cache kept newer snapshots:
    // the scope's stamp falls behind the stored snapshot's.
    let (_dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    let level = Scope::Within(NodeId(2));
    let stored = store.snapshot(level, TaskMode::PathFinding).expect("build");
    assert!(stored.revision().expect("stamp") > 0);
    store
        .raw()
        .tree("scope_rev")
        .expect("tree")
        .clear()
        .expect("clear");
    let again = store.snapshot(level, TaskMode::PathFinding).expect("read");
    assert!(again.was_rebuilt());
    assert_eq!(again.revision().expect("stamp"), 0);
}
