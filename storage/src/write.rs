//! The write pipeline: a batch is validated and turned into tree writes (`batch`), committed
//! in one transaction, flushed here or by the background flusher, and the cached local graphs
//! are brought up to the new revision.

use std::sync::atomic::Ordering;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use sled::Transactional;
use sled::transaction::TransactionError;
use spade_model::{EdgeId, Scope};

use crate::batch::{self, Prepared};
use crate::{Error, Result, Store, WriteBatch, flusher, keys};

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

/// Where a batch's flush happens.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Flush {
    /// Before [`Store::apply`] returns.
    Now,
    /// On the background flusher ([`Store::apply_unflushed`]).
    Background,
}

impl Store {
    /// Validates and commits a batch; see the crate docs. A batch that changes nothing (every
    /// upsert equal to the stored value) commits nothing and returns the current revision.
    ///
    /// # Errors
    /// The first validation error, naming the offending id and field; then nothing has been
    /// written. [`Error::Engine`] if the commit or the flush fails ([`Error::is_data_loss`]
    /// tells a corrupt file from an I/O failure).
    pub fn apply(&self, batch: &WriteBatch) -> Result<Commit> {
        self.apply_committed(batch, Flush::Now)
    }

    /// As [`Store::apply`], unless `deadline` has passed when the batch is about to commit:
    /// then nothing is written and the answer is `None`. The check is the last step before the
    /// commit, under the writer lock, so a batch that waited for other writers or took long to
    /// validate is not committed after its caller stopped waiting for it.
    ///
    /// # Errors
    /// As [`Store::apply`].
    pub fn apply_before(&self, batch: &WriteBatch, deadline: Instant) -> Result<Option<Commit>> {
        self.apply_with(batch, Flush::Now, Some(deadline))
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
        self.apply_committed(batch, Flush::Background)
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
        let started = Instant::now();
        self.raw.flush()?;
        crate::metric::flush("writer", started.elapsed().as_secs_f64());
        if let Some(flusher) = self.flusher.get() {
            flusher.flushed(revision);
        }
        Ok(())
    }

    /// [`Store::apply_with`] without a deadline, which always commits.
    fn apply_committed(&self, batch: &WriteBatch, flush: Flush) -> Result<Commit> {
        let commit = self.apply_with(batch, flush, None)?;
        commit.ok_or_else(|| Error::Transaction {
            reason: "a write without a deadline was not committed".to_owned(),
        })
    }

    fn apply_with(
        &self,
        batch: &WriteBatch,
        flush: Flush,
        deadline: Option<Instant>,
    ) -> Result<Option<Commit>> {
        if flush == Flush::Background {
            // Started before anything is committed, so that a thread refused fails the batch
            // rather than follow a commit already visible.
            self.flusher()?;
        }
        let _writer = self.lock_writer();
        let current = self.revision()?;
        let wall_time_ms = wall_time_ms();
        let started = Instant::now();
        let Some(prepared) = batch::prepare(self, batch, current + 1, wall_time_ms)? else {
            // Nothing to write, but a retry after a failed flush lands here: make sure what the
            // caller sees as committed is durable before saying so.
            self.flush_records(current, flush)?;
            return Ok(Some(Commit {
                revision: current,
                nodes_changed: 0,
                edges_changed: 0,
            }));
        };
        let prepared_at = Instant::now();
        if deadline.is_some_and(|deadline| prepared_at >= deadline) {
            tracing::debug!(
                revision = current + 1,
                "the batch's deadline passed: not committed"
            );
            return Ok(None);
        }
        self.reserve.check(self.path(), &prepared.writes)?;
        // Under the writer lock, so no other write can move these between here and the commit.
        let scopes_before = self.status_scopes_before(&prepared)?;
        self.commit_and_restamp(&prepared.writes)?;
        let committed_at = Instant::now();
        if !prepared.record.nodes.is_empty()
            && let Some(listener) = self.node_listener.get()
        {
            listener(prepared.record.revision, &prepared.record.nodes);
        }
        self.flush_records(prepared.record.revision, flush)?;
        let flushed_at = Instant::now();
        metrics::histogram!(crate::metric::VALIDATE_SECONDS)
            .record((prepared_at - started).as_secs_f64());
        metrics::histogram!(crate::metric::COMMIT_SECONDS)
            .record((committed_at - prepared_at).as_secs_f64());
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
        Ok(Some(Commit {
            revision: prepared.record.revision,
            nodes_changed: prepared.record.nodes.len(),
            edges_changed: prepared.record.edges.len(),
        }))
    }

    /// The revision of each scope of a status-only batch's edges before it commits: which
    /// cached graphs [`Store::patch_cached_status`] may patch afterwards.
    fn status_scopes_before(&self, prepared: &Prepared) -> Result<Vec<u64>> {
        prepared
            .status_only
            .iter()
            .map(|(scope, _, _)| self.scope_revision(*scope))
            .collect()
    }

    /// Commits the writes, counts the commit, and restamps the cached graphs it left alone.
    fn commit_and_restamp(&self, writes: &batch::TreeWrites) -> Result<()> {
        let writes_before = self.writes();
        let committed = self.commit(writes);
        // Even after a failed commit: whatever it may have written, cached graphs are checked
        // against their scopes again.
        self.wrote();
        committed?;
        self.restamp_untouched(writes_before, writes);
        Ok(())
    }

    /// After a commit: each cached local graph found current at the count before it
    /// (`writes_before`) whose scope the commit did not touch (no `scope_rev` write) is
    /// current still, and is stamped so at the new count. The next plan then reads no scope
    /// revision for the tens of graphs a write leaves alone, only for those it touched (the
    /// replanning suite's replans, BENCHMARKS.md).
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
    /// from the projection index by the next read, which is the replan that follows the write
    /// (the replanning suite, BENCHMARKS.md). Graphs already stale are left to be rebuilt. The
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
            .map_err(|error| match error {
                // sled's own failure stays an engine error, so that a corrupt file is told
                // from an I/O failure (`Error::is_data_loss`).
                TransactionError::Storage(error) => Error::Engine(error),
                TransactionError::Abort(()) => Error::Transaction {
                    reason: "aborted".to_owned(),
                },
            })
    }
}

/// Wall-clock time, milliseconds since the Unix epoch; 0 for a clock set before it.
fn wall_time_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|elapsed| u64::try_from(elapsed.as_millis()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}
