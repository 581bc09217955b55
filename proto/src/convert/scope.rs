//! Scopes (the global graph, within a node, between two) and optional node ids.

use spade_model as m;

use super::{WireError, WireErrorKind, WireResult, join, required};
use crate::v1;

/// A node id: 0 means none.
pub fn optional_id(id: u64) -> Option<m::NodeId> {
    (id != 0).then_some(m::NodeId(id))
}

/// A scope; required.
pub fn scope_from_wire(scope: &Option<v1::Scope>, path: &str) -> WireResult<m::Scope> {
    let scope = required(scope, "", path)?;
    let Some(inner) = &scope.scope else {
        return Err(WireError::missing(path));
    };
    let id = |id: u64, field: &str| {
        optional_id(id).ok_or_else(|| WireError::new(join(path, field), WireErrorKind::ZeroId))
    };
    match inner {
        v1::scope::Scope::GlobalGraph(_) => Ok(m::Scope::Global),
        v1::scope::Scope::WithinId(node) => Ok(m::Scope::Within(id(*node, "within_id")?)),
        v1::scope::Scope::Between(between) => Ok(m::Scope::between(
            id(between.a_id, "between.a_id")?,
            id(between.b_id, "between.b_id")?,
        )),
    }
}

/// A wire scope.
pub fn scope_to_wire(scope: m::Scope) -> v1::Scope {
    let inner = match scope {
        m::Scope::Global => v1::scope::Scope::GlobalGraph(v1::Global {}),
        m::Scope::Within(node) => v1::scope::Scope::WithinId(node.0),
        m::Scope::Between(a, b) => v1::scope::Scope::Between(v1::Between {
            a_id: a.0,
            b_id: b.0,
        }),
    };
    v1::Scope { scope: Some(inner) }
}
