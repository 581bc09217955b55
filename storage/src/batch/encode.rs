//! Encoding: the key writes of every tree (primary data, indexes, counters, the change record)
//! derived from the difference between the committed and the staged state.

use std::collections::BTreeMap;

use rkyv::{Archive, Deserialize, Serialize};
use spade_model::{Edge, EdgeId, Node, NodeId, Relation, Scope, TraversalStatus};

use super::WriteBatch;
use super::stage::Stage;
use crate::codec::encode;
use crate::keys::{self, meta, tree};
use crate::{Counts, Digest, Result};

/// How one node changed in one revision.
#[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct NodeChange {
    /// The node.
    pub node_id: NodeId,
    /// Its value before the revision; `None` if it was inserted.
    pub before: Option<Node>,
    /// Its value after; `None` if it was deleted.
    pub after: Option<Node>,
}

/// How one edge changed in one revision.
#[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct EdgeChange {
    /// The edge.
    pub edge_id: EdgeId,
    /// Its value before the revision; `None` if it was inserted.
    pub before: Option<Edge>,
    /// Its value after; `None` if it was deleted.
    pub after: Option<Edge>,
}

/// What one revision changed, with the previous values, so that the graph can be read as of
/// any revision by undoing the later ones.
#[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct ChangeRecord {
    /// The revision this record created.
    pub revision: u64,
    /// The mapping session that wrote it.
    pub session: String,
    /// Why, if the writer said (`WriteBatch::with_reason`). Added in schema version 3.
    pub reason: Option<String>,
    /// Wall-clock time of the commit, milliseconds since the Unix epoch.
    pub wall_time_ms: u64,
    /// Node changes, by id.
    pub nodes: Vec<NodeChange>,
    /// Edge changes, by id.
    pub edges: Vec<EdgeChange>,
}

/// The key writes of one batch, per tree: `Some` inserts, `None` removes.
pub(crate) type TreeWrites = BTreeMap<&'static str, BTreeMap<Vec<u8>, Option<Vec<u8>>>>;

/// A validated batch, ready to commit.
pub(crate) struct Prepared {
    pub writes: TreeWrites,
    pub record: ChangeRecord,
    pub counts: Counts,
    /// The edges whose only change is their traversal status, with their scope: when the
    /// whole batch is such changes, the store patches its cached local graphs in place.
    pub status_only: Vec<(Scope, EdgeId, TraversalStatus)>,
}

/// The new status when `after` differs from `before` in its traversal status only.
fn status_only_change(before: &Edge, after: &Edge) -> Option<TraversalStatus> {
    let (
        Relation::Traversable {
            status: old_status, ..
        },
        Relation::Traversable { status, .. },
    ) = (&before.relation, &after.relation)
    else {
        return None;
    };
    let mut probe = after.clone();
    if let Relation::Traversable { status: probed, .. } = &mut probe.relation {
        *probed = *old_status;
    }
    (probe == *before).then_some(*status)
}

