//! Loading a generated city into a store, in durable batches.

use std::time::Instant;

use anyhow::Result;
use spade_model::Layer;
use spade_sim::City;
use spade_storage::{Store, WriteBatch};

/// Records per batch by default: large enough that the per-batch flush is amortised, small
/// enough that a batch's change record stays a few megabytes.
pub const DEFAULT_BATCH_RECORDS: usize = 10_000;

/// What [`load_city`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IngestReport {
    /// Nodes and edges written.
    pub records: usize,
    /// Batches committed (each one revision and one flush).
    pub batches: usize,
    /// Wall-clock seconds, flushes included.
    pub seconds: f64,
}

impl IngestReport {
    /// Durable records per second.
    pub fn records_per_second(&self) -> f64 {
        self.records as f64 / self.seconds.max(f64::MIN_POSITIVE)
    }
}

/// Writes every node, then every edge, of `city` in batches of about `batch_records` (node
/// batches end at a target boundary), each one validated, committed and flushed;
/// `progress(done, total)` after each batch.
///
/// # Errors
/// The first batch the store refuses or fails to write; the batches before it stay committed.
pub fn load_city(
    store: &Store,
    city: &City,
    batch_records: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<IngestReport> {
    let session = format!(
        "generate targets={} seed={} extra_edges={}",
        city.config.targets, city.config.seed, city.config.extra_edges
    );
    let total = city.nodes.len() + city.edges.len();
    let batch_records = batch_records.max(1);
    let started = Instant::now();
    let mut batch = WriteBatch::new(&session);
    let mut done = 0;
    let mut batches = 0;
    let mut flush = |batch: &mut WriteBatch, done: &mut usize| -> Result<()> {
        if batch.is_empty() {
            return Ok(());
        }
        store.apply(batch)?;
        *done += batch.len();
        batches += 1;
        progress(*done, total);
        *batch = WriteBatch::new(&session);
        Ok(())
    };
    for node in &city.nodes {
        // A Target names its transition Level, so a batch ends only before a Target: each
        // target comes with its whole subtree.
        if batch.len() >= batch_records && node.layer() == Layer::Target {
            flush(&mut batch, &mut done)?;
        }
        batch.upsert_node(node.clone());
    }
    flush(&mut batch, &mut done)?;
    for edge in &city.edges {
        batch.upsert_edge(edge.clone());
        if batch.len() == batch_records {
            flush(&mut batch, &mut done)?;
        }
    }
    flush(&mut batch, &mut done)?;
    Ok(IngestReport {
        records: done,
        batches,
        seconds: started.elapsed().as_secs_f64(),
    })
}
