//! Write batches: what a caller asks to change, and how the store turns it into one atomic
//! set of key writes after validating all of it.
//!
//! The items of a batch apply in order (a later item on the same id wins), and the batch is
//! validated against the state it leaves behind, so references may point forward: a Target may
//! name a transition Level that comes later in the same batch, and a Pose may be inserted before
//! its Level. Deleting what an earlier item deleted (a cascade, say) is a no-op. Only then are the
//! key writes of every tree (primary data, indexes, counters, the change record) derived from
//! the difference between the committed and the staged state.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use rkyv::{Archive, Deserialize, Serialize};
use spade_model::{
    AttrValue, Edge, EdgeId, Layer, LayerFields, Node, NodeId, Relation, Scope, TraversalStatus,
};

use crate::codec::encode;
use crate::error::Entity;
use crate::keys::{self, meta, tree};
use crate::{Counts, Error, Result, Store};

/// Longest name, class, attribute key or symbolic kind the store takes, in bytes.
pub const MAX_TEXT_BYTES: usize = 4096;

/// One item of a [`WriteBatch`].
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// Insert a node, or replace the stored node with this id.
    UpsertNode(Node),
    /// Delete a node; with `cascade`, also its whole subtree and every edge touching it.
    DeleteNode {
        /// The node.
        node_id: NodeId,
        /// Delete descendants and edges too, instead of refusing.
        cascade: bool,
    },
    /// Insert an edge, or replace the stored edge with this id.
    UpsertEdge(Edge),
    /// Delete an edge.
    DeleteEdge {
        /// The edge.
        edge_id: EdgeId,
    },
}

/// Changes that commit together or not at all, attributed to one mapping session.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WriteBatch {
    session: String,
    reason: Option<String>,
    ops: Vec<Op>,
}

impl WriteBatch {
    /// An empty batch from the mapping session `session` (any label the caller uses to group
    /// the writes of one mapping run, e.g. `"robot-3/2026-12-15T09:00"`).
    pub fn new(session: &str) -> WriteBatch {
        WriteBatch {
            session: session.to_owned(),
            reason: None,
            ops: Vec::new(),
        }
    }

    /// Says why the batch is written (`"obstruction reported by robot-3 at (12.0, 4.5)"`); the
    /// reason is kept in the revision's change record.
    pub fn with_reason(mut self, reason: &str) -> WriteBatch {
        self.reason = Some(reason.to_owned());
        self
    }

    /// Why the batch is written, if the writer said.
    pub fn reason(&self) -> Option<&str> {
        self.reason.as_deref()
    }

    /// Adds a node upsert.
    pub fn upsert_node(&mut self, node: Node) -> &mut WriteBatch {
        self.ops.push(Op::UpsertNode(node));
        self
    }

    /// Adds a node deletion that fails if the node still has children or edges.
    pub fn delete_node(&mut self, node_id: NodeId) -> &mut WriteBatch {
        self.ops.push(Op::DeleteNode {
            node_id,
            cascade: false,
        });
        self
    }

    /// Adds a deletion of a node, its subtree and every edge touching them.
    pub fn delete_node_cascade(&mut self, node_id: NodeId) -> &mut WriteBatch {
        self.ops.push(Op::DeleteNode {
            node_id,
            cascade: true,
        });
        self
    }

    /// Adds an edge upsert.
    pub fn upsert_edge(&mut self, edge: Edge) -> &mut WriteBatch {
        self.ops.push(Op::UpsertEdge(edge));
        self
    }

    /// Adds an edge deletion.
    pub fn delete_edge(&mut self, edge_id: EdgeId) -> &mut WriteBatch {
        self.ops.push(Op::DeleteEdge { edge_id });
        self
    }

    /// Adds any item.
    pub fn push(&mut self, op: Op) -> &mut WriteBatch {
        self.ops.push(op);
        self
    }

    /// The mapping session.
    pub fn session(&self) -> &str {
        &self.session
    }

    /// The items, in the order given.
    pub fn ops(&self) -> &[Op] {
        &self.ops
    }

    /// Number of items.
    pub fn len(&self) -> usize {
        self.ops.len()
    }

    /// Whether there are no items.
    pub fn is_empty(&self) -> bool {
        self.ops.is_empty()
    }
}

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