impl Stage<'_> {
    /// Derives every key write from the committed and staged values.
    pub(super) fn into_writes(
        mut self,
        batch: &WriteBatch,
        revision: u64,
        wall_time_ms: u64,
    ) -> Result<Option<Prepared>> {
        let mut writes = Writes::default();
        let mut counts = self.store.counts()?;
        let mut record = ChangeRecord {
            revision,
            session: batch.session.clone(),
            reason: batch.reason.clone(),
            wall_time_ms,
            nodes: Vec::new(),
            edges: Vec::new(),
        };

        let mut node_ids: Vec<NodeId> = self.after_nodes.keys().copied().collect();
        node_ids.sort_unstable();
        for node_id in node_ids {
            let before = self.before_nodes.get(&node_id).cloned().flatten();
            let after = self.after_nodes.get(&node_id).cloned().flatten();
            if before == after {
                continue;
            }
            let change = node_change(node_id, before, after, &mut writes, &mut counts)?;
            record.nodes.push(change);
        }

        let mut edge_ids: Vec<EdgeId> = self.after_edges.keys().copied().collect();
        edge_ids.sort_unstable();
        let mut status_only = Vec::new();
        let mut only_statuses = record.nodes.is_empty();
        for edge_id in edge_ids {
            let before = self.before_edges.get(&edge_id).cloned().flatten();
            let after = self.after_edges.get(&edge_id).cloned().flatten();
            if before == after {
                continue;
            }
            match (&before, &after) {
                (Some(old), Some(new)) => match status_only_change(old, new) {
                    Some(status) => status_only.push((self.scope_of(new)?, edge_id, status)),
                    None => only_statuses = false,
                },
                (Some(_), None) | (None, Some(_) | None) => only_statuses = false,
            }
            let change =
                self.edge_change(edge_id, before, after, revision, &mut writes, &mut counts)?;
            record.edges.push(change);
        }

        if record.nodes.is_empty() && record.edges.is_empty() {
            return Ok(None);
        }
        let current = revision.saturating_sub(1);
        let previous = self
            .store
            .digest_at(current)?
            .ok_or_else(|| crate::corrupt(&format!("lineage of revision {current}"), "missing"))?;
        revision_writes(&mut writes, &record, &counts, &previous)?;
        if !only_statuses {
            status_only.clear();
        }
        Ok(Some(Prepared {
            writes: writes.trees,
            record,
            counts,
            status_only,
        }))
    }

    /// The writes of one changed edge: its record, its index entries and its scopes' stamps.
    fn edge_change(
        &mut self,
        edge_id: EdgeId,
        before: Option<Edge>,
        after: Option<Edge>,
        revision: u64,
        writes: &mut Writes,
        counts: &mut Counts,
    ) -> Result<EdgeChange> {
        // The old projection entry's value is left empty: it never equals the new one's,
        // which is rewritten whenever the edge changes.
        let mut old_entries = Vec::new();
        if let Some(old) = &before {
            counts.remove_edge(old.relation.kind());
            let scope = self.scope_of(old)?;
            writes.scope_touched(scope, revision);
            old_entries.extend(edge_index_entries(old, scope, Vec::new()));
        }
        let mut new_entries = Vec::new();
        let mut value = None;
        if let Some(new) = &after {
            counts.add_edge(new.relation.kind());
            let scope = self.scope_of(new)?;
            writes.scope_touched(scope, revision);
            let encoded = encode(new)?.to_vec();
            new_entries.extend(edge_index_entries(new, scope, encoded.clone()));
            value = Some(encoded);
        }
        writes.replace_entries(&old_entries, new_entries);
        match value {
            Some(value) => writes.insert(tree::EDGES, keys::id(edge_id.0).to_vec(), value),
            None => writes.remove(tree::EDGES, keys::id(edge_id.0).to_vec()),
        }
        Ok(EdgeChange {
            edge_id,
            before,
            after,
        })
    }
}

/// The writes of one changed node: its record and its index entries.
fn node_change(
    node_id: NodeId,
    before: Option<Node>,
    after: Option<Node>,
    writes: &mut Writes,
    counts: &mut Counts,
) -> Result<NodeChange> {
    let mut old_entries = Vec::new();
    if let Some(old) = &before {
        counts.remove_node(old.layer());
        old_entries.extend(node_index_entries(old));
    }
    let mut new_entries = Vec::new();
    if let Some(new) = &after {
        counts.add_node(new.layer());
        new_entries.extend(node_index_entries(new));
    }
    writes.replace_entries(&old_entries, new_entries);
    match &after {
        Some(new) => {
            writes.insert(
                tree::NODES,
                keys::id(node_id.0).to_vec(),
                encode(new)?.to_vec(),
            );
        }
        None => writes.remove(tree::NODES, keys::id(node_id.0).to_vec()),
    }
    Ok(NodeChange {
        node_id,
        before,
        after,
    })
}

