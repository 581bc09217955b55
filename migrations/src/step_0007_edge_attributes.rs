//! Step 7: edges gain free-form attributes, as nodes have (an imported map's edge metadata).
//!
//! Every version-6 value holding an edge is read with the frozen version-6 types and written
//! again in today's format with no attributes: the `edges` tree, the `projection` index (whose
//! values are the edges), and the change records of both change trees. A change record's bytes
//! are what the lineage digests hash, so the digests after the store's genesis are computed
//! again from the rewritten records, and the cache (stamped with the old digests) is emptied.
//!
//! The step keeps no progress marker: a value is rewritten only when it is exactly a version-6
//! value (decoded and encoded again it gives the same bytes) and left alone when it is exactly
//! today's, so a run that died midway converts what is left; the digests are always computed
//! from the genesis again. Anything that is neither is damage, and the step stops on it.

use spade_model::Edge;
use spade_storage::keys::{self, tree};
use spade_storage::{ChangeRecord, Digest, Error, RawStore, RawTree, Result, codec};

use crate::frozen::{exactly, v6};

pub const NAME: &str = "edges gain attributes";

/// Values rewritten per sled batch.
const CHUNK: usize = 1_000;

pub fn apply(raw: &RawStore) -> Result<()> {
    for name in [tree::EDGES, tree::PROJECTION] {
        rewrite(&raw.tree(name)?, name, |bytes| {
            if exactly::<Edge>(bytes).is_some() {
                return Ok(None);
            }
            let old = v6::decode_edge(bytes).ok_or_else(|| damaged(name, "an edge"))?;
            Ok(Some(codec::encode(&Edge::from(old))?.to_vec()))
        })?;
    }
    for name in [tree::CHANGES, tree::LARGE_CHANGES] {
        rewrite(&raw.tree(name)?, name, |bytes| {
            if exactly::<ChangeRecord>(bytes).is_some() {
                return Ok(None);
            }
            let old = v6::decode_change(bytes).ok_or_else(|| damaged(name, "a change record"))?;
            Ok(Some(codec::encode(&old.into_current())?.to_vec()))
        })?;
    }
    raw.flush()?;
    recompute_lineage(raw)?;
    raw.flush()?;
    for name in [tree::SNAPSHOTS, tree::DERIVED] {
        raw.cache_tree(name)?.clear()?;
    }
    raw.flush_cache()
}

fn damaged(tree: &str, what: &str) -> Error {
    Error::Corrupt {
        what: format!("a value of the {tree} tree"),
        reason: format!("neither a version-6 nor a version-7 encoding of {what}"),
    }
}

/// Rewrites the values of `tree` that `convert` gives a new value for, a chunk per sled batch.
/// Keys that are not 8-byte ids or index keys are kept as they are only in the change trees
/// (step 3's progress marker).
fn rewrite(
    tree: &RawTree,
    name: &str,
    convert: impl Fn(&[u8]) -> Result<Option<Vec<u8>>>,
) -> Result<()> {
    let changes = name == tree::CHANGES || name == tree::LARGE_CHANGES;
    let mut pending = Vec::with_capacity(CHUNK);
    for entry in tree.iter() {
        let (key, value) = entry?;
        if changes && key.len() != 8 {
            continue;
        }
        if let Some(new) = convert(&value)? {
            pending.push((key, Some(new)));
            if pending.len() == CHUNK {
                tree.apply(pending.drain(..))?;
            }
        }
    }
    tree.apply(pending)
}

/// Every digest after the genesis, computed again from the change records as they are now.
fn recompute_lineage(raw: &RawStore) -> Result<()> {
    let lineage = raw.tree(tree::LINEAGE)?;
    let (changes, large) = (raw.tree(tree::CHANGES)?, raw.tree(tree::LARGE_CHANGES)?);
    let corrupt = |what: String, reason: &str| Error::Corrupt {
        what,
        reason: reason.to_owned(),
    };
    let mut previous: Option<Digest> = None;
    let mut pending = Vec::with_capacity(CHUNK);
    for entry in lineage.iter() {
        let (key, digest) = entry?;
        let revision = keys::read_u64(&key)
            .filter(|_| key.len() == 8)
            .ok_or_else(|| corrupt(String::from("a lineage key"), "not a revision"))?;
        let Some(before) = previous else {
            // The genesis: the digest of the store id and the revision, no record.
            previous = Some(Digest::from_bytes(&digest).ok_or_else(|| {
                corrupt(format!("lineage of revision {revision}"), "not 32 bytes")
            })?);
            continue;
        };
        let record = match changes.get(&key)? {
            Some(record) => record,
            None => large.get(&key)?.ok_or_else(|| {
                corrupt(
                    format!("change record {revision}"),
                    "missing under its digest",
                )
            })?,
        };
        let next = before.next(revision, &record);
        if next.as_bytes().as_slice() != digest.as_slice() {
            pending.push((key, Some(next.as_bytes().to_vec())));
        }
        previous = Some(next);
        if pending.len() == CHUNK {
            lineage.apply(pending.drain(..))?;
        }
    }
    lineage.apply(pending)
}
