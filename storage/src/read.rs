//! Reads: records by id, the indexes, projections of a scope for a task mode, the change
//! log and the counters. (Layer snapshots and local graphs are in `snapshot`.)

use spade_model::{Edge, EdgeId, Node, NodeId, Scope, TaskMode};

use crate::codec::decode;
use crate::keys::{self, meta};
use crate::{ChangeRecord, Counts, Result, Store, corrupt};

/// The edges of one scope for one task mode.
#[derive(Debug, Clone, PartialEq)]
pub struct Projection {
    /// The scope.
    pub scope: Scope,
    /// The mode.
    pub mode: TaskMode,
    /// The edges, by relation code, then id.
    pub edges: Vec<Edge>,
    /// Index entries read to produce them.
    pub entries_read: u64,
}

impl Store {
    /// The last committed revision; 0 for an empty store.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure, [`crate::Error::Corrupt`] for a damaged counter.
    pub fn revision(&self) -> Result<u64> {
        match self.trees.meta.get(meta::REVISION)? {
            None => Ok(0),
            Some(bytes) => keys::read_u64(&bytes)
                .filter(|_| bytes.len() == 8)
                .ok_or_else(|| corrupt("meta.revision", "not 8 bytes")),
        }
    }

    /// Node and edge counts, as kept by the batches.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure, [`crate::Error::Corrupt`] for damaged counters.
    pub fn counts(&self) -> Result<Counts> {
        match self.trees.meta.get(meta::COUNTS)? {
            None => Ok(Counts::default()),
            Some(bytes) => {
                Counts::from_bytes(&bytes).ok_or_else(|| corrupt("meta.counts", "not 7 x u64"))
            }
        }
    }

    /// A node by id.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure, [`crate::Error::Corrupt`] if the value does
    /// not decode.
    pub fn node(&self, node_id: NodeId) -> Result<Option<Node>> {
        self.trees
            .nodes
            .get(keys::id(node_id.0))?
            .map(|bytes| decode(&bytes, &|| format!("node {node_id}")))
            .transpose()
    }

    /// An edge by id.
    ///
    /// # Errors
    /// As [`Store::node`].
    pub fn edge(&self, edge_id: EdgeId) -> Result<Option<Edge>> {
        self.trees
            .edges
            .get(keys::id(edge_id.0))?
            .map(|bytes| decode(&bytes, &|| format!("edge {edge_id}")))
            .transpose()
    }

    /// Every node, by id.
    pub fn nodes(&self) -> impl Iterator<Item = Result<Node>> + use<> {
        self.trees.nodes.iter().map(|entry| {
            let (key, value) = entry?;
            decode(&value, &|| format!("node key {key:?}"))
        })
    }

    /// The nodes with an id greater than `after`, by id: a page of a listing starts here.
    pub fn nodes_after(&self, after: NodeId) -> impl Iterator<Item = Result<Node>> + use<> {
        let start = after.0.checked_add(1).map(keys::id);
        let range = match start {
            Some(start) => self.trees.nodes.range(start..),
            // Nothing comes after u64::MAX: an empty range.
            None => self
                .trees
                .nodes
                .range(keys::id(u64::MAX)..keys::id(u64::MAX)),
        };
        range.map(|entry| {
            let (key, value) = entry?;
            decode(&value, &|| format!("node key {key:?}"))
        })
    }

    /// Every edge, by id.
    pub fn edges(&self) -> impl Iterator<Item = Result<Edge>> + use<> {
        self.trees.edges.iter().map(|entry| {
            let (key, value) = entry?;
            decode(&value, &|| format!("edge key {key:?}"))
        })
    }

    /// The members of a local graph (the Targets for [`Scope::Global`]), by id. A
    /// [`Scope::Between`] has no members of its own.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure, [`crate::Error::Corrupt`] for a damaged
    /// index key.
    pub fn children(&self, scope: Scope) -> Result<Vec<NodeId>> {
        self.trees
            .children
            .scan_prefix(keys::scope(scope))
            .keys()
            .map(|key| {
                let key = key?;
                keys::read_tail_u64(&key)
                    .map(NodeId)
                    .ok_or_else(|| corrupt("children index", "short key"))
            })
            .collect()
    }

    /// The member of `scope` named `name`.
    ///
    /// # Errors
    /// As [`Store::children`].
    pub fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>> {
        match self.trees.names.get(keys::name(scope, name))? {
            None => Ok(None),
            Some(value) => keys::read_u64(&value)
                .map(|id| Some(NodeId(id)))
                .ok_or_else(|| corrupt("names index", "short value")),
        }
    }

