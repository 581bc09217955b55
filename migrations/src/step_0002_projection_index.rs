//! Step 2: the projection index (`projection`, keyed by scope, relation and edge id, whose
//! value is the encoded edge) and the per-scope revision stamps (`scope_rev`) that tell layer
//! snapshots when to rebuild, both built from the primary data of a version-1 store.
//!
//! Parents come from the version-1 children index (its keys are `scope, child`), edges are
//! read with the frozen version-1 types. The step clears what it builds before building it, so
//! a run interrupted midway is simply run again.

use std::collections::HashMap;

use spade_model::{NodeId, Scope};
use spade_storage::keys::{self, meta, tree};
use spade_storage::{Error, RawStore, Result};

use crate::frozen::v1;

pub const NAME: &str = "projection index by (scope, relation)";

/// Entries written per sled batch.
const CHUNK: usize = 10_000;

pub fn apply(raw: &RawStore) -> Result<()> {
    let children = raw.tree(tree::CHILDREN)?;
    let mut parents: HashMap<NodeId, NodeId> = HashMap::new();
    for entry in children.iter() {
        let (key, _) = entry?;
        let Some((scope, rest)) = keys::split_scope(&key) else {
            return Err(corrupt("children key", "bad scope"));
        };
        let child = keys::read_u64(rest).ok_or_else(|| corrupt("children key", "short"))?;
        if let Scope::Within(parent) = scope {
            parents.insert(NodeId(child), parent);
        }
    }
    let ancestry = |node: NodeId| Scope::ancestry(node, |child| parents.get(&child).copied());

    let revision = raw
        .tree(tree::META)?
        .get(meta::REVISION)?
        .and_then(|bytes| keys::read_u64(&bytes))
        .unwrap_or(0);
    let projection = raw.tree(tree::PROJECTION)?;
    let scope_rev = raw.tree(tree::SCOPE_REV)?;
    projection.clear()?;
    scope_rev.clear()?;
    // Snapshots are stamped against scope_rev: none may survive its rebuild.
    raw.tree(tree::SNAPSHOTS)?.clear()?;
    raw.cache_tree(tree::SNAPSHOTS)?.clear()?;
    let mut pending = Vec::with_capacity(CHUNK);
    let mut scopes = std::collections::BTreeSet::new();
    for entry in raw.tree(tree::EDGES)?.iter() {
        let (key, value) = entry?;
        let edge = v1::decode_edge(&value).map_err(|reason| Error::Corrupt {
            what: format!("edge key {key:?}"),
            reason,
        })?;
        let scope = Scope::of_edge(&ancestry(edge.src), &ancestry(edge.dst))
            .ok_or_else(|| corrupt("edge", "self-loop"))?;
        scopes.insert(scope);
        pending.push((
            keys::projection(scope, edge.relation_kind(), spade_model::EdgeId(edge.id)),
            Some(value),
        ));
        if pending.len() == CHUNK {
            projection.apply(pending.drain(..))?;
        }
    }
    projection.apply(pending)?;
    scope_rev.apply(
        scopes
            .into_iter()
            .map(|scope| (keys::scope(scope), Some(revision.to_be_bytes().to_vec()))),
    )?;
    raw.flush()
}

fn corrupt(what: &str, reason: &str) -> Error {
    Error::Corrupt {
        what: what.to_owned(),
        reason: reason.to_owned(),
    }
}