/// Validates `batch` against the committed state of `store` and derives its writes, as
/// revision `revision`. `None` if the batch changes nothing.
pub(crate) fn prepare(
    store: &Store,
    batch: &WriteBatch,
    revision: u64,
    wall_time_ms: u64,
) -> Result<Option<Prepared>> {
    check_text(Entity::Batch, "session", &batch.session)?;
    if let Some(reason) = &batch.reason {
        check_text(Entity::Batch, "reason", reason)?;
    }
    let mut stage = Stage::new(store);
    for op in &batch.ops {
        stage.apply(op)?;
    }
    stage.validate()?;
    stage.into_writes(batch, revision, wall_time_ms)
}

/// The committed values a batch touches, and what the batch makes of them.
struct Stage<'s> {
    store: &'s Store,
    before_nodes: HashMap<NodeId, Option<Node>>,
    after_nodes: HashMap<NodeId, Option<Node>>,
    before_edges: HashMap<EdgeId, Option<Edge>>,
    after_edges: HashMap<EdgeId, Option<Edge>>,
    /// Nodes upserted under each parent in this batch (some may be deleted again).
    staged_children: HashMap<NodeId, BTreeSet<NodeId>>,
    /// Edges upserted touching each node in this batch (some may be deleted again).
    staged_incidence: HashMap<NodeId, BTreeSet<EdgeId>>,
}

