//! Migrations: a store built at an old schema version opens with the new code.

use std::collections::BTreeMap;

use spade_migrations::frozen::{v2, v6};
use spade_model::{Edge, EdgeId, Node, NodeId, Relation, Scope, SymbolicKind, TaskMode};
use spade_storage::keys::{meta, tree};
use spade_storage::{Digest, Error, Lineage, RawStore, RawTree, Store, WriteBatch};

/// Two targets with a level and two poses each, joined at pose level: edges of every relation
/// in several scopes.
fn scene() -> WriteBatch {
    let mut batch = WriteBatch::new("migration-fixture");
    for (t, x) in [(1u64, 0.0), (10, 40.0)] {
        let mut target = Node::target(NodeId(t), &format!("target-{t}"), "building", [x, 0.0, 0.0]);
        target.fields = spade_model::LayerFields::Target {
            inspection: spade_model::InspectionStatus::Pending,
            transition_level: Some(NodeId(t + 1)),
        };
        batch
            .upsert_node(target)
            .upsert_node(Node::level(
                NodeId(t + 1),
                NodeId(t),
                "level-0",
                0,
                [x, 0.0, 0.0],
            ))
            .upsert_node(Node::pose(
                NodeId(t + 2),
                NodeId(t + 1),
                "pose-0",
                [x - 5.0, 0.0, 1.5],
                0.0,
            ))
            .upsert_node(Node::pose(
                NodeId(t + 3),
                NodeId(t + 1),
                "pose-1",
                [x + 5.0, 0.0, 1.5],
                0.0,
            ))
            .upsert_edge(Edge::new(
                EdgeId(t),
                NodeId(t + 2),
                NodeId(t + 3),
                Relation::traversable(10.0),
            ))
            .upsert_edge(Edge::new(
                EdgeId(t + 1),
                NodeId(t + 2),
                NodeId(t + 3),
                Relation::Symbolic {
                    kind: SymbolicKind::Adjacent,
                },
            ))
            .upsert_edge(Edge::new(
                EdgeId(t + 2),
                NodeId(t),
                NodeId(t + 1),
                Relation::Symbolic {
                    kind: SymbolicKind::ParentChild,
                },
            ));
    }
    batch
        .upsert_edge(Edge::new(
            EdgeId(100),
            NodeId(1),
            NodeId(10),
            Relation::traversable(40.0),
        ))
        .upsert_edge(Edge::new(
            EdgeId(101),
            NodeId(1),
            NodeId(10),
            Relation::Observational {
                confidence: 0.7,
                distance: 40.0,
            },
        ))
        .upsert_edge(Edge::new(
            EdgeId(102),
            NodeId(4),
            NodeId(12),
            Relation::traversable(30.0),
        ));
    batch
}

fn scopes() -> Vec<Scope> {
    vec![
        Scope::Global,
        Scope::Within(NodeId(1)),
        Scope::Within(NodeId(2)),
        Scope::Within(NodeId(11)),
        Scope::between(NodeId(1), NodeId(10)),
    ]
}

fn projections(store: &Store) -> BTreeMap<(Scope, TaskMode), Vec<Edge>> {
    let mut all = BTreeMap::new();
    for scope in scopes() {
        for mode in TaskMode::ALL {
            all.insert(
                (scope, mode),
                store.project(scope, mode).expect("project").edges,
            );
        }
    }
    all
}

/// Rewrites every change record as version 2 wrote it (no reason), with the frozen types.
fn downgrade_changes_to_v2(raw: &RawStore) {
    let changes = raw.tree(tree::CHANGES).expect("tree");
    let mut rewritten = Vec::new();
    for entry in changes.iter() {
        let (key, value) = entry.expect("entry");
        if key.len() != 8 {
            rewritten.push((key, None));
            continue;
        }
        let record = v6::decode_change(&value)
            .expect("a version-6 record")
            .into_current();
        let old = v2::ChangeRecord::from_current(record);
        let encoded = rkyv::to_bytes::<rkyv::rancor::Error>(&old).expect("encode v2");
        rewritten.push((key, Some(encoded.to_vec())));
    }
    changes.apply(rewritten).expect("rewrite");
}

/// Moves every entry of `from` into `to`, leaving `from` empty.
fn move_entries(from: &RawTree, to: &RawTree) {
    let entries: Vec<_> = from
        .iter()
        .map(|entry| entry.map(|(key, value)| (key, Some(value))))
        .collect::<Result<_, _>>()
        .expect("entries");
    to.apply(entries).expect("copy");
    from.clear().expect("clear");
}

