//! Every key the store writes, and the names of the trees they go to.
//!
//! All integers are big-endian and fixed-width, so that sled's byte order is numeric order and
//! a prefix scan selects exactly one group: the children of one scope, the edges of one
//! relation in one scope, the incidences of one node.
//!
//! | tree         | key                                   | value                      |
//! |--------------|---------------------------------------|----------------------------|
//! | `meta`       | a name from [`meta`]                  | per name                   |
//! | `nodes`      | node id                               | rkyv `Node`                |
//! | `edges`      | edge id                               | rkyv `Edge`                |
//! | `children`   | scope, child id                       | empty                      |
//! | `names`      | scope, name bytes                     | node id                    |
//! | `classes`    | class length (u32), class, node id    | empty                      |
//! | `incidence`  | node id, edge id                      | empty                      |
//! | `projection` | scope, relation code, edge id         | rkyv `Edge` (covering)     |
//! | `scope_rev`  | scope                                 | last revision that touched its edges |
//! | `snapshots`  | scope, task-mode code                 | lineage stamp, rkyv `CsrGraph` |
//! | `changes`    | revision                              | rkyv `ChangeRecord` (small) |
//! | `large_changes` | revision                           | rkyv `ChangeRecord` (large) |
//! | `lineage`    | revision                              | digest of the history up to it (32 bytes) |
//! | `derived`    | a derived value's name, UTF-8         | lineage stamp, stamp (u64), rkyv value |
//!
//! `snapshots` and `derived` are caches and live in the store's cache database
//! ([`crate::RawStore`]); every other tree holds records. A lineage stamp is the
//! [`crate::Lineage`] of the records a cache value was built from ([`crate::Lineage::BYTES`]:
//! store id, revision, digest), checked against the `lineage` tree before the value is served.
//!
//! (`changes` also holds migration progress markers under keys that are not 8 bytes long;
//! whoever iterates it takes only 8-byte keys.)
//!
//! A scope is a one-byte tag and its ids: `0` for the global graph, `1, node` for the graph
//! within a node, `2, a, b` for the crossings between two siblings.

use spade_model::{EdgeId, NodeId, RelationKind, Scope, TaskMode};

/// Tree names.
pub mod tree {
    /// Schema version, revision, format and counters.
    pub const META: &str = "meta";
    /// Nodes by id.
    pub const NODES: &str = "nodes";
    /// Edges by id.
    pub const EDGES: &str = "edges";
    /// Children by parent scope.
    pub const CHILDREN: &str = "children";
    /// Node by (parent scope, name).
    pub const NAMES: &str = "names";
    /// Nodes by semantic class.
    pub const CLASSES: &str = "classes";
    /// Edges by end node.
    pub const INCIDENCE: &str = "incidence";
    /// Edges by (scope, relation): the projection index.
    pub const PROJECTION: &str = "projection";
    /// Last revision that touched a scope's edges.
    pub const SCOPE_REV: &str = "scope_rev";
    /// rkyv CSR snapshots by (scope, mode).
    pub const SNAPSHOTS: &str = "snapshots";
    /// Change records by revision, those of under [`crate::keys::LARGE_CHANGE_BYTES`].
    pub const CHANGES: &str = "changes";
    /// Change records by revision, those of [`crate::keys::LARGE_CHANGE_BYTES`] or more: the
    /// bulk batches of a mapping session. Kept apart so that the leaves a small write (a status
    /// change) adds its record to never hold megabytes (see [`crate::keys::LARGE_CHANGE_BYTES`]).
    pub const LARGE_CHANGES: &str = "large_changes";
    /// The digest of the store's history up to each revision, by revision (added in schema
    /// version 6, from the revision the store had then): what tells a cache value built from
    /// this history from one of another (see [`crate::Lineage`]).
    pub const LINEAGE: &str = "lineage";
    /// Caches of data derived from the records (the planner's pose index parts and overlay), by
    /// name, each stamped with the lineage it was built from and the revision it reflects.
    /// Created when first opened; may be empty.
    pub const DERIVED: &str = "derived";
}

