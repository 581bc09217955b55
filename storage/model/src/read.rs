//! The read interface planners work over, and the status write that navigation makes. The store
//! implements them on disk; planners' tests implement them in memory. They are synchronous and
//! pure of any storage engine type.

use std::collections::{BTreeSet, HashMap};
use std::sync::Arc;

use crate::{CsrGraph, Edge, EdgeId, Node, NodeId, Scope, TaskMode, TraversalStatus};

/// What changed in a scene after a revision ([`SceneRead::changes_since`]): enough for a cache
/// of data derived from local graphs (the planner's overlay) to update only what a change
/// touched.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SceneChanges {
    /// The revision the changes run up to.
    pub revision: u64,
    /// The scopes of every edge added, removed or changed, its scope before and after. Sorted,
    /// without repeats.
    pub edge_scopes: Vec<Scope>,
    /// The scope every node added, removed or changed is a member of ([`Node::member_of`]),
    /// before and after: `Within(parent)`, or `Global` for a target. Sorted, without repeats.
    pub member_scopes: Vec<Scope>,
}

impl SceneChanges {
    /// The changes of several revisions as one, up to `revision`.
    pub fn merged(revision: u64, parts: impl IntoIterator<Item = SceneChanges>) -> SceneChanges {
        let mut edge_scopes = BTreeSet::new();
        let mut member_scopes = BTreeSet::new();
        for part in parts {
            edge_scopes.extend(part.edge_scopes);
            member_scopes.extend(part.member_scopes);
        }
        SceneChanges {
            revision,
            edge_scopes: edge_scopes.into_iter().collect(),
            member_scopes: member_scopes.into_iter().collect(),
        }
    }
}

/// Read access to a 3DLSG.
///
/// Lists are sorted by id. `local_graph` is the hot call of planning: implementations are
/// expected to cache the CSR per (scope, mode) and revision, so that repeated queries over an
/// unchanged local graph cost a map lookup.
pub trait SceneRead {
    /// What a read can fail with.
    type Error: std::error::Error + Send + Sync + 'static;

    /// A node by id.
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn node(&self, node_id: NodeId) -> Result<Option<Node>, Self::Error>;

    /// The members of a local graph (the Targets for [`Scope::Global`]), by id.
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn children(&self, scope: Scope) -> Result<Vec<NodeId>, Self::Error>;

    /// The member of `scope` with this exact name.
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>, Self::Error>;

    /// The nodes of a semantic class, by id.
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>, Self::Error>;

    /// The CSR of `scope` projected for `mode`: only the relations the mode names.
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<Arc<CsrGraph>, Self::Error>;

    /// Calls `visit` for every node, by id (index building: k-d trees, name tables).
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn for_each_node(&self, visit: &mut dyn FnMut(&Node)) -> Result<(), Self::Error>;

    /// Calls `visit` for every edge of every relation, by id (the flat baselines, which plan on
    /// the original multi-domain graph).
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn for_each_edge(&self, visit: &mut dyn FnMut(&Edge)) -> Result<(), Self::Error>;

    /// The scene's revision: it moves whenever a node, an edge or an edge's status changes, so
    /// that whatever was built from an older revision (a flat baseline's graph) can tell it is
    /// stale. The store answers its last committed revision.
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn revision(&self) -> Result<u64, Self::Error>;

    /// What changed after `revision` up to the current revision, or `None` when the scene
    /// cannot say (its history does not reach back so far): then whoever asked rebuilds what
    /// it derived. By default a scene cannot say.
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn changes_since(&self, revision: u64) -> Result<Option<SceneChanges>, Self::Error> {
        let _ = revision;
        Ok(None)
    }

