//! The migration steps' decoders of old values (`spade_migrations::frozen`): version-1 edges
//! and version-2 change records, encoded with the frozen types and then corrupted (bit flips,
//! truncations, overwrites, splices).
//!
//! Each case asserts: a value that decodes converts to today's model; one that does not is
//! refused with a reason (the steps wrap it in `Error::Corrupt`, which the migration tests
//! check); an undamaged value reads back as written.

use proptest::prelude::*;
use spade_fuzz::{Corruption, DEFAULT_CASES, cases, corrupted, corruption, run, text};
use spade_migrations::frozen::{v1, v2};
use spade_model::{Relation, SymbolicKind, TraversalStatus};

use crate::batch::{edge_id, node, node_id, relation};

fn v1_relation(relation: Relation) -> v1::Relation {
    match relation {
        Relation::Symbolic { kind } => v1::Relation::Symbolic {
            kind: match kind {
                SymbolicKind::ParentChild => v1::SymbolicKind::ParentChild,
                SymbolicKind::PartOf => v1::SymbolicKind::PartOf,
                SymbolicKind::SameClass => v1::SymbolicKind::SameClass,
                SymbolicKind::Adjacent => v1::SymbolicKind::Adjacent,
                SymbolicKind::Custom(name) => v1::SymbolicKind::Custom(name),
            },
        },
        Relation::Traversable { cost, status } => v1::Relation::Traversable {
            cost,
            status: match status {
                TraversalStatus::Traversable => v1::TraversalStatus::Traversable,
                TraversalStatus::Blocked => v1::TraversalStatus::Blocked,
                TraversalStatus::Unknown => v1::TraversalStatus::Unknown,
            },
        },
        Relation::Observational {
            confidence,
            distance,
        } => v1::Relation::Observational {
            confidence,
            distance,
        },
    }
}

fn v1_edge() -> BoxedStrategy<v1::Edge> {
    (edge_id(), node_id(), node_id(), relation())
        .prop_map(|(id, src, dst, relation)| v1::Edge {
            id: v1::EdgeId(id.0),
            src: v1::NodeId(src.0),
            dst: v1::NodeId(dst.0),
            relation: v1_relation(relation),
        })
        .boxed()
}

fn v2_change() -> BoxedStrategy<v2::ChangeRecord> {
    let node_change = (
        node_id(),
        proptest::option::of(node()),
        proptest::option::of(node()),
    )
        .prop_map(|(node_id, before, after)| spade_storage::NodeChange {
            node_id,
            before,
            after,
        });
    let edge_change = (
        edge_id(),
        proptest::option::of((node_id(), node_id(), relation())),
    )
        .prop_map(|(edge_id, after)| spade_storage::EdgeChange {
            edge_id,
            before: None,
            after: after
                .map(|(src, dst, relation)| spade_model::Edge::new(edge_id, src, dst, relation)),
        });
    (
        any::<u64>(),
        text(),
        any::<u64>(),
        proptest::collection::vec(node_change, 0..3),
        proptest::collection::vec(edge_change, 0..3),
    )
        .prop_map(|(revision, session, wall_time_ms, nodes, edges)| {
            v2::ChangeRecord::from_current(spade_storage::ChangeRecord {
                revision,
                session,
                reason: None,
                wall_time_ms,
                nodes,
                edges,
            })
        })
        .boxed()
}

#[derive(Debug, Clone)]
enum Old {
    Edge(v1::Edge),
    Change(v2::ChangeRecord),
}

fn old() -> BoxedStrategy<Old> {
    prop_oneof![
        v1_edge().prop_map(Old::Edge),
        v2_change().prop_map(Old::Change)
    ]
    .boxed()
}

fn read_old(value: &Old, corruption: &Corruption) -> Result<(), TestCaseError> {
    let undamaged = matches!(corruption, Corruption::None);
    match value {
        Old::Edge(edge) => {
            let bytes = rkyv::to_bytes::<rkyv::rancor::Error>(edge)
                .map_err(|error| TestCaseError::fail(error.to_string()))?;
            let result = v1::decode_edge(&corrupted(&bytes, corruption));
            if let Err(reason) = &result {
                prop_assert!(!reason.is_empty());
            }
            if undamaged {
                let ends = result.map_err(TestCaseError::fail)?;
                prop_assert_eq!(
                    (ends.id, ends.src.0, ends.dst.0),
                    (edge.id.0, edge.src.0, edge.dst.0)
                );
            }
        }
        Old::Change(record) => {
            let bytes = rkyv::to_bytes::<rkyv::rancor::Error>(record)
                .map_err(|error| TestCaseError::fail(error.to_string()))?;
            match v2::decode_change(&corrupted(&bytes, corruption)) {
                Ok(decoded) => {
                    if undamaged {
                        let same = format!("{decoded:?}") == format!("{record:?}");
                        prop_assert!(same, "read back differently");
                    }
                    let current = decoded.into_current();
                    prop_assert_eq!(current.reason, None);
                }
                Err(reason) => {
                    prop_assert!(!undamaged, "an undamaged record is refused: {}", reason);
                    prop_assert!(!reason.is_empty());
                }
            }
        }
    }
    Ok(())
}

#[test]
fn migration_decoders_refuse_damage_with_a_reason() {
    run(
        "migration",
        cases(DEFAULT_CASES),
        (old(), corruption()),
        |(value, corruption)| read_old(&value, &corruption),
    );
}