/// Turns a current store into what schema version 6 wrote: edges (in `edges`, in the
/// projection index, in the change records) without attributes. The lineage digests are left
/// as they were (of the version-7 records): step 7 computes them again.
fn downgrade_to_v6(raw: &RawStore) {
    for name in [tree::EDGES, tree::PROJECTION] {
        let records = raw.tree(name).expect("tree");
        let old: Vec<_> = records
            .iter()
            .map(|entry| {
                let (key, value) = entry.expect("entry");
                let edge: Edge = spade_storage::codec::decode(&value, &String::new).expect("edge");
                (key, Some(v6::encode_edge(edge)))
            })
            .collect();
        records.apply(old).expect("rewrite");
    }
    for name in [tree::CHANGES, tree::LARGE_CHANGES] {
        let changes = raw.tree(name).expect("tree");
        let old: Vec<_> = changes
            .iter()
            .filter_map(|entry| {
                let (key, value) = entry.expect("entry");
                let record: spade_storage::ChangeRecord =
                    spade_storage::codec::decode(&value, &String::new).ok()?;
                let old = v6::ChangeRecord::from_current(record);
                let bytes = rkyv::to_bytes::<rkyv::rancor::Error>(&old).expect("encode v6");
                Some((key, Some(bytes.to_vec())))
            })
            .collect();
        changes.apply(old).expect("rewrite");
    }
    raw.set_schema_version(6).expect("set version");
}

/// Turns a current store into what schema version 5 wrote: as version 6, and no store id, no
/// lineage, and cache values without a lineage stamp.
fn downgrade_to_v5(raw: &RawStore) {
    downgrade_to_v6(raw);
    for name in [tree::SNAPSHOTS, tree::DERIVED] {
        let cache = raw.cache_tree(name).expect("cache tree");
        let unstamped: Vec<_> = cache
            .iter()
            .map(|entry| entry.map(|(key, value)| (key, Some(value[Lineage::BYTES..].to_vec()))))
            .collect::<Result<_, _>>()
            .expect("entries");
        cache.apply(unstamped).expect("unstamped");
    }
    raw.tree(tree::META)
        .expect("meta")
        .remove(meta::STORE_ID)
        .expect("remove");
    raw.drop_tree(tree::LINEAGE).expect("drop");
    raw.set_schema_version(5).expect("set version");
}

/// Turns a current store into what schema version 4 wrote: as version 5, and the layer
/// snapshots and derived data back in trees of the records database, the cache database empty,
/// and every change record in `changes`.
fn downgrade_to_v4(raw: &RawStore) {
    downgrade_to_v5(raw);
    for name in [tree::SNAPSHOTS, tree::DERIVED] {
        move_entries(
            &raw.cache_tree(name).expect("cache tree"),
            &raw.tree(name).expect("record tree"),
        );
    }
    move_entries(
        &raw.tree(tree::LARGE_CHANGES).expect("large changes"),
        &raw.tree(tree::CHANGES).expect("changes"),
    );
    raw.set_schema_version(4).expect("set version");
}

/// Turns a current store into exactly what schema version 3 wrote: no nodes revision and no
/// derived data.
fn downgrade_to_v3(raw: &RawStore) {
    downgrade_to_v4(raw);
    raw.tree(tree::META)
        .expect("meta")
        .remove(meta::NODES_REVISION)
        .expect("remove");
    raw.drop_tree(tree::DERIVED).expect("drop");
    raw.set_schema_version(3).expect("set version");
}

/// Turns a current store into exactly what schema version 2 wrote: as version 3, and change
/// records without a reason; every other tree is unchanged.
fn downgrade_to_v2(path: &std::path::Path) {
    let raw = RawStore::open(path).expect("raw open");
    downgrade_to_v3(&raw);
    downgrade_changes_to_v2(&raw);
    raw.set_schema_version(2).expect("set version");
}

/// Turns a current store into exactly what schema version 1 wrote: as version 2, and without
/// the projection index, the scope stamps and the snapshots.
fn downgrade_to_v1(path: &std::path::Path) {
    let raw = RawStore::open(path).expect("raw open");
    downgrade_to_v3(&raw);
    downgrade_changes_to_v2(&raw);
    for name in [tree::PROJECTION, tree::SCOPE_REV, tree::SNAPSHOTS] {
        raw.drop_tree(name).expect("drop");
    }
    raw.set_schema_version(1).expect("set version");
}

