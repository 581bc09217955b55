//! The durable SPADE store: one embedded sled database per map.
//!
//! * **Write batches** ([`WriteBatch`]) are validated whole, then committed in one multi-tree
//!   transaction that writes the primary data, every index, the counters and a
//!   [`ChangeRecord`] (with the previous values) under the next revision; then the store is
//!   flushed before [`Store::apply`] returns. Nothing of a refused batch is written.
//! * **Indexes**, written in the same transaction: children by parent, node by (parent,
//!   name), nodes by class, edges by end node, and the **projection index** keyed by
//!   (scope, relation), which makes [`Store::project`] a prefix scan that never reads an edge of
//!   another relation.
//! * **Layer snapshots** ([`Store::snapshot`]): a projected local graph as an rkyv-archived CSR,
//!   stamped with the revision it reflects and rebuilt when a later write touched its scope.
//!   Snapshots and derived data live in the store's cache database, apart from the records, so
//!   that what a read stores never rides on a write batch's flush ([`RawStore`]).
//! * **Derived data** ([`Store::put_derived`], [`Store::get_derived`]): caches of what a reader
//!   computes from the records (the planner's pose index parts, stamped with the
//!   [`Store::nodes_revision`] they reflect, which every batch that changes a node moves; the
//!   exact planner's overlay, stamped with its revision).
//! * **Lineage** ([`Lineage`]): a store id made at creation, and a digest of the history that
//!   each batch extends in its own transaction. Every cache value is stamped with the lineage
//!   of the records it was built from, and is served only to records of that history: a cache
//!   folder of another store, or one left beside records restored from a backup, is rebuilt
//!   from the records, never answered from.
//!
//! Stores are opened through `spade_migrations::open`, which brings an older schema up to
//! date first; [`Store::open`] refuses any store whose schema is not [`SCHEMA_VERSION`].
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use spade_model::{Edge, EdgeId, Node, NodeId, Relation, Scope, TaskMode};
//! use spade_storage::WriteBatch;
//!
//! # let dir = tempfile::tempdir()?;
//! let store = spade_migrations::open(dir.path())?;
//! let mut batch = WriteBatch::new("session-1");
//! batch
//!     .upsert_node(Node::target(NodeId(1), "building-1", "building", [0.0, 0.0, 0.0]))
//!     .upsert_node(Node::target(NodeId(2), "car-1", "car", [30.0, 0.0, 0.0]))
//!     .upsert_edge(Edge::new(EdgeId(1), NodeId(1), NodeId(2), Relation::traversable(30.0)));
//! let commit = store.apply(&batch)?;
//! assert_eq!(commit.revision, 1);
//! let global = store.project(Scope::Global, TaskMode::PathFinding)?;
//! assert_eq!(global.edges.len(), 1);
//! # Ok(()) }
//! ```
//!
//! # Durability and grouping writes
//!
//! Every acknowledged batch has been flushed (sled's `flush`, which uses `sync_file_range`; see
//! sled issue 1452 for what that means on power loss). The one exception is asked for by name:
//! [`Store::apply_unflushed`] returns once the batch is committed and visible, and a background
//! thread flushes it while the writer goes on ([`Store::wait_flushed`] says when it is
//! durable); a navigation replans around a Blocked edge that way, during the flush rather than
//! after it.
//!
//! A flush costs the same whether the batch holds one record or ten thousand, so a mapping
//! session that groups its updates into batches of a few thousand records pays for one flush
//! per batch instead of one per record (the storage suite's ingest rates, BENCHMARKS.md).

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use spade_model::{Scope, TaskMode};

mod batch;
mod changes;
mod check;
pub mod codec;
mod counts;
mod derived;
mod error;
mod flusher;
pub mod keys;
mod lineage;
pub mod metric;
pub mod raw;
mod read;
mod scene;
mod scrub;
mod snapshot;
mod space;
mod write;

pub use batch::{ChangeRecord, EdgeChange, MAX_TEXT_BYTES, NodeChange, Op, WriteBatch};
pub use changes::MAX_CHANGES_READ;
pub use check::{ConsistencyReport, IndexMismatch};
pub use counts::Counts;
pub use error::{Entity, Error, Result};
pub use lineage::{Digest, Lineage, StoreId};
pub use raw::{RawStore, RawTree};
pub use read::Projection;
pub use scene::STATUS_SESSION;
pub use scrub::{Damage, ScrubPace, ScrubReport};
pub use snapshot::LayerSnapshot;
pub use spade_model::{ArchivedCsrGraph, CsrGraph};
pub use write::Commit;

