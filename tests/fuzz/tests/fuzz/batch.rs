//! The batch validator (`Store::apply`): batches of upserts and deletions over a small stored
//! scene, with ids drawn from a pool so that they collide with stored ones, with each other, or
//! dangle; wrong layers and parents, self-loops, duplicate edges and names, non-finite, huge and
//! negative values, empty and over-long texts.
//!
//! Each case asserts: a refusal is a validation error (never an engine, transaction or
//! corruption error) and changes nothing; a commit is undone by the inverse of its change
//! record, which the validator must accept (the state before was valid), so every case starts
//! from the same scene and a failure replays on its own.

use proptest::prelude::*;
use spade_fuzz::{DEFAULT_CASES, cases, coordinate, run, text};
use spade_model::{
    AttrValue, Edge, EdgeId, InspectionStatus, LayerFields, Node, NodeId, Relation, SymbolicKind,
    TraversalStatus,
};
use spade_storage::{Error, Op, Store, WriteBatch};

/// Node ids of the stored scene are 1..=9; 10..=14 are free; 0 is reserved.
pub(crate) fn node_id() -> impl Strategy<Value = NodeId> {
    prop_oneof![
        12 => 0u64..=14,
        1 => Just(u64::MAX),
    ]
    .prop_map(NodeId)
}

/// Edge ids of the stored scene are 1..=8; 9..=12 are free.
pub(crate) fn edge_id() -> impl Strategy<Value = EdgeId> {
    prop_oneof![12 => 0u64..=12, 1 => Just(u64::MAX)].prop_map(EdgeId)
}

fn name() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop_oneof![Just("level-0"), Just("pose-0"), Just("pose-1"), Just("car-1"), Just("n")]
            .prop_map(str::to_owned),
        2 => text(),
    ]
}

fn layer_fields() -> BoxedStrategy<LayerFields> {
    prop_oneof![
        (
            prop_oneof![
                Just(InspectionStatus::Pending),
                Just(InspectionStatus::InProgress),
                Just(InspectionStatus::Inspected)
            ],
            proptest::option::of(node_id()),
        )
            .prop_map(|(inspection, transition_level)| LayerFields::Target {
                inspection,
                transition_level
            }),
        any::<i32>().prop_map(|index| LayerFields::Level { index }),
        coordinate().prop_map(|yaw_rad| LayerFields::Pose { yaw_rad }),
        Just(LayerFields::Feature),
    ]
    .boxed()
}

fn attr_value() -> BoxedStrategy<AttrValue> {
    prop_oneof![
        any::<bool>().prop_map(AttrValue::Bool),
        any::<i64>().prop_map(AttrValue::Int),
        coordinate().prop_map(AttrValue::Float),
        text().prop_map(AttrValue::Text),
        proptest::collection::vec(coordinate(), 0..4).prop_map(AttrValue::Vector),
    ]
    .boxed()
}

pub(crate) fn node() -> BoxedStrategy<Node> {
    (
        node_id(),
        proptest::option::of(node_id()),
        name(),
        name(),
        [coordinate(), coordinate(), coordinate()],
        layer_fields(),
        proptest::collection::btree_map(text(), attr_value(), 0..3),
    )
        .prop_map(
            |(id, parent, name, class, position, fields, attributes)| Node {
                id,
                parent,
                name,
                class,
                position,
                fields,
                attributes,
            },
        )
        .boxed()
}

pub(crate) fn relation() -> BoxedStrategy<Relation> {
    let status = prop_oneof![
        Just(TraversalStatus::Traversable),
        Just(TraversalStatus::Blocked),
        Just(TraversalStatus::Unknown)
    ];
    let kind = prop_oneof![
        Just(SymbolicKind::ParentChild),
        Just(SymbolicKind::PartOf),
        Just(SymbolicKind::SameClass),
        Just(SymbolicKind::Adjacent),
        text().prop_map(SymbolicKind::Custom),
    ];
    prop_oneof![
        kind.prop_map(|kind| Relation::Symbolic { kind }),
        (coordinate(), status).prop_map(|(cost, status)| Relation::Traversable { cost, status }),
        (
            prop_oneof![3 => 0.0..=1.0f64, 1 => coordinate()],
            coordinate()
        )
            .prop_map(|(confidence, distance)| Relation::Observational {
                confidence,
                distance
            }),
    ]
    .boxed()
}