fn dump(raw: &RawStore) -> spade_storage::raw::Dump {
    raw.dump().expect("dump")
}

#[test]
fn a_new_store_runs_every_step() {
    let dir = tempfile::tempdir().expect("tempdir");
    let raw = RawStore::open(dir.path()).expect("open");
    let applied =
        spade_migrations::migrate_to(&raw, spade_migrations::latest_version()).expect("migrate");
    assert_eq!(applied, [1, 2, 3, 4, 5, 6, 7]);
    assert_eq!(
        raw.schema_version().expect("version"),
        Some(spade_storage::SCHEMA_VERSION)
    );
    // and none the second time
    assert!(
        spade_migrations::migrate_to(&raw, spade_storage::SCHEMA_VERSION)
            .expect("migrate")
            .is_empty()
    );
}

#[test]
fn a_version_1_store_gets_its_projection_index_at_open() {
    let dir = tempfile::tempdir().expect("tempdir");
    let expected = {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
        projections(&store)
    };
    downgrade_to_v1(dir.path());

    // The current code refuses to use it unmigrated ...
    let error = Store::open(dir.path()).err().expect("outdated");
    assert!(
        matches!(
            error,
            Error::SchemaOutdated {
                found: 1,
                current: spade_storage::SCHEMA_VERSION
            }
        ),
        "{error}"
    );

    // ... and migrates it at open.
    let store = spade_migrations::open(dir.path()).expect("migrate at open");
    assert_eq!(
        store.stats().expect("stats").schema_version,
        spade_storage::SCHEMA_VERSION
    );
    let report = store.check_consistency().expect("check");
    assert!(report.is_consistent(), "{report:#?}");
    assert_eq!(projections(&store), expected);
    assert_eq!(
        store
            .project(Scope::Global, TaskMode::PathFinding)
            .expect("p")
            .entries_read,
        1
    );
    // Snapshots build from the migrated index.
    let snapshot = store
        .snapshot(Scope::Within(NodeId(2)), TaskMode::PathFinding)
        .expect("snapshot");
    assert_eq!(snapshot.graph().expect("valid").targets.len(), 2);
    // And writes go on from the migrated revision.
    let mut batch = WriteBatch::new("after-migration");
    batch.delete_edge(EdgeId(102));
    assert_eq!(store.apply(&batch).expect("write").revision, 2);
    assert!(store.check_consistency().expect("check").is_consistent());
}

#[test]
fn step_2_is_idempotent() {
    let dir = tempfile::tempdir().expect("tempdir");
    {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
    }
    downgrade_to_v1(dir.path());
    let raw = RawStore::open(dir.path()).expect("open");
    spade_migrations::migrate_to(&raw, 2).expect("first run");
    let once = dump(&raw);
    // As if the process died after the step but before it recorded its version.
    raw.set_schema_version(1).expect("rewind");
    spade_migrations::migrate_to(&raw, 2).expect("second run");
    assert_eq!(dump(&raw), once);
}

#[test]
fn a_store_from_newer_code_is_left_untouched() {
    let dir = tempfile::tempdir().expect("tempdir");
    let raw = RawStore::open(dir.path()).expect("open");
    raw.set_schema_version(9).expect("set");
    let before = dump(&raw);
    let error = spade_migrations::migrate_to(&raw, 2).expect_err("too new");
    assert!(
        matches!(
            error,
            Error::SchemaTooNew {
                found: 9,
                supported: spade_storage::SCHEMA_VERSION
            }
        ),
        "{error}"
    );
    assert_eq!(dump(&raw), before);
}

#[test]
fn frozen_v1_edges_read_the_version_6_encoding() {
    // Versions 2 to 6 did not change the edge encoding; this guards that the frozen copies
    // still match each other byte for byte, for every relation.
    for (relation, kind) in [
        (
            Relation::traversable(2.0),
            spade_model::RelationKind::Traversable,
        ),
        (
            Relation::Symbolic {
                kind: SymbolicKind::Custom("x".into()),
            },
            spade_model::RelationKind::Symbolic,
        ),
        (
            Relation::Observational {
                confidence: 0.1,
                distance: 3.0,
            },
            spade_model::RelationKind::Observational,
        ),
    ] {
        let edge = Edge::new(EdgeId(5), NodeId(6), NodeId(7), relation);
        let bytes = v6::encode_edge(edge);
        let read = spade_migrations::frozen::v1::decode_edge(&bytes[..]).expect("decode");
        assert_eq!(
            (read.id, read.src, read.dst, read.relation_kind()),
            (5, NodeId(6), NodeId(7), kind)
        );
    }
}