use crate::keys::{meta, tree};

/// The schema version this build reads and writes.
pub const SCHEMA_VERSION: u32 = 7;

/// What `spade stats` prints.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stats {
    /// The store's schema version.
    pub schema_version: u32,
    /// The last committed revision (0 for an empty store).
    pub revision: u64,
    /// Node and edge counts.
    pub counts: Counts,
    /// Edge count of the global graph per task mode, in [`TaskMode::ALL`] order.
    pub projected_global: Vec<(TaskMode, u64)>,
}

/// The trees of a store, opened once.
#[derive(Clone)]
pub(crate) struct Trees {
    pub meta: sled::Tree,
    pub nodes: sled::Tree,
    pub edges: sled::Tree,
    pub children: sled::Tree,
    pub names: sled::Tree,
    pub classes: sled::Tree,
    pub incidence: sled::Tree,
    pub projection: sled::Tree,
    pub scope_rev: sled::Tree,
    pub snapshots: sled::Tree,
    pub changes: sled::Tree,
    pub large_changes: sled::Tree,
    pub lineage: sled::Tree,
    pub derived: sled::Tree,
}

impl Trees {
    /// The record trees from the records database, the caches from the cache database.
    fn open(db: &sled::Db, cache: &sled::Db) -> Result<Trees> {
        Ok(Trees {
            meta: db.open_tree(tree::META)?,
            nodes: db.open_tree(tree::NODES)?,
            edges: db.open_tree(tree::EDGES)?,
            children: db.open_tree(tree::CHILDREN)?,
            names: db.open_tree(tree::NAMES)?,
            classes: db.open_tree(tree::CLASSES)?,
            incidence: db.open_tree(tree::INCIDENCE)?,
            projection: db.open_tree(tree::PROJECTION)?,
            scope_rev: db.open_tree(tree::SCOPE_REV)?,
            snapshots: cache.open_tree(tree::SNAPSHOTS)?,
            changes: db.open_tree(tree::CHANGES)?,
            large_changes: db.open_tree(tree::LARGE_CHANGES)?,
            lineage: db.open_tree(tree::LINEAGE)?,
            derived: cache.open_tree(tree::DERIVED)?,
        })
    }

    /// The record tree of a name in [`keys::tree`] that batches write to.
    fn by_name(&self, name: &str) -> Option<&sled::Tree> {
        Some(match name {
            tree::META => &self.meta,
            tree::NODES => &self.nodes,
            tree::EDGES => &self.edges,
            tree::CHILDREN => &self.children,
            tree::NAMES => &self.names,
            tree::CLASSES => &self.classes,
            tree::INCIDENCE => &self.incidence,
            tree::PROJECTION => &self.projection,
            tree::SCOPE_REV => &self.scope_rev,
            tree::CHANGES => &self.changes,
            tree::LARGE_CHANGES => &self.large_changes,
            tree::LINEAGE => &self.lineage,
            _ => return None,
        })
    }
}

/// An open store, to share behind an `Arc`. Writes are serialised by an internal lock; reads
/// do not take it. Reads of one key see a batch entirely or not at all; projections and
/// snapshots of one scope likewise (they retry a scan that overlapped a commit touching the
/// scope), while listings of several keys (children, classes) may straddle a concurrent
/// commit. sled itself holds reads of the database for the moment a transaction commits: keep
/// batches to thousands of records, not millions, where reads must stay fast.
pub struct Store {
    raw: RawStore,
    trees: Trees,
    /// The store's id, read at open.
    id: StoreId,
    /// Set by the first cache value found of another store or history, which alone is logged
    /// as a warning: one per open, not one per value.
    foreign_warned: std::sync::atomic::AtomicBool,
    writer: Mutex<()>,
    /// Taken shared by projections and snapshots, exclusively by an index rebuild, which
    /// empties and refills the trees they read.
    maintenance: std::sync::RwLock<()>,
    graphs: GraphCache,
    /// Moved after every commit (and index rebuild): a cached local graph checked against its
    /// scope's revision at the current count needs no second look at `scope_rev`.
    writes: AtomicU64,
    /// Started by the first [`Store::apply_unflushed`].
    flusher: std::sync::OnceLock<flusher::Flusher>,
    /// The free space batches must leave on the disk ([`Store::keep_free`]).
    reserve: space::Reserve,
    /// Told of every commit that changed nodes ([`Store::on_node_changes`]).
    node_listener: std::sync::OnceLock<NodeListener>,
}

