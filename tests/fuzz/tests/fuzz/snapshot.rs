//! The store's decoders of what it reads back from disk: layer snapshots
//! (`LayerSnapshot::from_bytes`, rkyv checked access plus the CSR shape check) and the records
//! (`codec::decode` of nodes, edges and change records), fed valid encodings with bit flips,
//! truncations, overwrites and splices, and snapshots whose arrays do not form a CSR.
//!
//! Each case asserts: a refusal is `Error::Corrupt`; a snapshot that is accepted can be walked
//! arc by arc with plain indexing (what a planner does) and deserialised.

use proptest::prelude::*;
use spade_fuzz::{Corruption, DEFAULT_CASES, cases, corrupted, corruption, run, text};
use spade_model::{CsrGraph, Edge, Node, TaskMode};
use spade_storage::codec::{decode, encode};
use spade_storage::{ChangeRecord, EdgeChange, Error, LayerSnapshot, NodeChange};

use crate::batch::{edge_id, node, node_id, relation};

fn edge() -> BoxedStrategy<Edge> {
    (edge_id(), node_id(), node_id(), relation())
        .prop_map(|(id, src, dst, relation)| Edge::new(id, src, dst, relation))
        .boxed()
}

fn mode() -> impl Strategy<Value = TaskMode> {
    prop_oneof![
        Just(TaskMode::PathFinding),
        Just(TaskMode::AnomalyDetection),
        Just(TaskMode::SceneUnderstanding)
    ]
}

/// A graph as the store builds it, or arrays of any lengths (which the shape check refuses).
fn graph() -> BoxedStrategy<CsrGraph> {
    let built = (
        any::<u64>(),
        mode(),
        proptest::collection::vec(edge(), 0..12),
    )
        .prop_map(|(revision, mode, edges)| CsrGraph::from_edges(revision, mode, &edges));
    let raw = (
        any::<u64>(),
        any::<u8>(),
        proptest::collection::vec(any::<u64>(), 0..5),
        proptest::collection::vec(0u32..8, 0..7),
        proptest::collection::vec(0u32..8, 0..6),
        proptest::collection::vec(any::<f64>(), 0..6),
        proptest::collection::vec(any::<u8>(), 0..6),
        proptest::collection::vec(any::<u8>(), 0..6),
        proptest::collection::vec(any::<u64>(), 0..6),
    )
        .prop_map(
            |(
                revision,
                mode_code,
                node_ids,
                offsets,
                targets,
                weights,
                status,
                relations,
                edge_ids,
            )| {
                CsrGraph {
                    revision,
                    mode_code,
                    node_ids,
                    offsets,
                    targets,
                    weights,
                    status,
                    relations,
                    edge_ids,
                }
            },
        );
    prop_oneof![4 => built, 1 => raw].boxed()
}

fn change_record() -> BoxedStrategy<ChangeRecord> {
    let node_change = (
        node_id(),
        proptest::option::of(node()),
        proptest::option::of(node()),
    )
        .prop_map(|(node_id, before, after)| NodeChange {
            node_id,
            before,
            after,
        });
    let edge_change = (
        edge_id(),
        proptest::option::of(edge()),
        proptest::option::of(edge()),
    )
        .prop_map(|(edge_id, before, after)| EdgeChange {
            edge_id,
            before,
            after,
        });
    (
        any::<u64>(),
        text(),
        proptest::option::of(text()),
        any::<u64>(),
        proptest::collection::vec(node_change, 0..3),
        proptest::collection::vec(edge_change, 0..3),
    )
        .prop_map(
            |(revision, session, reason, wall_time_ms, nodes, edges)| ChangeRecord {
                revision,
                session,
                reason,
                wall_time_ms,
                nodes,
                edges,
            },
        )
        .boxed()
}

/// What is stored and read back.
#[derive(Debug, Clone)]
enum Stored {
    Snapshot(CsrGraph),
    Node(Node),
    Edge(Edge),
    Change(ChangeRecord),
}

fn stored() -> BoxedStrategy<Stored> {
    prop_oneof![
        4 => graph().prop_map(Stored::Snapshot),
        2 => node().prop_map(Stored::Node),
        2 => edge().prop_map(Stored::Edge),
        2 => change_record().prop_map(Stored::Change),
    ]
    .boxed()
}

fn is_corrupt<T>(result: &Result<T, Error>) -> Result<(), TestCaseError> {
    if let Err(error) = result {
        prop_assert!(matches!(error, Error::Corrupt { .. }), "{error:?}");
    }
    Ok(())
}

/// Every arc of every node, by plain indexing: panics if the shape check let a bad one by.
fn walk(snapshot: &LayerSnapshot) -> Result<(), TestCaseError> {
    let graph = snapshot.graph().map_err(|error| {
        TestCaseError::fail(format!("accepted, then refused on a second read: {error}"))
    })?;
    let nodes = graph.node_ids.len();
    for index in 0..nodes {
        let start = graph.offsets[index].to_native() as usize;
        let end = graph.offsets[index + 1].to_native() as usize;
        for arc in start..end {
            let head = graph.targets[arc].to_native() as usize;
            prop_assert!(head < nodes);
            let _ = graph.node_ids[head].to_native();
            let _ = graph.weights[arc].to_native();
            let _ = (graph.status[arc], graph.relations[arc]);
            let _ = graph.edge_ids[arc].to_native();
        }
    }
    let owned = rkyv::deserialize::<CsrGraph, rkyv::rancor::Error>(graph);
    prop_assert!(owned.is_ok(), "{owned:?}");
    Ok(())
}

fn read_back(value: &Stored, corruption: &Corruption) -> Result<(), TestCaseError> {
    let bytes = |encoded: Result<rkyv::util::AlignedVec, Error>| {
        encoded
            .map(|bytes| corrupted(&bytes, corruption))
            .map_err(|error| TestCaseError::fail(format!("encode: {error}")))
    };
    let what = || "fuzzed value".to_owned();
    match value {
        Stored::Snapshot(graph) => {
            let result = LayerSnapshot::from_bytes(&bytes(encode(graph))?);
            is_corrupt(&result)?;
            match result {
                Ok(snapshot) => walk(&snapshot)?,
                Err(_) => prop_assert!(
                    graph.shape_problem().is_some() || !matches!(corruption, Corruption::None),
                    "a valid snapshot is refused"
                ),
            }
        }
        Stored::Node(node) => is_corrupt(&decode::<Node>(&bytes(encode(node))?, &what))?,
        Stored::Edge(edge) => is_corrupt(&decode::<Edge>(&bytes(encode(edge))?, &what))?,
        Stored::Change(record) => {
            is_corrupt(&decode::<ChangeRecord>(&bytes(encode(record))?, &what))?;
        }
    }
    Ok(())
}

#[test]
fn snapshot_and_record_decoders_refuse_damage_as_corrupt() {
    run(
        "snapshot",
        cases(DEFAULT_CASES),
        (stored(), corruption()),
        |(value, corruption)| read_back(&value, &corruption),
    );
}