fn op() -> BoxedStrategy<Op> {
    prop_oneof![
        4 => node().prop_map(Op::UpsertNode),
        4 => (edge_id(), node_id(), node_id(), relation())
            .prop_map(|(id, src, dst, relation)| Op::UpsertEdge(Edge::new(id, src, dst, relation))),
        1 => (node_id(), any::<bool>())
            .prop_map(|(node_id, cascade)| Op::DeleteNode { node_id, cascade }),
        1 => edge_id().prop_map(|edge_id| Op::DeleteEdge { edge_id }),
    ]
    .boxed()
}

fn batch() -> BoxedStrategy<WriteBatch> {
    (
        prop_oneof![4 => Just("fuzz".to_owned()), 1 => text()],
        proptest::option::of(text()),
        proptest::collection::vec(op(), 1..10),
    )
        .prop_map(|(session, reason, ops)| {
            let mut batch = WriteBatch::new(&session);
            if let Some(reason) = reason {
                batch = batch.with_reason(&reason);
            }
            for op in ops {
                batch.push(op);
            }
            batch
        })
        .boxed()
}

fn target(id: u64, name: &str, x: f64, level: u64) -> Node {
    Node::with_fields(
        NodeId(id),
        None,
        name,
        "building",
        [x, 0.0, 0.0],
        LayerFields::Target {
            inspection: InspectionStatus::Pending,
            transition_level: Some(NodeId(level)),
        },
    )
}

/// Two targets, a level each, two poses per level, a feature, eight edges of every relation.
pub(crate) fn scene() -> WriteBatch {
    let mut batch = WriteBatch::new("scene");
    batch
        .upsert_node(target(1, "building-1", 0.0, 2))
        .upsert_node(Node::level(NodeId(2), NodeId(1), "level-0", 0, [0.0; 3]))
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
        .upsert_node(target(6, "car-1", 40.0, 7))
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
            0.0,
        ));
    let edges = [
        (1, 1, 6, Relation::traversable(40.0)),
        (
            2,
            1,
            6,
            Relation::Observational {
                confidence: 0.5,
                distance: 40.0,
            },
        ),
        (3, 3, 4, Relation::traversable(10.0)),
        (
            4,
            3,
            4,
            Relation::Symbolic {
                kind: SymbolicKind::Adjacent,
            },
        ),
        (5, 4, 8, Relation::traversable(30.0)),
        (
            6,
            3,
            5,
            Relation::Observational {
                confidence: 0.9,
                distance: 4.0,
            },
        ),
        (7, 8, 9, Relation::traversable(10.0)),
        (
            8,
            1,
            2,
            Relation::Symbolic {
                kind: SymbolicKind::ParentChild,
            },
        ),
    ];
    for (id, src, dst, relation) in edges {
        batch.upsert_edge(Edge::new(EdgeId(id), NodeId(src), NodeId(dst), relation));
    }
    batch
}

/// Whether `error` is one the validator may answer a batch with: about the batch, not the store.
/// Exhaustive, so that a new variant is placed deliberately.
fn is_refusal(error: &Error) -> bool {
    match error {
        Error::ReservedId { .. }
        | Error::NonFinite { .. }
        | Error::Negative { .. }
        | Error::ConfidenceOutOfRange { .. }
        | Error::EmptyName { .. }
        | Error::TooLong { .. }
        | Error::MissingParent { .. }
        | Error::UnexpectedParent { .. }
        | Error::ParentWrongLayer { .. }
        | Error::ParentChanged { .. }
        | Error::LayerChanged { .. }
        | Error::DuplicateSiblingName { .. }
        | Error::InvalidTransitionLevel { .. }
        | Error::TransitionLevelDeleted { .. }
        | Error::DanglingEndpoint { .. }
        | Error::SelfLoop { .. }
        | Error::RelationNotAllowed { .. }
        | Error::NodeHasChildren { .. }
        | Error::NodeHasEdges { .. }
        | Error::NodeNotFound { .. }
        | Error::EdgeNotFound { .. }
        | Error::NotTraversable { .. } => true,
        Error::Engine(_)
        | Error::Locked { .. }
        | Error::Transaction { .. }
        | Error::Corrupt { .. }
        | Error::Encode { .. }
        | Error::SchemaTooNew { .. }
        | Error::SchemaOutdated { .. }
        | Error::FormatMismatch { .. }
        | Error::DiskFull { .. } => false,
    }
}

