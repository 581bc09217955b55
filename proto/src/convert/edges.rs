//! Edges of every relation.

use spade_model as m;

use super::enums::{status_from_wire, status_to_wire};
use super::text::bounded;
use super::{WireError, WireErrorKind, WireResult, enum_value, join};
use crate::v1;

fn symbolic_from_wire(symbolic: &v1::Symbolic, path: &str) -> WireResult<m::SymbolicKind> {
    let kind_path = join(path, "kind");
    let custom_path = join(path, "custom");
    bounded(&symbolic.custom, &custom_path)?;
    let kind = match enum_value::<v1::SymbolicKind>(symbolic.kind, &kind_path)? {
        v1::SymbolicKind::Unspecified => return Err(WireError::missing(kind_path)),
        v1::SymbolicKind::ParentChild
        | v1::SymbolicKind::PartOf
        | v1::SymbolicKind::SameClass
        | v1::SymbolicKind::Adjacent
            if !symbolic.custom.is_empty() =>
        {
            return Err(WireError::new(
                custom_path,
                WireErrorKind::AllowedOnlyWhen {
                    condition: "kind is SYMBOLIC_KIND_CUSTOM",
                },
            ));
        }
        v1::SymbolicKind::ParentChild => m::SymbolicKind::ParentChild,
        v1::SymbolicKind::PartOf => m::SymbolicKind::PartOf,
        v1::SymbolicKind::SameClass => m::SymbolicKind::SameClass,
        v1::SymbolicKind::Adjacent => m::SymbolicKind::Adjacent,
        v1::SymbolicKind::Custom => {
            if symbolic.custom.is_empty() {
                return Err(WireError::new(
                    custom_path,
                    WireErrorKind::RequiredWhen {
                        condition: "kind is SYMBOLIC_KIND_CUSTOM",
                    },
                ));
            }
            m::SymbolicKind::Custom(symbolic.custom.clone())
        }
    };
    Ok(kind)
}

fn symbolic_to_wire(kind: &m::SymbolicKind) -> v1::Symbolic {
    let (kind, custom) = match kind {
        m::SymbolicKind::ParentChild => (v1::SymbolicKind::ParentChild, String::new()),
        m::SymbolicKind::PartOf => (v1::SymbolicKind::PartOf, String::new()),
        m::SymbolicKind::SameClass => (v1::SymbolicKind::SameClass, String::new()),
        m::SymbolicKind::Adjacent => (v1::SymbolicKind::Adjacent, String::new()),
        m::SymbolicKind::Custom(name) => (v1::SymbolicKind::Custom, name.clone()),
    };
    v1::Symbolic {
        kind: kind.into(),
        custom,
    }
}

/// An edge. Its values are the store's to validate; only the wire's shape is checked.
pub fn edge_from_wire(edge: &v1::Edge, path: &str) -> WireResult<m::Edge> {
    let Some(relation) = &edge.relation else {
        return Err(WireError::new(
            join(path, "relation"),
            WireErrorKind::MissingOneOf {
                options: "symbolic, traversable, observational",
            },
        ));
    };
    let relation = match relation {
        v1::edge::Relation::Symbolic(symbolic) => m::Relation::Symbolic {
            kind: symbolic_from_wire(symbolic, &join(path, "symbolic"))?,
        },
        v1::edge::Relation::Traversable(traversable) => m::Relation::Traversable {
            cost: traversable.cost,
            status: status_from_wire(
                traversable.status,
                &join(path, "traversable.status"),
                Some(m::TraversalStatus::Traversable),
            )?,
        },
        v1::edge::Relation::Observational(observational) => m::Relation::Observational {
            confidence: observational.confidence,
            distance: observational.distance_m,
        },
    };
    let mut converted = m::Edge::new(
        m::EdgeId(edge.id),
        m::NodeId(edge.src_id),
        m::NodeId(edge.dst_id),
        relation,
    );
    converted.attributes = super::nodes::attributes_from_wire(&edge.attributes, path)?;
    Ok(converted)
}

/// A wire edge.
pub fn edge_to_wire(edge: &m::Edge) -> v1::Edge {
    let relation = match &edge.relation {
        m::Relation::Symbolic { kind } => v1::edge::Relation::Symbolic(symbolic_to_wire(kind)),
        m::Relation::Traversable { cost, status } => {
            v1::edge::Relation::Traversable(v1::Traversable {
                cost: *cost,
                status: status_to_wire(status).into(),
            })
        }
        m::Relation::Observational {
            confidence,
            distance,
        } => v1::edge::Relation::Observational(v1::Observational {
            confidence: *confidence,
            distance_m: *distance,
        }),
    };
    v1::Edge {
        id: edge.id.0,
        src_id: edge.src.0,
        dst_id: edge.dst.0,
        relation: Some(relation),
        attributes: super::nodes::attributes_to_wire(&edge.attributes),
    }
}