/// What [`Store::on_node_changes`] is told: a revision and the nodes it changed.
pub type NodeListener = Box<dyn Fn(u64, &[NodeChange]) + Send + Sync>;

/// Owned local graphs by (scope, mode), each stamped with its scope's revision.
type GraphCache = std::sync::RwLock<std::collections::HashMap<(Scope, TaskMode), CachedGraph>>;

/// A cached local graph, and the [`Store::writes`] count at which it was last found current.
///
/// A plan loads tens of local graphs, and a sled lookup of each one's scope revision is a
/// large share of a plan's time (the gRPC suite, BENCHMARKS.md). With no commit since the last
/// check, the scope's revision cannot have moved, and the graph is answered without the lookup.
#[derive(Debug)]
pub(crate) struct CachedGraph {
    pub graph: std::sync::Arc<CsrGraph>,
    pub checked_at: AtomicU64,
}

impl Store {
    /// Opens a store whose schema is already [`SCHEMA_VERSION`]. Use `spade_migrations::open`
    /// to open any store, migrating it first.
    ///
    /// # Errors
    /// [`Error::SchemaOutdated`] / [`Error::SchemaTooNew`] for another schema version,
    /// [`Error::FormatMismatch`] for another value format, [`Error::Corrupt`] without a store
    /// id, [`Error::Engine`] if sled fails.
    pub fn open(path: &Path) -> Result<Store> {
        Store::from_raw(RawStore::open(path)?)
    }

    /// Wraps a store opened at the byte level, once its schema is current.
    ///
    /// One `Store` per open store: its cached local graphs follow the commits made through it
    /// (a second `Store` over a clone of the same [`RawStore`] would not see the first one's
    /// commits in its cache), and writes made through [`Store::raw`] bypass it.
    ///
    /// # Errors
    /// As [`Store::open`].
    pub fn from_raw(raw: RawStore) -> Result<Store> {
        match raw.schema_version()?.unwrap_or(0) {
            SCHEMA_VERSION => {}
            found if found > SCHEMA_VERSION => {
                return Err(Error::SchemaTooNew {
                    found,
                    supported: SCHEMA_VERSION,
                });
            }
            found => {
                return Err(Error::SchemaOutdated {
                    found,
                    current: SCHEMA_VERSION,
                });
            }
        }
        raw.check_format()?;
        let trees = Trees::open(raw.db(), raw.cache())?;
        let id = lineage::recorded_store_id(&trees.meta)?;
        let store = Store {
            raw,
            trees,
            id,
            foreign_warned: std::sync::atomic::AtomicBool::new(false),
            writer: Mutex::new(()),
            maintenance: std::sync::RwLock::new(()),
            graphs: GraphCache::default(),
            writes: AtomicU64::new(0),
            flusher: std::sync::OnceLock::new(),
            reserve: space::Reserve::default(),
            node_listener: std::sync::OnceLock::new(),
        };
        if store.trees.meta.get(meta::REBUILDING)?.is_some() {
            tracing::warn!("a previous index rebuild did not finish; rebuilding again");
            store.rebuild_indexes()?;
        }
        Ok(store)
    }

    /// The folder the store lives in.
    pub fn path(&self) -> &Path {
        self.raw.path()
    }

