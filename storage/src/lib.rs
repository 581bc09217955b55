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
//!   computes from every node (the planner's pose index parts), stamped with the
//!   [`Store::nodes_revision`] they reflect, which every batch that changes a node moves.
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
//! per batch instead of one per record: ingest rates are in BENCHMARKS.md.

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use sled::Transactional;
use spade_model::{Edge, EdgeId, Layer, Node, NodeId, RelationKind, Scope, TaskMode};

mod batch;
mod check;
pub mod codec;
mod derived;
mod error;
mod flusher;
pub mod keys;
pub mod raw;
mod scene;
mod snapshot;

pub use batch::{ChangeRecord, EdgeChange, MAX_TEXT_BYTES, NodeChange, Op, WriteBatch};
pub use check::{ConsistencyReport, IndexMismatch};
pub use error::{Entity, Error, Result};
pub use raw::{RawStore, RawTree};
pub use scene::STATUS_SESSION;
pub use snapshot::LayerSnapshot;
pub use spade_model::{ArchivedCsrGraph, CsrGraph};

use crate::codec::decode;
use crate::keys::{meta, tree};

/// The schema version this build reads and writes.
pub const SCHEMA_VERSION: u32 = 5;

/// Node counts per layer and edge counts per relation, kept in `meta` by every batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// Nodes, indexed as [`Layer::ALL`].
    pub nodes: [u64; 4],
    /// Edges, indexed as [`RelationKind::ALL`].
    pub edges: [u64; 3],
}

impl Counts {
    fn layer_slot(layer: Layer) -> usize {
        match layer {
            Layer::Target => 0,
            Layer::Level => 1,
            Layer::Pose => 2,
            Layer::Feature => 3,
        }
    }

    fn relation_slot(relation: RelationKind) -> usize {
        match relation {
            RelationKind::Symbolic => 0,
            RelationKind::Traversable => 1,
            RelationKind::Observational => 2,
        }
    }

    /// Nodes in `layer`.
    pub fn nodes_in(&self, layer: Layer) -> u64 {
        self.nodes[Counts::layer_slot(layer)]
    }

    /// Edges of `relation`.
    pub fn edges_of(&self, relation: RelationKind) -> u64 {
        self.edges[Counts::relation_slot(relation)]
    }

    pub(crate) fn add_node(&mut self, layer: Layer) {
        self.nodes[Counts::layer_slot(layer)] += 1;
    }

    pub(crate) fn remove_node(&mut self, layer: Layer) {
        let slot = &mut self.nodes[Counts::layer_slot(layer)];
        *slot = slot.saturating_sub(1);
    }

    pub(crate) fn add_edge(&mut self, relation: RelationKind) {
        self.edges[Counts::relation_slot(relation)] += 1;
    }

    pub(crate) fn remove_edge(&mut self, relation: RelationKind) {
        let slot = &mut self.edges[Counts::relation_slot(relation)];
        *slot = slot.saturating_sub(1);
    }

    pub(crate) fn to_bytes(self) -> Vec<u8> {
        self.nodes
            .iter()
            .chain(&self.edges)
            .flat_map(|count| count.to_be_bytes())
            .collect()
    }

    pub(crate) fn from_bytes(bytes: &[u8]) -> Option<Counts> {
        if bytes.len() != 56 {
            return None;
        }
        let mut values = bytes.chunks_exact(8).filter_map(keys::read_u64);
        let mut counts = Counts::default();
        for slot in counts.nodes.iter_mut().chain(counts.edges.iter_mut()) {
            *slot = values.next()?;
        }
        Some(counts)
    }
}

/// What [`Store::apply`] committed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Commit {
    /// The revision the batch created; the current revision if the batch changed nothing.
    pub revision: u64,
    /// Nodes inserted, updated or deleted.
    pub nodes_changed: usize,
    /// Edges inserted, updated or deleted.
    pub edges_changed: usize,
}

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
}

/// Where a batch's flush happens.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Flush {
    /// Before [`Store::apply`] returns.
    Now,
    /// On the background flusher ([`Store::apply_unflushed`]).
    Background,
}

/// Owned local graphs by (scope, mode), each stamped with its scope's revision.
type GraphCache = std::sync::RwLock<std::collections::HashMap<(Scope, TaskMode), CachedGraph>>;