    /// The nodes of a semantic class, by id.
    ///
    /// # Errors
    /// As [`Store::children`].
    pub fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>> {
        let prefix = keys::class_prefix(class);
        self.trees
            .classes
            .scan_prefix(&prefix)
            .keys()
            .map(|key| {
                let key = key?;
                keys::read_tail_u64(&key)
                    .filter(|_| key.len() == prefix.len() + 8)
                    .map(NodeId)
                    .ok_or_else(|| corrupt("classes index", "bad key"))
            })
            .collect()
    }

    /// The edges touching a node, by id.
    ///
    /// # Errors
    /// As [`Store::children`].
    pub fn edges_of(&self, node_id: NodeId) -> Result<Vec<EdgeId>> {
        self.trees
            .incidence
            .scan_prefix(keys::id(node_id.0))
            .keys()
            .map(|key| {
                let key = key?;
                keys::read_tail_u64(&key)
                    .map(EdgeId)
                    .ok_or_else(|| corrupt("incidence index", "short key"))
            })
            .collect()
    }

    /// The edges of `scope` that `mode` needs: one prefix scan of the projection index per
    /// relation of the mode. Edges of other relations are never read.
    ///
    /// # Errors
    /// As [`Store::node`].
    pub fn project(&self, scope: Scope, mode: TaskMode) -> Result<Projection> {
        let _shared = self.lock_shared();
        Ok(self
            .scan_consistent(scope, || self.project_scan(scope, mode))?
            .0)
    }

    /// One prefix scan per relation of `mode`, without consistency or locking.
    pub(crate) fn project_scan(&self, scope: Scope, mode: TaskMode) -> Result<Projection> {
        let mut edges = Vec::new();
        let mut entries_read = 0;
        for &relation in mode.relations() {
            for entry in self
                .trees
                .projection
                .scan_prefix(keys::projection_prefix(scope, relation))
            {
                let (_, value) = entry?;
                entries_read += 1;
                edges.push(decode(&value, &|| format!("projection entry in {scope}"))?);
            }
        }
        Ok(Projection {
            scope,
            mode,
            edges,
            entries_read,
        })
    }

    /// The same edges as [`Store::project`], found the way a store without a projection index
    /// must: by reading every edge of the scope and filtering by relation. This is the
    /// baseline the projection index is measured against.
    ///
    /// # Errors
    /// As [`Store::node`].
    pub fn project_by_filter(&self, scope: Scope, mode: TaskMode) -> Result<Projection> {
        let _shared = self.lock_shared();
        Ok(self
            .scan_consistent(scope, || self.filter_scan(scope, mode))?
            .0)
    }

    fn filter_scan(&self, scope: Scope, mode: TaskMode) -> Result<Projection> {
        let relations = mode.relations();
        let mut edges = Vec::new();
        let mut entries_read = 0;
        for entry in self.trees.projection.scan_prefix(keys::scope(scope)) {
            let (_, value) = entry?;
            entries_read += 1;
            let edge: Edge = decode(&value, &|| format!("projection entry in {scope}"))?;
            if relations.contains(&edge.relation.kind()) {
                edges.push(edge);
            }
        }
        edges.sort_by_key(|edge| (edge.relation.kind().code(), edge.id));
        Ok(Projection {
            scope,
            mode,
            edges,
            entries_read,
        })
    }

    /// Number of edges `mode` projects in `scope`, counting index keys only.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure.
    pub fn projected_count(&self, scope: Scope, mode: TaskMode) -> Result<u64> {
        let mut count = 0;
        for &relation in mode.relations() {
            for key in self
                .trees
                .projection
                .scan_prefix(keys::projection_prefix(scope, relation))
                .keys()
            {
                key?;
                count += 1;
            }
        }
        Ok(count)
    }

    /// The change record of one revision.
    ///
    /// # Errors
    /// As [`Store::node`].
    pub fn change(&self, revision: u64) -> Result<Option<ChangeRecord>> {
        let key = keys::id(revision);
        let bytes = match self.trees.changes.get(key)? {
            Some(bytes) => bytes,
            None => match self.trees.large_changes.get(key)? {
                Some(bytes) => bytes,
                None => return Ok(None),
            },
        };
        decode(&bytes, &|| format!("change record {revision}")).map(Some)
    }
    /// Runs `scan` of `scope` until no batch touched the scope while it ran, and returns what it
    /// read with the scope's revision. A scan is many reads: without this, one that overlaps a
    /// commit could see part of a batch. After a few tries it waits for writers instead.
    pub(crate) fn scan_consistent<T>(
        &self,
        scope: Scope,
        mut scan: impl FnMut() -> Result<T>,
    ) -> Result<(T, u64)> {
        const OPTIMISTIC_TRIES: usize = 8;
        for _ in 0..OPTIMISTIC_TRIES {
            let before = self.scope_revision(scope)?;
            let value = scan()?;
            if self.scope_revision(scope)? == before {
                return Ok((value, before));
            }
        }
        let _writer = self.lock_writer();
        let revision = self.scope_revision(scope)?;
        Ok((scan()?, revision))
    }
}