/// The batch that undoes `revision`: every changed node and edge put back as it was.
fn inverse(store: &Store, revision: u64) -> Result<WriteBatch, TestCaseError> {
    let record = store
        .change(revision)
        .map_err(|error| TestCaseError::fail(format!("change record: {error}")))?
        .ok_or_else(|| TestCaseError::fail("no change record"))?;
    let mut batch = WriteBatch::new("undo");
    for change in record.nodes {
        match change.before {
            Some(node) => batch.upsert_node(node),
            None => batch.delete_node(change.node_id),
        };
    }
    for change in record.edges {
        match change.before {
            Some(edge) => batch.upsert_edge(edge),
            None => batch.delete_edge(change.edge_id),
        };
    }
    Ok(batch)
}

/// How often each outcome came up, so that a run shows it reached past the first checks.
type Outcomes = std::sync::Mutex<std::collections::BTreeMap<String, u64>>;

fn count(outcomes: &Outcomes, outcome: &str) {
    let mut outcomes = outcomes
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    *outcomes.entry(outcome.to_owned()).or_default() += 1;
}

/// The variant's name, from its Debug text.
fn variant(error: &Error) -> String {
    let text = format!("{error:?}");
    text.split([' ', '(', '{'])
        .next()
        .unwrap_or_default()
        .to_owned()
}

fn apply(store: &Store, batch: &WriteBatch, outcomes: &Outcomes) -> Result<(), TestCaseError> {
    let before = store.revision().map_err(fail)?;
    let stored = contents(store)?;
    match store.apply_unflushed(batch) {
        Err(error) => {
            count(outcomes, &variant(&error));
            prop_assert!(is_refusal(&error), "not a refusal: {error:?}");
            prop_assert_eq!(store.revision().map_err(fail)?, before);
            prop_assert!(contents(store)? == stored, "a refused batch wrote");
        }
        Ok(commit) if commit.revision == before => count(outcomes, "unchanged"),
        Ok(commit) => {
            count(outcomes, "committed");
            let undo = inverse(store, commit.revision)?;
            if let Err(error) = store.apply_unflushed(&undo) {
                return Err(TestCaseError::fail(format!(
                    "the inverse of a committed batch is refused: {error:?}\nundo: {undo:#?}"
                )));
            }
            prop_assert!(contents(store)? == stored, "undo left a difference");
        }
    }
    Ok(())
}

/// Every node and edge, in id order.
fn contents(store: &Store) -> Result<(Vec<Node>, Vec<Edge>), TestCaseError> {
    let nodes = store.nodes().collect::<Result<Vec<_>, _>>().map_err(fail)?;
    let edges = store.edges().collect::<Result<Vec<_>, _>>().map_err(fail)?;
    Ok((nodes, edges))
}

fn fail(error: Error) -> TestCaseError {
    TestCaseError::fail(format!("store: {error:?}"))
}

#[test]
fn batch_validator_refuses_with_a_typed_error_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = spade_migrations::open(dir.path()).expect("open store");
    store.apply(&scene()).expect("scene");
    let initial = store.counts().expect("counts");
    let outcomes = Outcomes::default();
    run("batch", cases(DEFAULT_CASES), batch(), |batch| {
        apply(&store, &batch, &outcomes)
    });
    let outcomes = outcomes
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    println!("fuzz batch outcomes: {outcomes:?}");
    assert_eq!(store.counts().expect("counts"), initial);
    let report = store.check_consistency().expect("check");
    assert!(report.is_consistent(), "{report:?}");
}
