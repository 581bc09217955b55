//! Write batches: what a caller asks to change, and how the store turns it into one atomic
//! set of key writes after validating all of it.
//!
//! The items of a batch apply in order (a later item on the same id wins), and the batch is
//! validated against the state it leaves behind, so references may point forward: a Target may
//! name a transition Level that comes later in the same batch, and a Pose may be inserted before
//! its Level. Deleting what an earlier item deleted (a cascade, say) is a no-op. Only then are the
//! key writes of every tree (primary data, indexes, counters, the change record) derived from
//! the difference between the committed and the staged state.
//!
//! The builder is here; `stage` holds the staged state the items are applied to, `validate`
//! checks the items and the state they leave, and `encode` derives the key writes and the
//! change record from it.

use spade_model::{Edge, EdgeId, Node, NodeId};

use crate::{Result, Store};

mod encode;
mod stage;
mod validate;

pub use encode::{ChangeRecord, EdgeChange, NodeChange};
pub(crate) use encode::{IndexEntry, Prepared, TreeWrites, edge_index_entries, node_index_entries};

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

/// Validates `batch` against the committed state of `store` and derives its writes, as
/// revision `revision`. `None` if the batch changes nothing.
pub(crate) fn prepare(
    store: &Store,
    batch: &WriteBatch,
    revision: u64,
    wall_time_ms: u64,
) -> Result<Option<Prepared>> {
    validate::check_batch_fields(batch)?;
    let mut stage = stage::Stage::new(store);
    for op in &batch.ops {
        stage.apply(op)?;
    }
    stage.validate()?;
    stage.into_writes(batch, revision, wall_time_ms)
}