impl<'s> Stage<'s> {
    fn new(store: &'s Store) -> Stage<'s> {
        Stage {
            store,
            before_nodes: HashMap::new(),
            after_nodes: HashMap::new(),
            before_edges: HashMap::new(),
            after_edges: HashMap::new(),
            staged_children: HashMap::new(),
            staged_incidence: HashMap::new(),
        }
    }

    fn load_node(&mut self, node_id: NodeId) -> Result<()> {
        if !self.before_nodes.contains_key(&node_id) {
            let committed = self.store.node(node_id)?;
            self.before_nodes.insert(node_id, committed);
        }
        Ok(())
    }

    fn load_edge(&mut self, edge_id: EdgeId) -> Result<()> {
        if !self.before_edges.contains_key(&edge_id) {
            let committed = self.store.edge(edge_id)?;
            self.before_edges.insert(edge_id, committed);
        }
        Ok(())
    }

    /// The staged value of a loaded node: after the batch if it touches it, else committed.
    fn node(&self, node_id: NodeId) -> Option<&Node> {
        match self.after_nodes.get(&node_id) {
            Some(after) => after.as_ref(),
            None => self.before_nodes.get(&node_id).and_then(Option::as_ref),
        }
    }

    fn edge(&self, edge_id: EdgeId) -> Option<&Edge> {
        match self.after_edges.get(&edge_id) {
            Some(after) => after.as_ref(),
            None => self.before_edges.get(&edge_id).and_then(Option::as_ref),
        }
    }

    fn apply(&mut self, op: &Op) -> Result<()> {
        match op {
            Op::UpsertNode(node) => {
                check_node_fields(node)?;
                self.load_node(node.id)?;
                if let Some(parent) = node.parent {
                    self.staged_children
                        .entry(parent)
                        .or_default()
                        .insert(node.id);
                }
                self.after_nodes.insert(node.id, Some(node.clone()));
            }
            Op::DeleteNode { node_id, cascade } => {
                self.load_node(*node_id)?;
                if self.node(*node_id).is_none() {
                    // Deleting again what an earlier item of this batch deleted is a no-op, so
                    // that a cascade and an explicit deletion of part of it may come in any order.
                    if self.deleted_here(
                        self.before_nodes.get(node_id),
                        self.after_nodes.get(node_id),
                    ) {
                        return Ok(());
                    }
                    return Err(Error::NodeNotFound { node_id: *node_id });
                }
                if *cascade {
                    self.delete_subtree(*node_id)?;
                } else {
                    self.after_nodes.insert(*node_id, None);
                }
            }
            Op::UpsertEdge(edge) => {
                check_edge_fields(edge)?;
                self.load_edge(edge.id)?;
                for end in [edge.src, edge.dst] {
                    self.staged_incidence
                        .entry(end)
                        .or_default()
                        .insert(edge.id);
                }
                self.after_edges.insert(edge.id, Some(edge.clone()));
            }
            Op::DeleteEdge { edge_id } => {
                self.load_edge(*edge_id)?;
                if self.edge(*edge_id).is_none() {
                    if self.deleted_here(
                        self.before_edges.get(edge_id),
                        self.after_edges.get(edge_id),
                    ) {
                        return Ok(());
                    }
                    return Err(Error::EdgeNotFound { edge_id: *edge_id });
                }
                self.after_edges.insert(*edge_id, None);
            }
        }
        Ok(())
    }

    /// Whether an item existed before this batch and an earlier item of it deleted it.
    fn deleted_here<T>(&self, before: Option<&Option<T>>, after: Option<&Option<T>>) -> bool {
        matches!((before, after), (Some(Some(_)), Some(None)))
    }

    /// The children of `node_id` in the staged state, sorted.
    fn children(&mut self, node_id: NodeId) -> Result<Vec<NodeId>> {
        let mut candidates: BTreeSet<NodeId> = self
            .store
            .children(Scope::Within(node_id))?
            .into_iter()
            .collect();
        if let Some(staged) = self.staged_children.get(&node_id) {
            candidates.extend(staged.iter().copied());
        }
        let mut children = Vec::new();
        for child in candidates {
            self.load_node(child)?;
            if self
                .node(child)
                .is_some_and(|node| node.parent == Some(node_id))
            {
                children.push(child);
            }
        }
        Ok(children)
    }

    /// The edges touching `node_id` in the staged state, sorted.
    fn incident_edges(&mut self, node_id: NodeId) -> Result<Vec<EdgeId>> {
        let mut candidates: BTreeSet<EdgeId> = self.store.edges_of(node_id)?.into_iter().collect();
        if let Some(staged) = self.staged_incidence.get(&node_id) {
            candidates.extend(staged.iter().copied());
        }
        let mut edges = Vec::new();
        for edge_id in candidates {
            self.load_edge(edge_id)?;
            if self
                .edge(edge_id)
                .is_some_and(|edge| edge.other_end(node_id).is_some())
            {
                edges.push(edge_id);
            }
        }
        Ok(edges)
    }

    fn delete_subtree(&mut self, root: NodeId) -> Result<()> {
        let mut pending = vec![root];
        while let Some(node_id) = pending.pop() {
            pending.extend(self.children(node_id)?);
            for edge_id in self.incident_edges(node_id)? {
                self.after_edges.insert(edge_id, None);
            }
            self.after_nodes.insert(node_id, None);
        }
        Ok(())
    }

    /// The node and its ancestors, the node first. Loads what it needs.
    fn ancestry(&mut self, node_id: NodeId) -> Result<Vec<NodeId>> {
        let mut chain = vec![node_id];
        let mut current = node_id;
        // Parents never change, so the staged or the committed value gives the same chain;
        // a deleted node still has its committed value to walk through.
        while chain.len() <= Layer::ALL.len() {
            self.load_node(current)?;
            let parent = self
                .node(current)
                .or_else(|| self.before_nodes.get(&current).and_then(Option::as_ref))
                .and_then(|node| node.parent);
            match parent {
                Some(parent) => {
                    chain.push(parent);
                    current = parent;
                }
                None => break,
            }
        }
        Ok(chain)
    }

    fn scope_of(&mut self, edge: &Edge) -> Result<Scope> {
        let src = self.ancestry(edge.src)?;
        let dst = self.ancestry(edge.dst)?;
        Scope::of_edge(&src, &dst).ok_or(Error::SelfLoop {
            edge_id: edge.id,
            node_id: edge.src,
        })
    }

    /// Checks the state the batch leaves behind, touched item by touched item, in id order.
    fn validate(&mut self) -> Result<()> {
        let mut node_ids: Vec<NodeId> = self.after_nodes.keys().copied().collect();
        node_ids.sort_unstable();
        let mut edge_ids: Vec<EdgeId> = self.after_edges.keys().copied().collect();
        edge_ids.sort_unstable();

        let mut staged_names: HashMap<(Scope, String), NodeId> = HashMap::new();
        for &node_id in &node_ids {
            match self.after_nodes.get(&node_id).cloned().flatten() {
                Some(node) => self.validate_present_node(&node, &mut staged_names)?,
                None => self.validate_deleted_node(node_id)?,
            }
        }
        for &edge_id in &edge_ids {
            if let Some(edge) = self.after_edges.get(&edge_id).cloned().flatten() {
                self.validate_present_edge(&edge)?;
            }
        }
        Ok(())
    }

    fn validate_present_node(
        &mut self,
        node: &Node,
        staged_names: &mut HashMap<(Scope, String), NodeId>,
    ) -> Result<()> {
        if let Some(before) = self.before_nodes.get(&node.id).and_then(Option::as_ref) {
            if before.layer() != node.layer() {
                return Err(Error::LayerChanged {
                    node_id: node.id,
                    before: before.layer(),
                    after: node.layer(),
                });
            }
            if before.parent != node.parent {
                return Err(Error::ParentChanged {
                    node_id: node.id,
                    before: before.parent,
                    after: node.parent,
                });
            }
        }
        if let (Some(parent_id), Some(expected)) = (node.parent, node.layer().parent_layer()) {
            self.load_node(parent_id)?;
            let Some(parent) = self.node(parent_id) else {
                return Err(Error::MissingParent {
                    node_id: node.id,
                    parent_id: Some(parent_id),
                });
            };
            if parent.layer() != expected {
                return Err(Error::ParentWrongLayer {
                    node_id: node.id,
                    layer: node.layer(),
                    parent_id,
                    expected,
                    found: parent.layer(),
                });
            }
        }

        let scope = node.member_of();
        if let Some(&other_id) = staged_names.get(&(scope, node.name.clone())) {
            return Err(Error::DuplicateSiblingName {
                node_id: node.id,
                name: node.name.clone(),
                other_id,
                scope,
            });
        }
        staged_names.insert((scope, node.name.clone()), node.id);
        if let Some(owner) = self.store.child_by_name(scope, &node.name)?
            && owner != node.id
        {
            self.load_node(owner)?;
            let still_named = self
                .node(owner)
                .is_some_and(|other| other.name == node.name);
            if still_named {
                return Err(Error::DuplicateSiblingName {
                    node_id: node.id,
                    name: node.name.clone(),
                    other_id: owner,
                    scope,
                });
            }
        }

        if let LayerFields::Target {
            transition_level: Some(level_id),
            ..
        } = node.fields
        {
            self.load_node(level_id)?;
            let valid = self.node(level_id).is_some_and(|level| {
                level.layer() == Layer::Level && level.parent == Some(node.id)
            });
            if !valid {
                return Err(Error::InvalidTransitionLevel {
                    target_id: node.id,
                    level_id,
                });
            }
        }
        Ok(())
    }

    fn validate_deleted_node(&mut self, node_id: NodeId) -> Result<()> {
        let Some(before) = self.before_nodes.get(&node_id).cloned().flatten() else {
            // Inserted and deleted again in the same batch.
            return Ok(());
        };
        if let Some(&child_id) = self.children(node_id)?.first() {
            return Err(Error::NodeHasChildren { node_id, child_id });
        }
        if let Some(&edge_id) = self.incident_edges(node_id)?.first() {
            return Err(Error::NodeHasEdges { node_id, edge_id });
        }
        if let (Layer::Level, Some(target_id)) = (before.layer(), before.parent) {
            self.load_node(target_id)?;
            if let Some(LayerFields::Target {
                transition_level: Some(level_id),
                ..
            }) = self.node(target_id).map(|target| &target.fields)
                && *level_id == node_id
            {
                return Err(Error::TransitionLevelDeleted {
                    target_id,
                    level_id: node_id,
                });
            }
        }
        Ok(())
    }

    fn validate_present_edge(&mut self, edge: &Edge) -> Result<()> {
        let mut layers = [Layer::Target; 2];
        for (slot, (end, node_id)) in layers
            .iter_mut()
            .zip([("src", edge.src), ("dst", edge.dst)])
        {
            self.load_node(node_id)?;
            let Some(node) = self.node(node_id) else {
                return Err(Error::DanglingEndpoint {
                    edge_id: edge.id,
                    end,
                    node_id,
                });
            };
            *slot = node.layer();
        }
        let relation = edge.relation.kind();
        if !relation.allows(layers[0], layers[1]) {
            return Err(Error::RelationNotAllowed {
                edge_id: edge.id,
                relation,
                src_layer: layers[0],
                dst_layer: layers[1],
            });
        }
        Ok(())
    }

    /// Derives every key write from the committed and staged values.
    fn into_writes(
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
            record.nodes.push(NodeChange {
                node_id,
                before,
                after,
            });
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
            record.edges.push(EdgeChange {
                edge_id,
                before,
                after,
            });
        }

        if record.nodes.is_empty() && record.edges.is_empty() {
            return Ok(None);
        }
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
        let encoded = encode(&record)?.to_vec();
        let changes = if encoded.len() >= keys::LARGE_CHANGE_BYTES {
            tree::LARGE_CHANGES
        } else {
            tree::CHANGES
        };
        writes.insert(changes, keys::id(revision).to_vec(), encoded);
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

fn check_finite(entity: Entity, field: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::NonFinite {
            entity,
            field: field.to_owned(),
        })
    }
}

