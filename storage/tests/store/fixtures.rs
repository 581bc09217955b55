//! A hand-built scene and helpers.

use spade_model::{
    Edge, EdgeId, InspectionStatus, LayerFields, Node, NodeId, Relation, SymbolicKind,
};
use spade_storage::{Store, WriteBatch};
use tempfile::TempDir;

pub fn open_temp() -> (TempDir, Store) {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = spade_migrations::open(dir.path()).expect("open new store");
    (dir, store)
}

pub fn target_with_transition(id: u64, name: &str, class: &str, x: f64, level: u64) -> Node {
    Node::with_fields(
        NodeId(id),
        None,
        name,
        class,
        [x, 0.0, 0.0],
        LayerFields::Target {
            inspection: InspectionStatus::Pending,
            transition_level: Some(NodeId(level)),
        },
    )
}

/// Two targets with one level each, two poses per level, one feature:
///
/// ```text
/// 1 building-1 ── 2 level-0 ── 3 pose-0, 4 pose-1 ── 5 window-0 (of 3)
/// 6 car-1      ── 7 level-0 ── 8 pose-0, 9 pose-1
/// ```
/// Edges: 1 T-T traversable, 2 T-T observational, 3 pose 3-4 traversable, 4 pose 3-4 symbolic,
/// 5 crossing 4-8 traversable, 6 pose 3 -> feature 5 observational, 7 pose 8-9 traversable,
/// 8 target 1 -> level 2 symbolic parent-child.
pub fn small_city() -> WriteBatch {
    let mut batch = WriteBatch::new("fixture");
    batch
        .upsert_node(target_with_transition(1, "building-1", "building", 0.0, 2))
        .upsert_node(Node::level(
            NodeId(2),
            NodeId(1),
            "level-0",
            0,
            [0.0, 0.0, 0.0],
        ))
        .upsert_node(Node::pose(
            NodeId(3),
            NodeId(2),
            "pose-0",
            [-5.0, 0.0, 1.5],
            0.0,
        ))
        .upsert_node(Node::pose(
            NodeId(4),
            NodeId(2),
            "pose-1",
            [5.0, 0.0, 1.5],
            3.1,
        ))
        .upsert_node(Node::feature(
            NodeId(5),
            NodeId(3),
            "window-0",
            "window",
            [-1.0, 0.0, 2.0],
        ))
        .upsert_node(target_with_transition(6, "car-1", "car", 40.0, 7))
        .upsert_node(Node::level(
            NodeId(7),
            NodeId(6),
            "level-0",
            0,
            [40.0, 0.0, 0.0],
        ))
        .upsert_node(Node::pose(
            NodeId(8),
            NodeId(7),
            "pose-0",
            [35.0, 0.0, 1.5],
            0.0,
        ))
        .upsert_node(Node::pose(
            NodeId(9),
            NodeId(7),
            "pose-1",
            [45.0, 0.0, 1.5],
            3.1,
        ))
        .upsert_edge(Edge::new(
            EdgeId(1),
            NodeId(1),
            NodeId(6),
            Relation::traversable(40.0),
        ))
        .upsert_edge(Edge::new(
            EdgeId(2),
            NodeId(1),
            NodeId(6),
            Relation::Observational {
                confidence: 0.9,
                distance: 40.0,
            },
        ))
        .upsert_edge(Edge::new(
            EdgeId(3),
            NodeId(3),
            NodeId(4),
            Relation::traversable(10.0),
        ))
        .upsert_edge(Edge::new(
            EdgeId(4),
            NodeId(3),
            NodeId(4),
            Relation::Symbolic {
                kind: SymbolicKind::Adjacent,
            },
        ))
        .upsert_edge(Edge::new(
            EdgeId(5),
            NodeId(4),
            NodeId(8),
            Relation::traversable(30.0),
        ))
        .upsert_edge(Edge::new(
            EdgeId(6),
            NodeId(3),
            NodeId(5),
            Relation::Observational {
                confidence: 0.8,
                distance: 4.0,
            },
        ))
        .upsert_edge(Edge::new(
            EdgeId(7),
            NodeId(8),
            NodeId(9),
            Relation::traversable(10.0),
        ))
        .upsert_edge(Edge::new(
            EdgeId(8),
            NodeId(1),
            NodeId(2),
            Relation::Symbolic {
                kind: SymbolicKind::ParentChild,
            },
        ));
    batch
}

/// Every tree of the store, key by key: what "nothing changed" is checked against.
pub fn dump(store: &Store) -> spade_storage::raw::Dump {
    store.raw().dump().expect("dump")
}
