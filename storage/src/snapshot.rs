//! Layer snapshots: a projected local graph as an rkyv-archived CSR.
//!
//! The planner reads a snapshot without deserialising it. sled hands values back at arbitrary
//! alignment, so [`LayerSnapshot::from_bytes`] copies them into an aligned buffer (one memcpy)
//! and validates the archive once before anything reads it.

use std::sync::atomic::{AtomicU64, Ordering};

use rkyv::rancor;
use rkyv::util::AlignedVec;
use spade_model::{ArchivedCsrGraph, CsrGraph, Scope, TaskMode};

use crate::codec::{aligned, encode};
use crate::{CachedGraph, Error, Result, Store, keys};

/// A validated, aligned archive of a [`CsrGraph`], read in place.
pub struct LayerSnapshot {
    bytes: AlignedVec,
    rebuilt: bool,
}

impl LayerSnapshot {
    /// Takes the bytes of an archived [`CsrGraph`] at any alignment (as sled returns them):
    /// copies them into an aligned buffer and validates the archive.
    ///
    /// # Errors
    /// [`Error::Corrupt`] if the bytes are not a valid archive.
    pub fn from_bytes(bytes: &[u8]) -> Result<LayerSnapshot> {
        LayerSnapshot::from_aligned(aligned(bytes), false)
    }

    fn from_aligned(bytes: AlignedVec, rebuilt: bool) -> Result<LayerSnapshot> {
        let snapshot = LayerSnapshot { bytes, rebuilt };
        let graph = snapshot.graph()?;
        // bytecheck proves the archive is memory-safe to read; this proves it is a CSR, so that
        // a planner indexing by its offsets and heads stays in bounds.
        let problem = spade_model::csr_shape_problem(
            graph.node_ids.len(),
            graph.offsets.iter().map(|offset| offset.to_native()),
            graph.targets.iter().map(|head| head.to_native()),
            [
                graph.weights.len(),
                graph.status.len(),
                graph.relations.len(),
                graph.edge_ids.len(),
            ],
        );
        if let Some(problem) = problem {
            return Err(Error::Corrupt {
                what: "layer snapshot".to_owned(),
                reason: problem,
            });
        }
        Ok(snapshot)
    }

    /// The archived graph, read in place (validated again, which copies nothing).
    ///
    /// # Errors
    /// [`Error::Corrupt`] if the archive does not validate.
    pub fn graph(&self) -> Result<&ArchivedCsrGraph> {
        rkyv::access::<ArchivedCsrGraph, rancor::Error>(&self.bytes).map_err(|error| {
            Error::Corrupt {
                what: "layer snapshot".to_owned(),
                reason: error.to_string(),
            }
        })
    }

    /// The revision of its scope the snapshot reflects.
    ///
    /// # Errors
    /// As [`LayerSnapshot::graph`].
    pub fn revision(&self) -> Result<u64> {
        Ok(self.graph()?.revision.to_native())
    }

    /// Whether this read had to rebuild the snapshot (none stored, or a newer revision touched
    /// the scope).
    pub fn was_rebuilt(&self) -> bool {
        self.rebuilt
    }

    /// The archive's bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes
    }
}