/// A cached local graph, and the [`Store::writes`] count at which it was last found current.
///
/// A plan loads tens of local graphs; reading each one's scope revision from sled (a tree
/// lookup) was about a quarter of a spade plan's time at 1,000 targets (`perf`, BENCHMARKS.md).
/// With no commit since the last check, the scope's revision cannot have moved, and the graph
/// is answered without the lookup.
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
    /// [`Error::FormatMismatch`] for another value format, [`Error::Engine`] if sled fails.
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
        let store = Store {
            raw,
            trees,
            writer: Mutex::new(()),
            maintenance: std::sync::RwLock::new(()),
            graphs: GraphCache::default(),
            writes: AtomicU64::new(0),
            flusher: std::sync::OnceLock::new(),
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

    /// Validates and commits a batch; see the crate docs. A batch that changes nothing (every
    /// upsert equal to the stored value) commits nothing and returns the current revision.
    ///
    /// # Errors
    /// The first validation error, naming the offending id and field; then nothing has been
    /// written. [`Error::Engine`] / [`Error::Transaction`] if the commit or the flush fails.
    pub fn apply(&self, batch: &WriteBatch) -> Result<Commit> {
        self.apply_with(batch, Flush::Now)
    }

    /// As [`Store::apply`], but returns once the batch is committed, before it is durable:
    /// every read sees it at once, and a background thread flushes it meanwhile.
    /// [`Store::wait_flushed`] with the commit's revision returns once it is durable. A writer
    /// that has other work before it may say the batch is durable (a replan, say, after
    /// marking an edge Blocked) does that work while the flush runs, rather than after it.
    /// Until then a crash may lose the batch, as it may lose any batch whose `apply` has not
    /// returned.
    ///
    /// # Errors
    /// As [`Store::apply`], but for the flush's, which [`Store::wait_flushed`] returns.
    pub fn apply_unflushed(&self, batch: &WriteBatch) -> Result<Commit> {
        self.apply_with(batch, Flush::Background)
    }

    /// Waits until the batch committed as `revision` by [`Store::apply_unflushed`] (and every
    /// one before it) is durable. A revision [`Store::apply`] committed is durable already.
    ///
    /// # Errors
    /// [`Error::Engine`] if the flush meant to cover `revision` failed.
    pub fn wait_flushed(&self, revision: u64) -> Result<()> {
        match self.flusher.get() {
            Some(flusher) => flusher.wait(revision),
            None => Ok(()),
        }
    }

    /// The background flusher, started on first use.
    ///
    /// # Errors
    /// [`Error::Engine`] if its thread does not start.
    fn flusher(&self) -> Result<&flusher::Flusher> {
        if let Some(flusher) = self.flusher.get() {
            return Ok(flusher);
        }
        let started = flusher::Flusher::start(self.raw.db().clone())?;
        Ok(self.flusher.get_or_init(|| started))
    }

    /// Has the records up to `revision` flushed: here, or by the background flusher (here
    /// too if that has stopped).
    fn flush_records(&self, revision: u64, flush: Flush) -> Result<()> {
        if flush == Flush::Background && self.flusher()?.request(revision) {
            return Ok(());
        }
        self.raw.flush()?;
        if let Some(flusher) = self.flusher.get() {
            flusher.flushed(revision);
        }
        Ok(())
    }

    fn apply_with(&self, batch: &WriteBatch, flush: Flush) -> Result<Commit> {
        if flush == Flush::Background {
            // Started before anything is committed, so that a thread refused fails the batch
            // rather than follow a commit already visible.
            self.flusher()?;
        }
        let _writer = self.lock_writer();
        let current = self.revision()?;
        let wall_time_ms = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|elapsed| u64::try_from(elapsed.as_millis()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        let started = std::time::Instant::now();
        let Some(prepared) = batch::prepare(self, batch, current + 1, wall_time_ms)? else {
            // Nothing to write, but a retry after a failed flush lands here: make sure what the
            // caller sees as committed is durable before saying so.
            self.flush_records(current, flush)?;
            return Ok(Commit {
                revision: current,
                nodes_changed: 0,
                edges_changed: 0,
            });
        };
        let prepared_at = std::time::Instant::now();
        // Under the writer lock, so no other write can move these between here and the commit.
        let mut scopes_before = Vec::with_capacity(prepared.status_only.len());
        for (scope, _, _) in &prepared.status_only {
            scopes_before.push(self.scope_revision(*scope)?);
        }
        let writes_before = self.writes();
        let committed = self.commit(&prepared.writes);
        // Even after a failed commit: whatever it may have written, cached graphs are checked
        // against their scopes again.
        self.wrote();
        committed?;
        self.restamp_untouched(writes_before, &prepared.writes);
        let committed_at = std::time::Instant::now();
        self.flush_records(prepared.record.revision, flush)?;
        let flushed_at = std::time::Instant::now();
        for ((scope, edge_id, status), before) in prepared.status_only.iter().zip(scopes_before) {
            self.patch_cached_status(*scope, *edge_id, *status, before, prepared.record.revision);
        }
        tracing::debug!(
            revision = prepared.record.revision,
            nodes = prepared.record.nodes.len(),
            edges = prepared.record.edges.len(),
            keys = prepared
                .writes
                .values()
                .map(|entries| entries.len())
                .sum::<usize>(),
            validate_us = (prepared_at - started).as_micros() as u64,
            commit_us = (committed_at - prepared_at).as_micros() as u64,
            flush_us = (flushed_at - committed_at).as_micros() as u64,
            patch_us = flushed_at.elapsed().as_micros() as u64,
            "committed batch"
        );
        debug_assert_eq!(self.counts().ok(), Some(prepared.counts));
        Ok(Commit {
            revision: prepared.record.revision,
            nodes_changed: prepared.record.nodes.len(),
            edges_changed: prepared.record.edges.len(),
        })
    }

    /// After a commit: each cached local graph found current at the count before it
    /// (`writes_before`) whose scope the commit did not touch (no `scope_rev` write) is
    /// current still, and is stamped so at the new count. The next plan then reads no scope
    /// revision for the tens of graphs a write leaves alone (a few hundred microseconds of a
    /// replan at 10,000 targets), only for those it touched.
    fn restamp_untouched(&self, writes_before: u64, writes: &batch::TreeWrites) {
        let touched = writes.get(keys::tree::SCOPE_REV);
        let now = self.writes();
        let cache = self
            .graphs
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        for ((scope, _), cached) in cache.iter() {
            if touched.is_some_and(|scopes| scopes.contains_key(&keys::scope(*scope))) {
                continue;
            }
            // Only a graph current just before the commit; a reader may have stamped it
            // meanwhile, at the new count already.
            let _ = cached.checked_at.compare_exchange(
                writes_before,
                now,
                Ordering::SeqCst,
                Ordering::SeqCst,
            );
        }
    }

    /// A status-only write of `edge_id` in `scope` committed as `revision`: each cached local
    /// graph of the scope that reflected the scope's revision before it (`scope_before`) gets
    /// the edge's arcs set to `status` and is restamped, rather than left stale and rebuilt
    /// from the projection index at the next read (a rebuild of the target graph costs
    /// milliseconds at 10,000 targets). Graphs already stale are left to be rebuilt. The
    /// stored snapshot stays behind: it is a cache, rebuilt at its next read.
    fn patch_cached_status(
        &self,
        scope: Scope,
        edge_id: EdgeId,
        status: spade_model::TraversalStatus,
        scope_before: u64,
        revision: u64,
    ) {
        let code =
            spade_model::status_code(&spade_model::Relation::Traversable { cost: 0.0, status });
        let mut cache = self
            .graphs
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        for ((cached_scope, _), cached) in cache.iter_mut() {
            if *cached_scope != scope || cached.graph.revision < scope_before {
                continue;
            }
            let graph = std::sync::Arc::make_mut(&mut cached.graph);
            for (arc, id) in graph.edge_ids.iter().enumerate() {
                if *id == edge_id.0
                    && let Some(slot) = graph.status.get_mut(arc)
                {
                    *slot = code;
                }
            }
            graph.revision = revision;
        }
    }

    /// Writes every tree's prepared writes in one transaction. The closure only replays the
    /// prepared batches, so sled may rerun it safely.
    fn commit(&self, writes: &batch::TreeWrites) -> Result<()> {
        let mut batches: Vec<sled::Batch> = Vec::new();
        let mut trees: Vec<sled::Tree> = Vec::new();
        for (name, entries) in writes {
            let Some(tree) = self.trees.by_name(name) else {
                return Err(Error::Transaction {
                    reason: format!("unknown tree {name}"),
                });
            };
            let mut batch = sled::Batch::default();
            for (key, value) in entries {
                match value {
                    Some(value) => batch.insert(key.as_slice(), value.as_slice()),
                    None => batch.remove(key.as_slice()),
                }
            }
            trees.push(tree.clone());
            batches.push(batch);
        }
        trees
            .as_slice()
            .transaction(|transactional| {
                for (tree, batch) in transactional.iter().zip(&batches) {
                    tree.apply_batch(batch)?;
                }
                Ok::<(), sled::transaction::ConflictableTransactionError<()>>(())
            })
            .map_err(|error| Error::Transaction {
                reason: format!("{error:?}"),
            })
    }

    /// The last committed revision; 0 for an empty store.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure, [`Error::Corrupt`] for a damaged counter.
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
    /// [`Error::Engine`] on an I/O failure, [`Error::Corrupt`] for damaged counters.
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
    /// [`Error::Engine`] on an I/O failure, [`Error::Corrupt`] if the value does not decode.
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
    /// [`Error::Engine`] on an I/O failure, [`Error::Corrupt`] for a damaged index key.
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
    /// [`Error::Engine`] on an I/O failure.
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

    /// Closes the store so that its next open is fast, and returns once it is: what the end of
    /// a bulk ingest or a mapping session should call.
    ///
    /// sled 0.34 writes the snapshot of its page table only while it opens a store (its
    /// `snapshot_after_ops` has done nothing since 0.31), so the first open after writes
    /// replays every log segment written since the last open (14-18 s after a 10,000-target
    /// ingest on a loaded machine, about 10x a later open; BENCHMARKS.md). `close` flushes,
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
    /// walks through it, and a read is such an operation: a bulk load leaves thousands of
    /// overfull leaves behind (12,685 after a 10,000-target `spade generate`), and the next
    /// session's reads then write them out, unflushed, into the log that its first durable
    /// write has to flush (BENCHMARKS.md: tens of milliseconds for some status writes).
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
