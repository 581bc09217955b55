//! Step 6: the store's identity and lineage, which every cache value is stamped with (see
//! [`spade_storage::Lineage`]).
//!
//! A store without an id (every store older code created, and a new one) gets a random one in
//! `meta.store_id`, and its history starts at the revision it has: the `lineage` tree gets the
//! genesis digest of that revision, which every later batch extends. Revisions before it have
//! no digest, so no cache value can claim to be built from them.
//!
//! The cache is emptied: its values carry no lineage stamp, so nothing tells whether they were
//! built from these records (a cache folder of another store, or records restored from a
//! backup beside it, look the same as the store's own). Each is rebuilt on its first read.
//!
//! Run again (a crash before the version was recorded), it finds the id and the digest and keeps
//! them; the cache it empties again holds nothing, as no store of this version was opened over
//! it in between.

use spade_storage::keys::{self, meta, tree};
use spade_storage::{Digest, RawStore, Result, StoreId};

pub const NAME: &str = "store id and lineage digest; caches stamped with them";

pub fn apply(raw: &RawStore) -> Result<()> {
    let meta_tree = raw.tree(tree::META)?;
    let store_id = match meta_tree
        .get(meta::STORE_ID)?
        .as_deref()
        .and_then(StoreId::from_bytes)
    {
        Some(store_id) => store_id,
        None => {
            let store_id = StoreId::random();
            meta_tree.insert(meta::STORE_ID, store_id.as_bytes())?;
            store_id
        }
    };
    let revision = meta_tree
        .get(meta::REVISION)?
        .and_then(|bytes| keys::read_u64(&bytes))
        .unwrap_or(0);
    let lineage = raw.tree(tree::LINEAGE)?;
    let key = keys::id(revision);
    if lineage.get(&key)?.is_none() {
        lineage.insert(&key, Digest::genesis(store_id, revision).as_bytes())?;
    }
    raw.flush()?;
    for name in [tree::SNAPSHOTS, tree::DERIVED] {
        raw.cache_tree(name)?.clear()?;
    }
    raw.flush_cache()
}