    /// Every crossing scope ([`Scope::Between`]) that holds an edge of `mode`'s relations,
    /// sorted: the level-to-level and target-to-target crossings a planner's overlay is built
    /// from. By default found by reading every node and every edge once; a store answers from
    /// its index.
    ///
    /// # Errors
    /// If the graph cannot be read.
    fn crossing_scopes(&self, mode: TaskMode) -> Result<Vec<Scope>, Self::Error> {
        let mut parents: HashMap<NodeId, Option<NodeId>> = HashMap::new();
        self.for_each_node(&mut |node| {
            parents.insert(node.id, node.parent);
        })?;
        let parent_of = |node: NodeId| parents.get(&node).copied().flatten();
        let relations = mode.relations();
        let mut scopes = BTreeSet::new();
        self.for_each_edge(&mut |edge| {
            if !relations.contains(&edge.relation.kind()) {
                return;
            }
            let scope = Scope::of_edge(
                &Scope::ancestry(edge.src, parent_of),
                &Scope::ancestry(edge.dst, parent_of),
            );
            if let Some(scope @ Scope::Between(..)) = scope {
                scopes.insert(scope);
            }
        })?;
        Ok(scopes.into_iter().collect())
    }
}

/// Durable writes of traversal status: how an obstruction report reaches the graph.
///
/// Each call is one versioned write that keeps its reason (the store's change record, a memory
/// scene's log), so that a Blocked edge can be attributed to what blocked it. Setting
/// [`TraversalStatus::Traversable`] again clears an obstruction; the edge is planned over again.
///
/// Writes have their own error type: a scene whose reads cannot fail (in memory) can still
/// refuse a write to an edge it does not hold.
pub trait SceneWrite: SceneRead {
    /// What a write can fail with.
    type WriteError: std::error::Error + Send + Sync + 'static;

    /// Sets the status of the traversable edge `edge_id`, saying why, and returns the revision
    /// the write created (the current one if the edge already had that status).
    ///
    /// # Errors
    /// If the edge does not exist, is not a traversable edge, or the write fails.
    fn set_edge_status(
        &mut self,
        edge_id: EdgeId,
        status: TraversalStatus,
        reason: &str,
    ) -> Result<u64, Self::WriteError> {
        self.set_edge_statuses(&[StatusWrite {
            edge_id,
            status,
            reason,
        }])
    }

    /// Sets the statuses of several traversable edges in one versioned write, all or nothing,
    /// each with its own reason, and returns the revision the write created (the current one
    /// if every edge already had its status). On a store it is one committed, flushed batch:
    /// one revision, one change record whose reason keeps every edge's reason by edge id. A
    /// decision that blocks two edges at once (a pose edge and the Target-Target edge it
    /// takes down) pays one durable write instead of two.
    ///
    /// # Errors
    /// As [`SceneWrite::set_edge_status`] for any of the edges; then nothing is written.
    fn set_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> Result<u64, Self::WriteError>;

    /// As [`SceneWrite::set_edge_statuses`], but may return once the write is committed, before
    /// it is durable: every read sees it at once, and it is durable once
    /// [`SceneWrite::wait_flushed`] with the revision returned has returned. A caller does the
    /// work that needs the new statuses (the replan) in between, while a store flushes on
    /// another thread, and says the write is durable only after the wait. By default the two
    /// are one: the write is durable when this returns.
    ///
    /// # Errors
    /// As [`SceneWrite::set_edge_statuses`], but for a store's flush, which
    /// [`SceneWrite::wait_flushed`] returns.
    fn commit_edge_statuses(
        &mut self,
        writes: &[StatusWrite<'_>],
    ) -> Result<u64, Self::WriteError> {
        self.set_edge_statuses(writes)
    }

    /// Waits until the write [`SceneWrite::commit_edge_statuses`] returned `revision` for is
    /// durable (at once by default).
    ///
    /// # Errors
    /// If the flush meant to make it durable failed.
    fn wait_flushed(&mut self, revision: u64) -> Result<(), Self::WriteError> {
        let _ = revision;
        Ok(())
    }
}

/// One edge's part of a [`SceneWrite::set_edge_statuses`] write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StatusWrite<'a> {
    /// The traversable edge.
    pub edge_id: EdgeId,
    /// Its new status.
    pub status: TraversalStatus,
    /// Why.
    pub reason: &'a str,
}