/// The writes of the revision itself: the revision, the counters, the nodes revision when a
/// node changed, the change record, and the lineage's digest of the revision (the record
/// hashed into the `previous` revision's digest).
fn revision_writes(
    writes: &mut Writes,
    record: &ChangeRecord,
    counts: &Counts,
    previous: &Digest,
) -> Result<()> {
    let revision = record.revision;
    writes.insert(
        tree::META,
        meta::REVISION.to_vec(),
        revision.to_be_bytes().to_vec(),
    );
    writes.insert(tree::META, meta::COUNTS.to_vec(), counts.to_bytes());
    if !record.nodes.is_empty() {
        // What tells a cache derived from the nodes (the planner's pose index) that it is
        // stale; status-only and other edge batches leave it, and such caches, alone.
        writes.insert(
            tree::META,
            meta::NODES_REVISION.to_vec(),
            revision.to_be_bytes().to_vec(),
        );
    }
    let encoded = encode(record)?.to_vec();
    writes.insert(
        tree::LINEAGE,
        keys::id(revision).to_vec(),
        previous.next(revision, &encoded).as_bytes().to_vec(),
    );
    let changes = if encoded.len() >= keys::LARGE_CHANGE_BYTES {
        tree::LARGE_CHANGES
    } else {
        tree::CHANGES
    };
    writes.insert(changes, keys::id(revision).to_vec(), encoded);
    Ok(())
}

/// An index entry: its tree, key and value.
pub(crate) type IndexEntry = (&'static str, Vec<u8>, Vec<u8>);

/// The secondary-index entries of one node: children, names, classes.
pub(crate) fn node_index_entries(node: &Node) -> [IndexEntry; 3] {
    let scope = node.member_of();
    [
        (tree::CHILDREN, keys::child(scope, node.id), Vec::new()),
        (
            tree::NAMES,
            keys::name(scope, &node.name),
            keys::id(node.id.0).to_vec(),
        ),
        (tree::CLASSES, keys::class(&node.class, node.id), Vec::new()),
    ]
}

/// The secondary-index entries of one edge in `scope`: its two incidences and its projection
/// entry, whose value is the encoded edge (`encoded`), so that a projection reads nothing else.
pub(crate) fn edge_index_entries(edge: &Edge, scope: Scope, encoded: Vec<u8>) -> [IndexEntry; 3] {
    [
        (
            tree::INCIDENCE,
            keys::incidence(edge.src, edge.id).to_vec(),
            Vec::new(),
        ),
        (
            tree::INCIDENCE,
            keys::incidence(edge.dst, edge.id).to_vec(),
            Vec::new(),
        ),
        (
            tree::PROJECTION,
            keys::projection(scope, edge.relation.kind(), edge.id),
            encoded,
        ),
    ]
}

/// Key writes being collected. A removal never overrides an insertion of the same key, and an
/// insertion always overrides a removal: when two nodes swap names, the old key of one is the
/// new key of the other.
#[derive(Default)]
struct Writes {
    trees: TreeWrites,
}

impl Writes {
    fn insert(&mut self, tree: &'static str, key: Vec<u8>, value: Vec<u8>) {
        self.trees.entry(tree).or_default().insert(key, Some(value));
    }

    fn remove(&mut self, tree: &'static str, key: Vec<u8>) {
        self.trees
            .entry(tree)
            .or_default()
            .entry(key)
            .or_insert(None);
    }

    /// The index writes that take one record's entries from `old` to `new`. An entry both
    /// hold unchanged is not written at all: a status change rewrites no incidence, a moved
    /// node no name. Such a key belongs to this record alone (names are unique in their
    /// scope, the other keys hold the record's id), so no other write of the batch meets it.
    fn replace_entries(&mut self, old: &[IndexEntry], new: Vec<IndexEntry>) {
        for (tree, key, _) in old {
            if !new.iter().any(|(t, k, _)| t == tree && k == key) {
                self.remove(tree, key.clone());
            }
        }
        for entry in new {
            if !old.contains(&entry) {
                let (tree, key, value) = entry;
                self.insert(tree, key, value);
            }
        }
    }

    fn scope_touched(&mut self, scope: Scope, revision: u64) {
        self.insert(
            tree::SCOPE_REV,
            keys::scope(scope),
            revision.to_be_bytes().to_vec(),
        );
    }
}
