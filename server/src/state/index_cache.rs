//! The planner's index of the map's nodes, kept current with the store's node changes.
//!
//! The store tells the cache of every batch that changes nodes, in commit order
//! ([`spade_storage::Store::on_node_changes`]); the next plan brings the index up to date. A
//! batch that changed only poses and features (a mapping session adding what it saw) is applied
//! to the index before it ([`PoseIndex::with_node_changes`]: the map's k-d trees shared, the
//! changed poses beside them, the touched levels and feature classes copied); a batch that
//! changed a level or a target rebuilds it from the store, as does a delta grown too large.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError, RwLock};

use spade_model::Node;
use spade_planner::{PlanError, PoseIndex};
use spade_storage::NodeChange;

/// Pose and feature changes kept for the next plan past this many nodes make it rebuild instead: a bulk
/// load would otherwise be held twice, as the change records and in the queue.
const MAX_QUEUED_NODES: usize = 100_000;

/// A node's change: its value before and after (`None`: absent).
type Change = (Option<Node>, Option<Node>);

/// The index and the node generation it reflects.
struct IndexEntry {
    generation: u64,
    index: Arc<PoseIndex>,
}

/// What the store's commits changed since the index was last brought up to date.
#[derive(Default)]
struct Queue {
    /// Bumped by every commit that changed nodes.
    generation: u64,
    /// The pose and feature changes of those commits, in commit order (before, after)...
    changes: Vec<Change>,
    /// ...unless one changed another layer or there were too many: then the index is rebuilt.
    rebuild: bool,
}

/// The commits' node changes, shared with the store's listener.
#[derive(Default)]
pub(crate) struct NodeChanges {
    queue: Mutex<Queue>,
    /// The queue's generation, readable without its lock.
    generation: AtomicU64,
}

impl NodeChanges {
    /// Notes a commit's node changes (the store's listener: under its writer lock, in commit
    /// order).
    pub fn committed(&self, changes: &[NodeChange]) {
        let mut queue = self.queue.lock().unwrap_or_else(PoisonError::into_inner);
        queue.generation += 1;
        let patchable = |node: &Option<Node>| {
            node.as_ref().is_none_or(|node| {
                matches!(
                    node.layer(),
                    spade_model::Layer::Feature | spade_model::Layer::Pose
                )
            })
        };
        if !queue.rebuild
            && queue.changes.len() + changes.len() <= MAX_QUEUED_NODES
            && changes
                .iter()
                .all(|change| patchable(&change.before) && patchable(&change.after))
        {
            queue.changes.extend(
                changes
                    .iter()
                    .map(|change| (change.before.clone(), change.after.clone())),
            );
        } else {
            queue.rebuild = true;
            queue.changes = Vec::new();
        }
        self.generation.store(queue.generation, Ordering::SeqCst);
    }

    /// Marks the index stale without changes to apply: it is rebuilt.
    pub fn rebuild(&self) {
        let mut queue = self.queue.lock().unwrap_or_else(PoisonError::into_inner);
        queue.generation += 1;
        queue.rebuild = true;
        queue.changes = Vec::new();
        self.generation.store(queue.generation, Ordering::SeqCst);
    }

    /// The queue's contents and generation, leaving it empty.
    fn take(&self) -> (u64, Option<Vec<Change>>) {
        let mut queue = self.queue.lock().unwrap_or_else(PoisonError::into_inner);
        let changes = std::mem::take(&mut queue.changes);
        let rebuild = std::mem::take(&mut queue.rebuild);
        (queue.generation, (!rebuild).then_some(changes))
    }
}

/// The current index, and what it takes to know whether it still is.
pub(crate) struct IndexCache {
    changes: Arc<NodeChanges>,
    entry: RwLock<Arc<IndexEntry>>,
    /// Held while the index is brought up to date, so that concurrent plans wait for one update.
    updating: Mutex<()>,
    /// Updates so far: feature changes applied, and rebuilds.
    patched: AtomicU64,
    rebuilt: AtomicU64,
}

impl IndexCache {
    /// The cache of `index`, read after the store's listener started filling `changes`.
    pub fn new(index: PoseIndex, changes: Arc<NodeChanges>) -> IndexCache {
        IndexCache {
            changes,
            // Generation 0: changes committed while `index` was read (queued since the listener
            // was installed, before it) are applied again by the first plan, which leaves what
            // the index already holds as it is.
            entry: RwLock::new(Arc::new(IndexEntry {
                generation: 0,
                index: Arc::new(index),
            })),
            updating: Mutex::new(()),
            patched: AtomicU64::new(0),
            rebuilt: AtomicU64::new(0),
        }
    }

    /// Records that nodes changed in a way the cache was not told of: the next
    /// [`IndexCache::get`] rebuilds the index.
    pub fn nodes_changed(&self) {
        self.changes.rebuild();
    }

    /// The index of the current nodes, or `None` if nodes changed since it was brought up to
    /// date.
    pub fn current(&self) -> Option<Arc<PoseIndex>> {
        self.current_at(self.changes.generation.load(Ordering::SeqCst))
    }

    /// The index of the current nodes: brought up to date first if a batch changed nodes since
    /// (the feature changes applied, or the index rebuilt by `build`; one update however many
    /// plans ask at once).
    ///
    /// # Errors
    /// As `build`.
    pub fn get(
        &self,
        build: impl FnOnce() -> Result<PoseIndex, PlanError>,
    ) -> Result<Arc<PoseIndex>, PlanError> {
        if let Some(index) = self.current() {
            crate::telemetry::cache("pose_index", "hit");
            return Ok(index);
        }
        let _updating = self.updating.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(index) = self.current() {
            return Ok(index);
        }
        let (generation, changes) = self.changes.take();
        let before = self.entry().index.clone();
        let patched = changes.and_then(|changes| {
            before.with_node_changes(
                changes
                    .iter()
                    .map(|(before, after)| (before.as_ref(), after.as_ref())),
            )
        });
        // A rebuild reads the store as it is now, past `generation` maybe: the changes queued
        // meanwhile are applied to it again next time, which leaves it as it is (each sets its
        // feature to its state after).
        let (index, outcome, count) = match patched {
            Some(index) => (index, "patched", &self.patched),
            None => match build() {
                Ok(index) => (index, "rebuilt", &self.rebuilt),
                Err(error) => {
                    // The changes taken are not in the index: the next plan must rebuild it.
                    self.changes.rebuild();
                    return Err(error);
                }
            },
        };
        count.fetch_add(1, Ordering::Relaxed);
        let index = Arc::new(index);
        *self.entry.write().unwrap_or_else(PoisonError::into_inner) = Arc::new(IndexEntry {
            generation,
            index: index.clone(),
        });
        tracing::debug!(generation, outcome, "pose index brought up to date");
        crate::telemetry::cache("pose_index", outcome);
        Ok(index)
    }

    /// How many times the index was brought up to date by applying feature changes, and by
    /// a rebuild.
    pub fn updates(&self) -> (u64, u64) {
        (
            self.patched.load(Ordering::Relaxed),
            self.rebuilt.load(Ordering::Relaxed),
        )
    }

    fn entry(&self) -> Arc<IndexEntry> {
        self.entry
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    fn current_at(&self, wanted: u64) -> Option<Arc<PoseIndex>> {
        let entry = self.entry();
        (entry.generation == wanted).then(|| entry.index.clone())
    }
}