/// The encoded size from which a change record goes to `large_changes` rather than `changes`.
///
/// sled keeps up to 16 entries in a leaf and reads or rewrites a leaf whole: a status change
/// committed after a bulk load landed in a leaf beside the load's last change records, a few
/// megabytes each, so the first status writes of a session read those megabytes back and
/// rewrote them, at many times the cost of the write itself (the replanning suite's status
/// writes, BENCHMARKS.md). With small records apart, a `changes` leaf stays under 16 x 4 KiB.
pub const LARGE_CHANGE_BYTES: usize = 4 * 1024;

/// Names of the `meta` tree's entries.
pub mod meta {
    /// The schema version, u32.
    pub const SCHEMA_VERSION: &[u8] = b"schema_version";
    /// The rkyv format the values are written in, UTF-8.
    pub const FORMAT: &[u8] = b"format";
    /// The last committed revision, u64.
    pub const REVISION: &[u8] = b"revision";
    /// Node counts per layer and edge counts per relation, 7 x u64.
    pub const COUNTS: &[u8] = b"counts";
    /// Present while an index rebuild runs; a store opened with it set rebuilds again.
    pub const REBUILDING: &[u8] = b"rebuilding";
    /// The last revision whose batch changed a node, u64 (added in schema version 4; absent
    /// until a store has one).
    pub const NODES_REVISION: &[u8] = b"nodes_revision";
    /// The store's id, 16 random bytes made when it was created (added in schema version 6).
    pub const STORE_ID: &[u8] = b"store_id";
}

const SCOPE_GLOBAL: u8 = 0;
const SCOPE_WITHIN: u8 = 1;
const SCOPE_BETWEEN: u8 = 2;

/// A u64 id as a key.
pub fn id(raw: u64) -> [u8; 8] {
    raw.to_be_bytes()
}

/// Reads a big-endian u64 from the first 8 bytes of `bytes`.
pub fn read_u64(bytes: &[u8]) -> Option<u64> {
    let head: [u8; 8] = bytes.get(..8)?.try_into().ok()?;
    Some(u64::from_be_bytes(head))
}

/// Reads a big-endian u64 from the last 8 bytes of `bytes`.
pub fn read_tail_u64(bytes: &[u8]) -> Option<u64> {
    let start = bytes.len().checked_sub(8)?;
    read_u64(&bytes[start..])
}

/// The key bytes of a scope, a prefix of every key grouped by scope.
pub fn scope(scope: Scope) -> Vec<u8> {
    let mut key = Vec::with_capacity(17);
    match scope {
        Scope::Global => key.push(SCOPE_GLOBAL),
        Scope::Within(node) => {
            key.push(SCOPE_WITHIN);
            key.extend_from_slice(&id(node.0));
        }
        Scope::Between(a, b) => {
            // Canonical order, whichever way round the caller built it.
            let (a, b) = if a <= b { (a, b) } else { (b, a) };
            key.push(SCOPE_BETWEEN);
            key.extend_from_slice(&id(a.0));
            key.extend_from_slice(&id(b.0));
        }
    }
    key
}

/// Decodes the scope at the start of `bytes`, and the rest.
pub fn split_scope(bytes: &[u8]) -> Option<(Scope, &[u8])> {
    match *bytes.first()? {
        SCOPE_GLOBAL => Some((Scope::Global, &bytes[1..])),
        SCOPE_WITHIN => Some((Scope::Within(NodeId(read_u64(&bytes[1..])?)), &bytes[9..])),
        SCOPE_BETWEEN => {
            let a = NodeId(read_u64(&bytes[1..])?);
            let b = NodeId(read_u64(bytes.get(9..)?)?);
            Some((Scope::Between(a, b), &bytes[17..]))
        }
        _ => None,
    }
}

/// `children`: a child under its parent scope.
pub fn child(parent: Scope, child: NodeId) -> Vec<u8> {
    let mut key = scope(parent);
    key.extend_from_slice(&id(child.0));
    key
}

/// `names`: a name under its parent scope.
pub fn name(parent: Scope, name: &str) -> Vec<u8> {
    let mut key = scope(parent);
    key.extend_from_slice(name.as_bytes());
    key
}