#[test]
fn version_2_change_records_gain_an_empty_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let expected = {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
        let mut batch = WriteBatch::new("second");
        batch.delete_edge(EdgeId(102));
        store.apply(&batch).expect("write");
        [
            store.change(1).expect("read"),
            store.change(2).expect("read"),
        ]
    };
    downgrade_to_v2(dir.path());
    let error = Store::open(dir.path()).err().expect("outdated");
    assert!(
        matches!(error, Error::SchemaOutdated { found: 2, .. }),
        "{error}"
    );

    let store = spade_migrations::open(dir.path()).expect("migrate at open");
    for (revision, expected) in [1u64, 2].into_iter().zip(expected) {
        let record = store.change(revision).expect("decodes as version 3");
        assert!(record.is_some(), "revision {revision}");
        assert_eq!(record, expected, "revision {revision}");
    }
    let mut batch = WriteBatch::new("robot-1").with_reason("door found closed");
    batch.delete_edge(EdgeId(100));
    let commit = store.apply(&batch).expect("write with a reason");
    let record = store
        .change(commit.revision)
        .expect("read")
        .expect("record");
    assert_eq!(record.reason.as_deref(), Some("door found closed"));
    assert_eq!(record.session, "robot-1");
}

#[test]
fn step_3_resumes_after_the_last_chunk_it_wrote() {
    let dir = tempfile::tempdir().expect("tempdir");
    {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
        let mut more = WriteBatch::new("more");
        more.delete_edge(EdgeId(102));
        store.apply(&more).expect("write");
    }
    downgrade_to_v2(dir.path());
    // As if a run died after rewriting revision 1: that record is already in today's format
    // and the marker says so.
    {
        let raw = RawStore::open(dir.path()).expect("open");
        let changes = raw.tree(tree::CHANGES).expect("tree");
        let key = spade_storage::keys::id(1).to_vec();
        let stored = changes.get(&key).expect("get").expect("record 1");
        let old = v2::decode_change(&stored).expect("a version-2 record");
        let new = spade_storage::codec::encode(&old.into_current()).expect("encode");
        changes
            .apply([
                (key, Some(new.to_vec())),
                (
                    b"~migration-0003-done-through".to_vec(),
                    Some(1u64.to_be_bytes().to_vec()),
                ),
            ])
            .expect("partial run");
    }
    let store = spade_migrations::open(dir.path()).expect("resume");
    assert!(store.change(1).expect("record 1").is_some());
    assert!(store.change(2).expect("record 2").is_some());
    assert!(store.check_consistency().expect("check").is_consistent());
}

#[test]
fn a_version_3_store_gets_its_nodes_revision_at_open() {
    let dir = tempfile::tempdir().expect("tempdir");
    {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
        let mut batch = WriteBatch::new("edges only");
        batch.delete_edge(EdgeId(102));
        store.apply(&batch).expect("write");
        store.put_derived("ids", 1, &vec![1u64]).expect("put");
        store.flush().expect("flush");
    }
    {
        let raw = RawStore::open(dir.path()).expect("raw open");
        downgrade_to_v3(&raw);
    }
    let error = Store::open(dir.path()).err().expect("outdated");
    assert!(
        matches!(error, Error::SchemaOutdated { found: 3, .. }),
        "{error}"
    );

    let store = spade_migrations::open(dir.path()).expect("migrate at open");
    // Version 3 did not record which revision changed a node last: the current revision is
    // the one that is known to be no earlier.
    assert_eq!(store.nodes_revision().expect("stamp"), 2);
    assert_eq!(store.get_derived::<Vec<u64>>("ids").expect("get"), None);
    assert!(store.check_consistency().expect("check").is_consistent());
    let mut batch = WriteBatch::new("a node");
    batch.upsert_node(Node::pose(
        NodeId(50),
        NodeId(2),
        "pose-9",
        [0.0, 3.0, 1.5],
        0.0,
    ));
    assert_eq!(store.apply(&batch).expect("write").revision, 3);
    assert_eq!(store.nodes_revision().expect("stamp"), 3);
}

#[test]
fn step_4_is_idempotent() {
    let dir = tempfile::tempdir().expect("tempdir");
    {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
    }
    let raw = RawStore::open(dir.path()).expect("open");
    downgrade_to_v3(&raw);
    spade_migrations::migrate_to(&raw, 4).expect("first run");
    let once = dump(&raw);
    raw.set_schema_version(3).expect("rewind");
    spade_migrations::migrate_to(&raw, 4).expect("second run");
    assert_eq!(dump(&raw), once);
}

