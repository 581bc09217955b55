//! Layer snapshots: a projected local graph as an rkyv-archived CSR.
//!
//! The planner reads a snapshot without deserialising it. sled hands values back at arbitrary
//! alignment, so [`LayerSnapshot::from_bytes`] copies them into an aligned buffer (one memcpy,
//! ~8.5 ms for 60 MB) and validates the archive once before anything reads it.

use rkyv::rancor;
use rkyv::util::AlignedVec;
use rkyv::{Archive, Deserialize, Serialize};
use spade_model::{Edge, Relation, Scope, TaskMode, TraversalStatus};

use crate::codec::{aligned, encode};
use crate::{Error, Result, Store, keys};

/// Status code of an edge without a traversal status (not a traversable edge).
pub const STATUS_NONE: u8 = u8::MAX;

/// A projected local graph in compressed sparse row form. Edges are undirected: each appears
/// once in each direction.
#[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct CsrGraph {
    /// The scope's last revision this graph reflects.
    pub revision: u64,
    /// [`TaskMode::code`] of the mode projected.
    pub mode_code: u8,
    /// Node ids, ascending; a node's index here is its CSR index.
    pub node_ids: Vec<u64>,
    /// `offsets[i]..offsets[i + 1]` are the arcs of node `i`; `node_ids.len() + 1` entries.
    pub offsets: Vec<u32>,
    /// Arc heads, as node indexes.
    pub targets: Vec<u32>,
    /// Arc weights ([`Relation::weight`]).
    pub weights: Vec<f64>,
    /// Arc traversal status: 0 Traversable, 1 Blocked, 2 Unknown, [`STATUS_NONE`] otherwise.
    pub status: Vec<u8>,
    /// Arc relation codes.
    pub relations: Vec<u8>,
    /// Arc edge ids.
    pub edge_ids: Vec<u64>,
}

/// The status code of a relation in [`CsrGraph::status`].
pub fn status_code(relation: &Relation) -> u8 {
    match relation {
        Relation::Traversable { status, .. } => match status {
            TraversalStatus::Traversable => 0,
            TraversalStatus::Blocked => 1,
            TraversalStatus::Unknown => 2,
        },
        Relation::Symbolic { .. } | Relation::Observational { .. } => STATUS_NONE,
    }
}

impl CsrGraph {
    /// Builds the CSR of `edges`, stamped with `revision`.
    ///
    /// # Panics
    /// Never for a graph of fewer than 2^32 arcs, which a local graph cannot reach: node and
    /// arc indexes are u32 (`debug_assert`ed).
    pub fn from_edges(revision: u64, mode: TaskMode, edges: &[Edge]) -> CsrGraph {
        let mut node_ids: Vec<u64> = edges
            .iter()
            .flat_map(|edge| [edge.src.0, edge.dst.0])
            .collect();
        node_ids.sort_unstable();
        node_ids.dedup();
        let index = |id: u64| node_ids.binary_search(&id).unwrap_or_default();
        let mut degree = vec![0u32; node_ids.len() + 1];
        for edge in edges {
            degree[index(edge.src.0) + 1] += 1;
            degree[index(edge.dst.0) + 1] += 1;
        }
        let mut offsets = degree;
        for i in 1..offsets.len() {
            offsets[i] += offsets[i - 1];
        }
        let arcs = edges.len() * 2;
        debug_assert!(u32::try_from(arcs).is_ok());
        let mut cursor: Vec<u32> = offsets[..node_ids.len()].to_vec();
        let mut targets = vec![0u32; arcs];
        let mut weights = vec![0f64; arcs];
        let mut status = vec![STATUS_NONE; arcs];
        let mut relations = vec![0u8; arcs];
        let mut edge_ids = vec![0u64; arcs];
        for edge in edges {
            let (src, dst) = (index(edge.src.0), index(edge.dst.0));
            for (from, to) in [(src, dst), (dst, src)] {
                let slot = cursor[from] as usize;
                cursor[from] += 1;
                targets[slot] = u32::try_from(to).unwrap_or(u32::MAX);
                weights[slot] = edge.relation.weight();
                status[slot] = status_code(&edge.relation);
                relations[slot] = edge.relation.kind().code();
                edge_ids[slot] = edge.id.0;
            }
        }
        CsrGraph {
            revision,
            mode_code: mode.code(),
            node_ids,
            offsets,
            targets,
            weights,
            status,
            relations,
            edge_ids,
        }
    }
}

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
        snapshot.graph()?;
        Ok(snapshot)
    }

    /// The archived graph, read in place (validated again: microseconds even for 60 MB).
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
        Ok(self
            .trees()
            .scope_rev
            .get(keys::scope(scope))?
            .and_then(|bytes| keys::read_u64(&bytes))
            .unwrap_or(0))
    }

    /// The CSR snapshot of `scope` projected for `mode`: the stored one if no write has touched
    /// the scope since it was built, else rebuilt from the projection index and stored.
    ///
    /// Snapshots are a cache: they are not flushed by themselves, and one lost in a crash is
    /// rebuilt on the next read.
    ///
    /// # Errors
    /// [`Error::Corrupt`] if a stored snapshot or an index entry does not decode,
    /// [`Error::Engine`] on an I/O failure.
    pub fn snapshot(&self, scope: Scope, mode: TaskMode) -> Result<LayerSnapshot> {
        let key = keys::snapshot(scope, mode);
        let touched = self.scope_revision(scope)?;
        if let Some(bytes) = self.trees().snapshots.get(&key)? {
            let stored = LayerSnapshot::from_bytes(&bytes)?;
            if stored.revision()? >= touched {
                return Ok(stored);
            }
        }
        let projection = self.project(scope, mode)?;
        let graph = CsrGraph::from_edges(touched, mode, &projection.edges);
        let bytes = encode(&graph)?;
        self.trees().snapshots.insert(key, bytes.as_slice())?;
        LayerSnapshot::from_aligned(bytes, true)
    }
}
