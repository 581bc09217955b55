//! Stores written by earlier code, checked in as fixtures: each opens with today's code, its
//! records equal to the same history written today, its indexes, lineage and scrub clean.
//!
//! `tests/fixtures/schema-6/` was written by [`write_history`] at schema version 6 (commit
//! "migrations: a schema-6 store written by the code of that schema, as a fixture"), by
//! `cargo test -p spade-migrations --test fixture -- --ignored write_the_schema_6_fixture` on
//! that commit. It must never be written again by later code: it stands for the stores our
//! users have.

use std::path::{Path, PathBuf};

use spade_model::{
    AttrValue, Edge, EdgeId, InspectionStatus, LayerFields, Node, NodeId, Relation, SymbolicKind,
    TraversalStatus,
};
use spade_storage::{ChangeRecord, Store, WriteBatch};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The history of the fixtures: two targets with levels, poses and features, edges of every
/// relation; then a status write, a batch that deletes and updates, and one with every kind of
/// attribute.
fn write_history(store: &Store) {
    let mut first = WriteBatch::new("survey 1").with_reason("first survey");
    for (t, x) in [(1u64, 0.0), (20, 40.0)] {
        let mut target = Node::target(NodeId(t), &format!("target-{t}"), "building", [x, 0.0, 0.0]);
        target.fields = LayerFields::Target {
            inspection: InspectionStatus::InProgress,
            transition_level: Some(NodeId(t + 1)),
        };
        first
            .upsert_node(target)
            .upsert_node(Node::level(
                NodeId(t + 1),
                NodeId(t),
                "level-0",
                0,
                [x, 0.0, 0.0],
            ))
            .upsert_node(Node::level(
                NodeId(t + 2),
                NodeId(t),
                "level-1",
                1,
                [x, 0.0, 3.0],
            ));
        for p in 0..3u64 {
            let level = NodeId(t + 1 + p / 2);
            let pose = Node::pose(
                NodeId(t + 3 + p),
                level,
                &format!("pose-{p}"),
                [x + p as f64, 0.0, 1.5],
                0.5,
            );
            first.upsert_node(pose);
        }
        first
            .upsert_node(Node::feature(
                NodeId(t + 6),
                NodeId(t + 3),
                "window-0",
                "window",
                [x, 1.0, 1.5],
            ))
            .upsert_node(Node::feature(
                NodeId(t + 7),
                NodeId(t + 4),
                "crack-0",
                "crack",
                [x + 1.0, 1.0, 1.5],
            ))
            .upsert_edge(Edge::new(
                EdgeId(t),
                NodeId(t + 3),
                NodeId(t + 4),
                Relation::traversable(1.0),
            ))
            .upsert_edge(Edge::new(
                EdgeId(t + 1),
                NodeId(t + 4),
                NodeId(t + 5),
                Relation::traversable(3.2),
            ))
            .upsert_edge(Edge::new(
                EdgeId(t + 2),
                NodeId(t + 1),
                NodeId(t + 2),
                Relation::traversable(3.0),
            ))
            .upsert_edge(Edge::new(
                EdgeId(t + 3),
                NodeId(t + 3),
                NodeId(t + 6),
                Relation::Observational {
                    confidence: 0.9,
                    distance: 1.0,
                },
            ))
            .upsert_edge(Edge::new(
                EdgeId(t + 4),
                NodeId(t + 4),
                NodeId(t + 7),
                Relation::Observational {
                    confidence: 0.6,
                    distance: 1.0,
                },
            ))
            .upsert_edge(Edge::new(
                EdgeId(t + 5),
                NodeId(t + 1),
                NodeId(t),
                Relation::Symbolic {
                    kind: SymbolicKind::ParentChild,
                },
            ))
            .upsert_edge(Edge::new(
                EdgeId(t + 6),
                NodeId(t + 6),
                NodeId(t + 7),
                Relation::Symbolic {
                    kind: SymbolicKind::Custom(String::from("same wall")),
                },
            ));
    }
    first
        .upsert_edge(Edge::new(
            EdgeId(100),
            NodeId(1),
            NodeId(20),
            Relation::traversable(40.0),
        ))
        .upsert_edge(Edge::new(
            EdgeId(101),
            NodeId(4),
            NodeId(23),
            Relation::traversable(39.0),
        ))
        .upsert_edge(Edge::new(
            EdgeId(102),
            NodeId(1),
            NodeId(20),
            Relation::Observational {
                confidence: 0.5,
                distance: 40.0,
            },
        ));
    store.apply(&first).expect("first batch");
    store
        .set_edge_status(EdgeId(101), TraversalStatus::Blocked, "a parked van")
        .expect("status write");
    let mut second = WriteBatch::new("survey 2");
    second
        .delete_edge(EdgeId(26))
        .delete_node(NodeId(27))
        .delete_edge(EdgeId(24))
        .upsert_node(Node::feature(
            NodeId(8),
            NodeId(5),
            "door-0",
            "door",
            [1.0, 2.0, 1.5],
        ))
        .upsert_edge(Edge::new(
            EdgeId(9),
            NodeId(5),
            NodeId(8),
            Relation::Observational {
                confidence: 0.8,
                distance: 2.0,
            },
        ));
    store.apply(&second).expect("second batch");
    let mut third = WriteBatch::new("survey 2").with_reason("attributes");
    let attributed = Node::feature(NodeId(7), NodeId(4), "crack-0", "crack", [1.0, 1.0, 1.5])
        .with_attribute("severity", AttrValue::Int(3))
        .with_attribute("width_m", AttrValue::Float(0.002))
        .with_attribute("confirmed", AttrValue::Bool(true))
        .with_attribute("note", AttrValue::Text(String::from("left of the door")))
        .with_attribute("bbox", AttrValue::Vector(vec![0.1, 0.2, 0.3]));
    third.upsert_node(attributed);
    store.apply(&third).expect("third batch");
    store
        .set_edge_status(EdgeId(101), TraversalStatus::Traversable, "the van left")
        .expect("status write");
}