#[test]
fn a_version_4_store_gets_its_caches_moved_at_open() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (snapshot, derived) = {
        let store = spade_migrations::open(dir.path()).expect("create");
        // Enough nodes that the ingest's change record is a large one.
        let mut batch = scene();
        for index in 0..100u64 {
            let name = format!("extra-{index}");
            batch.upsert_node(Node::target(NodeId(10_000 + index), &name, "car", [0.0; 3]));
        }
        store.apply(&batch).expect("ingest");
        let mut small = WriteBatch::new("one edge");
        small.delete_edge(EdgeId(102));
        assert_eq!(store.apply(&small).expect("small").revision, 2);
        let snapshot = store
            .snapshot(Scope::Global, TaskMode::PathFinding)
            .expect("snapshot")
            .as_bytes()
            .to_vec();
        store.put_derived("ids", 1, &vec![7u64]).expect("put");
        (snapshot, vec![7u64])
    };
    {
        let raw = RawStore::open(dir.path()).expect("raw open");
        downgrade_to_v4(&raw);
        assert!(raw.tree_names().contains(&tree::SNAPSHOTS.to_owned()));
        assert!(raw.cache_tree(tree::SNAPSHOTS).expect("cache").is_empty());
    }
    let error = Store::open(dir.path()).err().expect("outdated");
    assert!(
        matches!(error, Error::SchemaOutdated { found: 4, .. }),
        "{error}"
    );
    // Step 5 moves the caches as they are; step 6 then empties them (they carry no lineage).
    {
        let raw = RawStore::open(dir.path()).expect("raw open");
        let before = records_cache(&raw);
        assert_eq!(spade_migrations::migrate_to(&raw, 5).expect("to 5"), [5]);
        assert_eq!(cache_dump(&raw), before);
        assert_eq!(
            before.first().map(|(_, value)| value.as_slice()),
            Some(snapshot.as_slice()),
            "the snapshot, moved unchanged"
        );
    }

    let store = spade_migrations::open(dir.path()).expect("migrate at open");
    // The ingest's record is over keys::LARGE_CHANGE_BYTES: it moved, and reads back.
    let large = store.raw().tree(tree::LARGE_CHANGES).expect("tree");
    assert!(large.get(&1u64.to_be_bytes()).expect("get").is_some());
    assert!(
        store
            .raw()
            .tree(tree::CHANGES)
            .expect("tree")
            .get(&1u64.to_be_bytes())
            .expect("get")
            .is_none()
    );
    assert_eq!(store.change(1).expect("read").expect("record").revision, 1);
    let changes = store.raw().tree(tree::CHANGES).expect("tree");
    assert!(
        changes.get(&2u64.to_be_bytes()).expect("get").is_some(),
        "small stays"
    );
    assert_eq!(store.change(2).expect("read").expect("record").revision, 2);
    let names = store.raw().tree_names();
    assert!(!names.contains(&tree::SNAPSHOTS.to_owned()), "{names:?}");
    assert!(!names.contains(&tree::DERIVED.to_owned()), "{names:?}");
    // The moved snapshot is rebuilt, the same; the derived value is gone with the cache.
    let read = store
        .snapshot(Scope::Global, TaskMode::PathFinding)
        .expect("snapshot");
    assert!(read.was_rebuilt());
    assert_eq!(read.as_bytes(), snapshot.as_slice());
    assert_eq!(store.get_derived::<Vec<u64>>("ids").expect("get"), None);
    store.put_derived("ids", 1, &derived).expect("put");
    assert_eq!(
        store.get_derived::<Vec<u64>>("ids").expect("get"),
        Some((1, derived))
    );
    assert!(store.check_consistency().expect("check").is_consistent());
}

#[test]
fn step_5_is_idempotent() {
    let dir = tempfile::tempdir().expect("tempdir");
    {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
        store
            .snapshot(Scope::Global, TaskMode::PathFinding)
            .expect("snapshot");
    }
    let raw = RawStore::open(dir.path()).expect("open");
    downgrade_to_v4(&raw);
    spade_migrations::migrate_to(&raw, 5).expect("first run");
    let once = (dump(&raw), cache_dump(&raw));
    raw.set_schema_version(4).expect("rewind");
    spade_migrations::migrate_to(&raw, 5).expect("second run");
    assert_eq!((dump(&raw), cache_dump(&raw)), once);
    assert_eq!(once.1.len(), 1, "the one snapshot, in the cache");
}