fn check_text(entity: Entity, field: &str, text: &str) -> Result<()> {
    if text.len() > MAX_TEXT_BYTES {
        return Err(Error::TooLong {
            entity,
            field: field.to_owned(),
            len: text.len(),
            max: MAX_TEXT_BYTES,
        });
    }
    Ok(())
}

/// The checks of a node that need nothing but the node.
fn check_node_fields(node: &Node) -> Result<()> {
    let entity = Entity::Node(node.id);
    if node.id.0 == 0 {
        return Err(Error::ReservedId { entity });
    }
    if node.name.is_empty() {
        return Err(Error::EmptyName { node_id: node.id });
    }
    check_text(entity, "name", &node.name)?;
    check_text(entity, "class", &node.class)?;
    for (axis, value) in node.position.iter().enumerate() {
        check_finite(entity, &format!("position[{axis}]"), *value)?;
    }
    if let LayerFields::Pose { yaw_rad } = node.fields {
        check_finite(entity, "yaw_rad", yaw_rad)?;
    }
    for (key, value) in &node.attributes {
        check_text(entity, "attributes key", key)?;
        match value {
            AttrValue::Float(value) => check_finite(entity, &format!("attributes.{key}"), *value)?,
            AttrValue::Vector(values) => {
                for (index, value) in values.iter().enumerate() {
                    check_finite(entity, &format!("attributes.{key}[{index}]"), *value)?;
                }
            }
            AttrValue::Text(text) => check_text(entity, &format!("attributes.{key}"), text)?,
            AttrValue::Bool(_) | AttrValue::Int(_) => {}
        }
    }
    match (node.layer(), node.parent) {
        (Layer::Target, Some(parent_id)) => Err(Error::UnexpectedParent {
            node_id: node.id,
            parent_id,
        }),
        (Layer::Level | Layer::Pose | Layer::Feature, None) => Err(Error::MissingParent {
            node_id: node.id,
            parent_id: None,
        }),
        (Layer::Target, None) | (Layer::Level | Layer::Pose | Layer::Feature, Some(_)) => Ok(()),
    }
}

