//! The planner's index of the map's nodes, rebuilt on the first plan after a batch changed nodes.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, RwLock};

use spade_planner::{PlanError, PoseIndex};

/// The index and the node generation it was built at.
struct IndexEntry {
    generation: u64,
    index: Arc<PoseIndex>,
}

/// The current index, and what it takes to know whether it still is.
pub(crate) struct IndexCache {
    /// Bumped after every batch that changed a node: the index is rebuilt on the next plan.
    /// Status writes change no node and keep the index.
    node_generation: AtomicU64,
    entry: RwLock<Arc<IndexEntry>>,
    /// Held while the index is rebuilt, so that concurrent plans wait for one rebuild.
    rebuilding: Mutex<()>,
}

impl IndexCache {
    /// The cache of `index`, current for the nodes as they are.
    pub fn new(index: PoseIndex) -> IndexCache {
        IndexCache {
            node_generation: AtomicU64::new(0),
            entry: RwLock::new(Arc::new(IndexEntry {
                generation: 0,
                index: Arc::new(index),
            })),
            rebuilding: Mutex::new(()),
        }
    }

    /// Records that nodes changed: the next [`IndexCache::get`] rebuilds the index.
    pub fn nodes_changed(&self) {
        self.node_generation.fetch_add(1, Ordering::SeqCst);
    }

    /// The index of the current nodes, or `None` if nodes changed since it was built.
    pub fn current(&self) -> Option<Arc<PoseIndex>> {
        self.current_at(self.node_generation.load(Ordering::SeqCst))
    }

    /// The index of the current nodes, rebuilt first by `build` if a batch changed nodes since it
    /// was built (one rebuild however many plans ask at once).
    ///
    /// # Errors
    /// As `build`.
    pub fn get(
        &self,
        build: impl FnOnce() -> Result<PoseIndex, PlanError>,
    ) -> Result<Arc<PoseIndex>, PlanError> {
        let wanted = self.node_generation.load(Ordering::SeqCst);
        if let Some(index) = self.current_at(wanted) {
            crate::telemetry::cache("pose_index", "hit");
            return Ok(index);
        }
        let _rebuilding = self
            .rebuilding
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let wanted = self.node_generation.load(Ordering::SeqCst);
        if let Some(index) = self.current_at(wanted) {
            return Ok(index);
        }
        let index = Arc::new(build()?);
        let entry = Arc::new(IndexEntry {
            generation: wanted,
            index: index.clone(),
        });
        *self.entry.write().unwrap_or_else(PoisonError::into_inner) = entry;
        tracing::debug!(generation = wanted, "pose index rebuilt");
        crate::telemetry::cache("pose_index", "rebuilt");
        Ok(index)
    }

    fn current_at(&self, wanted: u64) -> Option<Arc<PoseIndex>> {
        let entry = self
            .entry
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        (entry.generation == wanted).then(|| entry.index.clone())
    }
}
