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

/// Entries copied per write.
const CHUNK: usize = 1_000;

pub fn apply(raw: &RawStore) -> Result<()> {
    let present = raw.tree_names();
    for name in [tree::SNAPSHOTS, tree::DERIVED] {
        if !present.iter().any(|tree_name| tree_name == name) {
            continue;
        }
        let from = raw.tree(name)?;
        let to = raw.cache_tree(name)?;
        let mut pending = Vec::with_capacity(CHUNK);
        for entry in from.iter() {
            let (key, value) = entry?;
            pending.push((key, Some(value)));
            if pending.len() == CHUNK {
                to.apply(std::mem::take(&mut pending))?;
            }
        }
        to.apply(pending)?;
        raw.flush_cache()?;
        raw.drop_tree(name)?;
    }
    move_large_changes(raw)?;
    raw.flush()
}

fn move_large_changes(raw: &RawStore) -> Result<()> {
    let changes = raw.tree(tree::CHANGES)?;
    let large = raw.tree(tree::LARGE_CHANGES)?;
    let mut pending = Vec::new();
    let mut pending_bytes = 0;
    for entry in changes.iter() {
        let (key, value) = entry?;
        if key.len() != 8 || value.len() < keys::LARGE_CHANGE_BYTES {
            continue;
        }
        pending_bytes += value.len();
        pending.push((key, value));
        // A few tens of megabytes per write: bulk records are megabytes each.
        if pending_bytes >= 32 << 20 {
            move_chunk(raw, &changes, &large, std::mem::take(&mut pending))?;
            pending_bytes = 0;
        }
    }
    move_chunk(raw, &changes, &large, pending)
}

/// Copies the records to `large_changes`, flushes, then removes them from `changes`: a crash
/// in between leaves a record in both, which reads the same either way and which the step run
/// again removes from `changes`.
fn move_chunk(
    raw: &RawStore,
    changes: &RawTree,
    large: &RawTree,
    records: Vec<(Vec<u8>, Vec<u8>)>,
) -> Result<()> {
    if records.is_empty() {
        return Ok(());
    }
    let keys: Vec<Vec<u8>> = records.iter().map(|(key, _)| key.clone()).collect();
    large.apply(records.into_iter().map(|(key, value)| (key, Some(value))))?;
    raw.flush()?;
    changes.apply(keys.into_iter().map(|key| (key, None)))
}