    /// Schema version, revision, counts and the global graph's size per mode. Each figure is
    /// consistent by itself; taken while a batch commits, they may straddle it.
    ///
    /// # Errors
    /// As [`Store::node`].
    pub fn stats(&self) -> Result<Stats> {
        let projected_global = TaskMode::ALL
            .into_iter()
            .map(|mode| Ok((mode, self.projected_count(Scope::Global, mode)?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Stats {
            schema_version: SCHEMA_VERSION,
            revision: self.revision()?,
            counts: self.counts()?,
            projected_global,
        })
    }

    /// Makes everything written so far durable: the records (batches already do this
    /// themselves), then the cache (what reads stored: snapshots, derived data).
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn flush(&self) -> Result<()> {
        self.raw.flush()?;
        self.raw.flush_cache()
    }

    /// Tells `listener` of every batch that changes nodes, with its revision and the nodes it
    /// changed (before and after), right after it commits and before the next batch can: in
    /// commit order, whoever the writers are. What derives from the nodes (the planner's index)
    /// follows them this way without reading the store again. The listener runs under the
    /// store's writer lock, so it must be quick (note what changed, work later). One listener
    /// per store: a second is refused (`false`).
    pub fn on_node_changes(&self, listener: NodeListener) -> bool {
        self.node_listener.set(listener).is_ok()
    }

    /// Keeps `bytes` free on the store's disk: a batch that would leave less (its encoded size
    /// three times over: its log record and the pages it rewrites) is refused with
    /// [`Error::DiskFull`] before anything is written. 0, the default, keeps none.
    pub fn keep_free(&self, bytes: u64) {
        self.reserve.set(bytes);
    }

    /// The store's size on disk, bytes: its records and its cache.
    ///
    /// # Errors
    /// [`Error::Engine`] if a file's size cannot be read.
    pub fn size_on_disk(&self) -> Result<u64> {
        Ok(self.raw.db().size_on_disk()? + self.raw.cache().size_on_disk()?)
    }

    /// Closes the store so that its next open is fast, and returns once it is: what the end of
    /// a bulk ingest or a mapping session should call.
    ///
    /// sled 0.34 writes the snapshot of its page table only while it opens a store (its
    /// `snapshot_after_ops` has done nothing since 0.31), so the first open after writes
    /// replays every log segment written since the last open, many times a later open's time
    /// after a bulk ingest (the cold suite, BENCHMARKS.md). `close` flushes,
    /// lets go of the store and opens it once more at the byte level, so that replay, and the
    /// snapshot it writes, happen here rather than at the next start. Before that it walks
    /// every record tree once (`settle`), so that the next session's reads write nothing.
    /// The cache database is written out too. It changes no data, and
    /// durability is the same without it: a store never closed (a crash) replays its log at
    /// the next open.
    ///
    /// # Errors
    /// [`Error::Engine`] if the flush or the reopen fails, [`Error::Locked`] if another handle
    /// of the store (a clone of a tree, a second `Store`) is still open.
    pub fn close(self) -> Result<()> {
        let settled = self.settle()?;
        self.flush()?;
        let path = self.raw.path().to_owned();
        drop(self);
        let started = std::time::Instant::now();
        let raw = RawStore::open(&path)?;
        drop(raw);
        tracing::debug!(
            settle_ms = settled.as_millis() as u64,
            reopen_ms = started.elapsed().as_millis() as u64,
            "closed the store; its log is replayed and its page table snapshotted"
        );
        Ok(())
    }

    /// Walks every record tree once, so that sled does the node splits and merges a session's
    /// writes left pending, here rather than in the next session's reads; returns the time it
    /// took. (The cache's trees are not walked: what their reads write rides on no durable
    /// write's flush.)
    ///
    /// sled splits an overfull node (or merges an underfull one) only when a later operation
    /// walks through it, and a read is such an operation: a bulk load leaves many overfull
    /// leaves behind, and the next session's reads then write them out, unflushed, into the log
    /// that its first durable write has to flush (the replanning suite's status writes,
    /// BENCHMARKS.md).
    fn settle(&self) -> Result<std::time::Duration> {
        let started = std::time::Instant::now();
        for name in self.raw.tree_names() {
            for entry in self.raw.tree(&name)?.tree.iter().keys() {
                entry?;
            }
        }
        Ok(started.elapsed())
    }

    pub(crate) fn lock_writer(&self) -> std::sync::MutexGuard<'_, ()> {
        self.writer
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub(crate) fn lock_shared(&self) -> std::sync::RwLockReadGuard<'_, ()> {
        self.maintenance
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub(crate) fn lock_exclusive(&self) -> std::sync::RwLockWriteGuard<'_, ()> {
        self.maintenance
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub(crate) fn graph_cache(&self) -> &GraphCache {
        &self.graphs
    }

    /// How many commits (and index rebuilds) this store has made; see [`CachedGraph`].
    pub(crate) fn writes(&self) -> u64 {
        self.writes.load(Ordering::SeqCst)
    }

    /// Counts a commit, once its writes are visible to readers.
    pub(crate) fn wrote(&self) {
        self.writes.fetch_add(1, Ordering::SeqCst);
    }

    pub(crate) fn trees(&self) -> &Trees {
        &self.trees
    }

    /// Byte-level access to the store's trees, for tools and tests that inspect them.
    pub fn raw(&self) -> &RawStore {
        &self.raw
    }
}

pub(crate) fn corrupt(what: &str, reason: &str) -> Error {
    Error::Corrupt {
        what: what.to_owned(),
        reason: reason.to_owned(),
    }
}