impl Store {
    /// The last revision that touched the edges of `scope`; 0 if none did.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn scope_revision(&self, scope: Scope) -> Result<u64> {
        match self.trees().scope_rev.get(keys::scope(scope))? {
            None => Ok(0),
            Some(bytes) => keys::read_u64(&bytes)
                .filter(|_| bytes.len() == 8)
                .ok_or_else(|| crate::corrupt(&format!("scope_rev of {scope}"), "not 8 bytes")),
        }
    }

    /// The CSR snapshot of `scope` projected for `mode`: the stored one if it was built from
    /// these records' history ([`crate::Lineage`]) and no write has touched the scope since,
    /// else rebuilt from the projection index and stored.
    ///
    /// Snapshots are a cache, kept in the store's cache database: storing one never makes a
    /// write batch's flush longer, and one lost in a crash is rebuilt on the next read.
    ///
    /// # Errors
    /// [`Error::Corrupt`] if a stored snapshot or an index entry does not decode,
    /// [`Error::Engine`] on an I/O failure.
    pub fn snapshot(&self, scope: Scope, mode: TaskMode) -> Result<LayerSnapshot> {
        let _shared = self.lock_shared();
        self.snapshot_shared(scope, mode)
    }

    fn snapshot_shared(&self, scope: Scope, mode: TaskMode) -> Result<LayerSnapshot> {
        let key = keys::snapshot(scope, mode);
        let touched = self.scope_revision(scope)?;
        if let Some(bytes) = self.trees().snapshots.get(&key)?
            && let Some(stored) = self.stored_snapshot(scope, mode, &bytes)?
            // Equal, not at least: a snapshot stamped past its scope's revision was built from
            // records this store no longer has, so it is rebuilt too.
            && stored.revision()? == touched
        {
            crate::metric::cache("snapshot", "hit");
            return Ok(stored);
        }
        crate::metric::cache("snapshot", "built");
        let (projection, touched) =
            self.scan_consistent(scope, || self.project_scan(scope, mode))?;
        let graph = CsrGraph::from_edges(touched, mode, &projection.edges);
        let bytes = encode(&graph)?;
        // Read after the scan: the records it read are of this point of the history or of an
        // earlier one, which every later point of the same history holds too.
        let lineage = self.lineage()?;
        self.trees()
            .snapshots
            .insert(key, keys::cache_value(&lineage, &bytes))?;
        LayerSnapshot::from_aligned(bytes, true)
    }

    /// The stored snapshot `bytes` of `scope` for `mode`, if it was built from these records'
    /// history and is a valid CSR; `None` (logged) for one of another store or history, or a
    /// damaged one.
    fn stored_snapshot(
        &self,
        scope: Scope,
        mode: TaskMode,
        bytes: &[u8],
    ) -> Result<Option<LayerSnapshot>> {
        let what = || format!("snapshot of {scope} for {mode}");
        if bytes.len() < crate::Lineage::BYTES {
            tracing::warn!(%scope, %mode, "stored snapshot is shorter than its stamp; rebuilding it");
            return Ok(None);
        }
        let Some(archive) = self.of_this_lineage(bytes, &what)? else {
            return Ok(None);
        };
        match LayerSnapshot::from_bytes(archive) {
            Ok(stored) => Ok(Some(stored)),
            Err(error) => {
                tracing::warn!(%scope, %mode, %error, "stored snapshot is damaged; rebuilding it");
                crate::metric::cache("snapshot", "damaged");
                Ok(None)
            }
        }
    }
}

impl Store {
    /// The CSR of `scope` for `mode` as an owned graph, from the in-memory cache when no write
    /// has touched the scope since it was loaded, else from [`Store::snapshot`]. A cache hit
    /// costs one revision lookup.
    ///
    /// # Errors
    /// As [`Store::snapshot`].
    pub fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<std::sync::Arc<CsrGraph>> {
        let _shared = self.lock_shared();
        let key = (scope, mode);
        // Read before the scope's revision: a commit after this makes the next call look again.
        let writes = self.writes();
        {
            let cache = self
                .graph_cache()
                .read()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            if let Some(cached) = cache.get(&key) {
                if cached.checked_at.load(Ordering::SeqCst) == writes {
                    return Ok(cached.graph.clone());
                }
                if cached.graph.revision >= self.scope_revision(scope)? {
                    cached.checked_at.store(writes, Ordering::SeqCst);
                    return Ok(cached.graph.clone());
                }
            }
        }
        let snapshot = self.snapshot_shared(scope, mode)?;
        let graph: CsrGraph = rkyv::deserialize::<CsrGraph, rancor::Error>(snapshot.graph()?)
            .map_err(|error| Error::Corrupt {
                what: format!("layer snapshot of {scope}"),
                reason: error.to_string(),
            })?;
        let graph = std::sync::Arc::new(graph);
        self.graph_cache()
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert(
                key,
                CachedGraph {
                    graph: graph.clone(),
                    checked_at: AtomicU64::new(writes),
                },
            );
        Ok(graph)
    }
}

impl spade_model::read::SceneRead for Store {
    type Error = Error;

    fn node(&self, node_id: spade_model::NodeId) -> Result<Option<spade_model::Node>> {
        Store::node(self, node_id)
    }

    fn children(&self, scope: Scope) -> Result<Vec<spade_model::NodeId>> {
        Store::children(self, scope)
    }

    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<spade_model::NodeId>> {
        Store::child_by_name(self, scope, name)
    }

    fn nodes_by_class(&self, class: &str) -> Result<Vec<spade_model::NodeId>> {
        Store::nodes_by_class(self, class)
    }

    fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<std::sync::Arc<CsrGraph>> {
        Store::local_graph(self, scope, mode)
    }

    fn for_each_node(&self, visit: &mut dyn FnMut(&spade_model::Node)) -> Result<()> {
        for node in self.nodes() {
            visit(&node?);
        }
        Ok(())
    }

    fn for_each_edge(&self, visit: &mut dyn FnMut(&spade_model::Edge)) -> Result<()> {
        for edge in self.edges() {
            visit(&edge?);
        }
        Ok(())
    }

    fn revision(&self) -> Result<u64> {
        Store::revision(self)
    }

    fn changes_since(&self, revision: u64) -> Result<Option<spade_model::read::SceneChanges>> {
        Store::changes_since(self, revision)
    }

    fn crossing_scopes(&self, mode: TaskMode) -> Result<Vec<Scope>> {
        Store::crossing_scopes(self, mode)
    }
}