/// The entries of the record trees version 4 kept its caches in.
fn records_cache(raw: &RawStore) -> Vec<(Vec<u8>, Vec<u8>)> {
    [tree::SNAPSHOTS, tree::DERIVED]
        .into_iter()
        .flat_map(|name| raw.tree(name).expect("record tree").iter())
        .collect::<Result<_, _>>()
        .expect("entries")
}

fn cache_dump(raw: &RawStore) -> Vec<(Vec<u8>, Vec<u8>)> {
    [tree::SNAPSHOTS, tree::DERIVED]
        .into_iter()
        .flat_map(|name| raw.cache_tree(name).expect("cache tree").iter())
        .collect::<Result<_, _>>()
        .expect("cache entries")
}

#[test]
fn a_version_5_store_gets_a_store_id_and_its_lineage_at_open() {
    let dir = tempfile::tempdir().expect("tempdir");
    let expected = {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
        let mut batch = WriteBatch::new("edges only");
        batch.delete_edge(EdgeId(102));
        store.apply(&batch).expect("write");
        store
            .snapshot(Scope::Global, TaskMode::PathFinding)
            .expect("snapshot");
        store.put_derived("ids", 2, &vec![1u64]).expect("put");
        store.flush().expect("flush");
        projections(&store)
    };
    {
        let raw = RawStore::open(dir.path()).expect("raw open");
        downgrade_to_v5(&raw);
        assert!(!cache_dump(&raw).is_empty(), "version 5's cache, unstamped");
    }
    let error = Store::open(dir.path()).err().expect("outdated");
    assert!(
        matches!(error, Error::SchemaOutdated { found: 5, .. }),
        "{error}"
    );

    let store = spade_migrations::open(dir.path()).expect("migrate at open");
    let store_id = store.store_id();
    // The history starts at the revision the store had: no digest of an earlier one.
    let lineage = store.lineage().expect("the lineage");
    assert_eq!(lineage.store_id, store_id);
    assert_eq!(lineage.revision, 2);
    assert_eq!(lineage.digest, Digest::genesis(store_id, 2));
    assert_eq!(store.digest_at(1).expect("read"), None);
    // Version 5's cache values carry no lineage: gone, rebuilt on their first read.
    assert!(
        store
            .snapshot(Scope::Global, TaskMode::PathFinding)
            .expect("snapshot")
            .was_rebuilt()
    );
    assert_eq!(store.get_derived::<Vec<u64>>("ids").expect("get"), None);
    assert_eq!(projections(&store), expected);
    assert!(store.check_consistency().expect("check").is_consistent());

    // Writes extend the history from there, each its change record hashed in.
    let mut batch = WriteBatch::new("after-migration");
    batch.delete_edge(EdgeId(100));
    assert_eq!(store.apply(&batch).expect("write").revision, 3);
    let record = store
        .raw()
        .tree(tree::CHANGES)
        .expect("tree")
        .get(&spade_storage::keys::id(3))
        .expect("get")
        .expect("record 3");
    let lineage = store.lineage().expect("the lineage");
    assert_eq!(lineage.revision, 3);
    assert_eq!(
        lineage.digest,
        Digest::genesis(store_id, 2).next(3, &record)
    );
    drop(store);

    // The id and the history are the store's, across opens.
    let store = spade_migrations::open(dir.path()).expect("reopen");
    assert_eq!(store.store_id(), store_id);
    assert_eq!(store.lineage().expect("the lineage"), lineage);
}

#[test]
fn step_6_is_idempotent() {
    let dir = tempfile::tempdir().expect("tempdir");
    {
        let store = spade_migrations::open(dir.path()).expect("create");
        store.apply(&scene()).expect("ingest");
        store
            .snapshot(Scope::Global, TaskMode::PathFinding)
            .expect("snapshot");
    }
    let raw = RawStore::open(dir.path()).expect("open");
    downgrade_to_v5(&raw);
    spade_migrations::migrate_to(&raw, 6).expect("first run");
    let once = (dump(&raw), cache_dump(&raw));
    assert!(once.1.is_empty(), "the unstamped cache is emptied");
    // As if the process died after the step but before it recorded its version.
    raw.set_schema_version(5).expect("rewind");
    spade_migrations::migrate_to(&raw, 6).expect("second run");
    assert_eq!((dump(&raw), cache_dump(&raw)), once);
}