/// The checks of an edge that need nothing but the edge.
fn check_edge_fields(edge: &Edge) -> Result<()> {
    let entity = Entity::Edge(edge.id);
    if edge.id.0 == 0 {
        return Err(Error::ReservedId { entity });
    }
    if edge.src == edge.dst {
        return Err(Error::SelfLoop {
            edge_id: edge.id,
            node_id: edge.src,
        });
    }
    let non_negative = |field: &'static str, value: f64| -> Result<()> {
        check_finite(entity, field, value)?;
        if value < 0.0 {
            return Err(Error::Negative {
                edge_id: edge.id,
                field,
                value,
            });
        }
        Ok(())
    };
    match &edge.relation {
        Relation::Symbolic { kind } => {
            if let spade_model::SymbolicKind::Custom(name) = kind {
                check_text(entity, "kind", name)?;
            }
            Ok(())
        }
        Relation::Traversable { cost, .. } => non_negative("cost", *cost),
        Relation::Observational {
            confidence,
            distance,
        } => {
            check_finite(entity, "confidence", *confidence)?;
            if !(0.0..=1.0).contains(confidence) {
                return Err(Error::ConfidenceOutOfRange {
                    edge_id: edge.id,
                    value: *confidence,
                });
            }
            non_negative("distance", *distance)
        }
    }
}