/// A store's records and change records, the commit times left out.
fn state(store: &Store) -> (Vec<Node>, Vec<Edge>, Vec<ChangeRecord>) {
    let nodes = store.nodes().collect::<Result<_, _>>().expect("nodes");
    let edges = store.edges().collect::<Result<_, _>>().expect("edges");
    let revision = store.revision().expect("revision");
    let changes = (1..=revision)
        .map(|r| {
            let mut record = store
                .change(r)
                .expect("readable")
                .expect("every revision has one");
            record.wall_time_ms = 0;
            record
        })
        .collect();
    (nodes, edges, changes)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read dir") {
        let entry = entry.expect("entry");
        let target = to.join(entry.file_name());
        if entry.file_type().expect("type").is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).expect("copy");
        }
    }
}

#[test]
#[ignore = "writes the fixture; run once, by the code of the fixture's schema"]
fn write_the_schema_6_fixture() {
    let path = fixture("schema-6");
    let _ = std::fs::remove_dir_all(&path);
    let store = spade_migrations::open(&path).expect("a new store");
    assert_eq!(
        store.stats().expect("stats").schema_version,
        6,
        "only code of schema 6"
    );
    write_history(&store);
    store.close().expect("closed");
    // The cache is rebuilt from the records: the fixture keeps only the records.
    std::fs::remove_dir_all(path.join("cache")).expect("no cache in the fixture");
}

#[test]
fn the_schema_6_fixture_opens_as_the_same_history_written_today() {
    let dir = tempfile::tempdir().expect("tempdir");
    copy_dir(&fixture("schema-6"), dir.path());
    let migrated = spade_migrations::open(dir.path()).expect("the fixture opens");
    assert_eq!(
        migrated.stats().expect("stats").schema_version,
        spade_storage::SCHEMA_VERSION
    );
    let today_dir = tempfile::tempdir().expect("tempdir");
    let today = spade_migrations::open(today_dir.path()).expect("a new store");
    write_history(&today);
    assert_eq!(state(&migrated), state(&today));
    assert!(migrated.check_consistency().expect("check").is_consistent());
    let scrub = migrated
        .scrub(&spade_storage::ScrubPace::full())
        .expect("scrub runs");
    assert!(scrub.is_clean(), "{scrub:?}");
    let (nodes, edges, changes) = state(&migrated);
    assert_eq!((nodes.len(), edges.len(), changes.len()), (15, 16, 5));
}

#[test]
fn step_7_run_again_changes_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    copy_dir(&fixture("schema-6"), dir.path());
    let raw = spade_storage::RawStore::open(dir.path()).expect("raw open");
    spade_migrations::migrate_to(&raw, 7).expect("migrated");
    let once = raw.dump().expect("dump");
    // As after a crash before the version was recorded: the step runs again.
    raw.set_schema_version(6).expect("set version");
    assert_eq!(spade_migrations::migrate_to(&raw, 7).expect("again"), [7]);
    assert_eq!(raw.dump().expect("dump"), once);
}
