//! Step 5: what a read stores, and what a bulk load recorded, move out of the way of small
//! durable writes.
//!
//! **The caches move to their own database.** Layer snapshots (`snapshots`) and derived
//! data (`derived`) were trees of the records database, so whatever a read stored there rode
//! on the next write batch's flush. From this version they live in the store's cache database
//! (the `cache` subfolder, [`spade_storage::raw::CACHE_DIR`]), which no write batch flushes.
//!
//! The step copies both trees' entries into the cache, unchanged (their stamps refer to the
//! same records), writes the cache out, and only then drops the trees from the records. A
//! crash before the drop leaves both copies, and the step run again copies the same entries
//! once more; run on a store without the old trees, it does nothing.
//!
//! **Large change records move to `large_changes`.** Every change record of
//! [`spade_storage::keys::LARGE_CHANGE_BYTES`] or more (a bulk batch's) moves from `changes` to
//! `large_changes` under the same revision, each in one atomic write per chunk: copied, then
//! removed. Keys of another length than 8 bytes (migration markers) stay. Run again, it finds
//! only small records in `changes` and moves nothing.

use spade_storage::keys::{self, tree};
use spade_storage::{RawStore, RawTree, Result};

pub const NAME: &str =
    "layer snapshots and derived data in their own cache database; large change records apart";

/// The most bytes of entries copied per write: bulk change records are megabytes each.
const CHUNK_BYTES: usize = 32 << 20;

pub fn apply(raw: &RawStore) -> Result<()> {
    let present = raw.tree_names();
    for name in [tree::SNAPSHOTS, tree::DERIVED] {
        if !present.iter().any(|tree_name| tree_name == name) {
            continue;
        }
        let from = raw.tree(name)?;
        let to = raw.cache_tree(name)?;
        copy_in_chunks(from.iter(), &to, |_| raw.flush_cache())?;
        raw.drop_tree(name)?;
    }
    let changes = raw.tree(tree::CHANGES)?;
    let large = raw.tree(tree::LARGE_CHANGES)?;
    let large_records = changes.iter().filter(|entry| {
        entry.as_ref().map_or(true, |(key, value)| {
            key.len() == 8 && value.len() >= keys::LARGE_CHANGE_BYTES
        })
    });
    // Copied, flushed, then removed: a crash in between leaves a record in both, which reads
    // the same either way and which the step run again removes from `changes`.
    copy_in_chunks(large_records, &large, |moved| {
        raw.flush()?;
        changes.apply(moved.into_iter().map(|key| (key, None)))
    })?;
    raw.flush()
}

/// Copies `entries` into `to`, a chunk of at most [`CHUNK_BYTES`] per atomic write, handing the
/// keys of each chunk written to `after` (a flush, a removal from where they came from).
fn copy_in_chunks(
    entries: impl Iterator<Item = Result<(Vec<u8>, Vec<u8>)>>,
    to: &RawTree,
    mut after: impl FnMut(Vec<Vec<u8>>) -> Result<()>,
) -> Result<()> {
    let mut pending = Vec::new();
    let mut pending_bytes = 0;
    let mut write = |pending: Vec<(Vec<u8>, Vec<u8>)>| -> Result<()> {
        let keys = pending.iter().map(|(key, _)| key.clone()).collect();
        to.apply(pending.into_iter().map(|(key, value)| (key, Some(value))))?;
        after(keys)
    };
    for entry in entries {
        let (key, value) = entry?;
        pending_bytes += key.len() + value.len();
        pending.push((key, value));
        if pending_bytes >= CHUNK_BYTES {
            write(std::mem::take(&mut pending))?;
            pending_bytes = 0;
        }
    }
    if pending.is_empty() {
        return Ok(());
    }
    write(pending)
}