/// The prefix of every `classes` key of one class.
pub fn class_prefix(class: &str) -> Vec<u8> {
    let mut key = Vec::with_capacity(4 + class.len() + 8);
    // Classes are at most u32::MAX bytes long: a longer one cannot reach the store, since
    // validation refuses it first.
    let len = u32::try_from(class.len()).unwrap_or(u32::MAX);
    key.extend_from_slice(&len.to_be_bytes());
    key.extend_from_slice(class.as_bytes());
    key
}

/// `classes`: a node under its class.
pub fn class(class: &str, node: NodeId) -> Vec<u8> {
    let mut key = class_prefix(class);
    key.extend_from_slice(&id(node.0));
    key
}

/// `incidence`: an edge under one of its ends.
pub fn incidence(node: NodeId, edge: EdgeId) -> [u8; 16] {
    let mut key = [0u8; 16];
    key[..8].copy_from_slice(&id(node.0));
    key[8..].copy_from_slice(&id(edge.0));
    key
}

/// The prefix of the projection entries of one relation in one scope.
pub fn projection_prefix(scope_of: Scope, relation: RelationKind) -> Vec<u8> {
    let mut key = scope(scope_of);
    key.push(relation.code());
    key
}

/// `projection`: an edge under its scope and relation.
pub fn projection(scope_of: Scope, relation: RelationKind, edge: EdgeId) -> Vec<u8> {
    let mut key = projection_prefix(scope_of, relation);
    key.extend_from_slice(&id(edge.0));
    key
}

/// A cache value: the lineage stamp of the records it was built from, then the value.
pub fn cache_value(lineage: &crate::Lineage, value: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(crate::Lineage::BYTES + value.len());
    bytes.extend_from_slice(&lineage.to_bytes());
    bytes.extend_from_slice(value);
    bytes
}

/// `snapshots`: the snapshot of one scope in one mode.
pub fn snapshot(scope_of: Scope, mode: TaskMode) -> Vec<u8> {
    let mut key = scope(scope_of);
    key.push(mode.code());
    key
}

/// `derived`: the value cached under `name`.
pub fn derived(name: &str) -> Vec<u8> {
    name.as_bytes().to_vec()
}

/// A `derived` value after its lineage stamp: the caller's stamp, big-endian, then the value's
/// bytes.
pub fn derived_value(stamp: u64, value: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(8 + value.len());
    bytes.extend_from_slice(&stamp.to_be_bytes());
    bytes.extend_from_slice(value);
    bytes
}

/// Splits a `derived` value after its lineage stamp into the caller's stamp and the value's
/// bytes.
pub fn split_derived_value(bytes: &[u8]) -> Option<(u64, &[u8])> {
    Some((read_u64(bytes)?, bytes.get(8..)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_round_trip_and_leave_the_rest() {
        for s in [
            Scope::Global,
            Scope::Within(NodeId(7)),
            Scope::between(NodeId(3), NodeId(9)),
        ] {
            let key = child(s, NodeId(42));
            let (back, rest) = split_scope(&key).expect("decodes");
            assert_eq!(back, s);
            assert_eq!(read_u64(rest), Some(42));
        }
    }

    #[test]
    fn big_endian_keys_sort_numerically() {
        assert!(id(255) < id(256));
        assert!(
            child(Scope::Within(NodeId(1)), NodeId(2))
                < child(Scope::Within(NodeId(1)), NodeId(300))
        );
    }

    #[test]
    fn a_relation_prefix_selects_only_its_relation() {
        let traversable = projection_prefix(Scope::Global, RelationKind::Traversable);
        let symbolic = projection(Scope::Global, RelationKind::Symbolic, EdgeId(1));
        let observational = projection(Scope::Global, RelationKind::Observational, EdgeId(1));
        assert!(!symbolic.starts_with(&traversable));
        assert!(!observational.starts_with(&traversable));
        assert!(
            projection(Scope::Global, RelationKind::Traversable, EdgeId(1))
                .starts_with(&traversable)
        );
    }
}
