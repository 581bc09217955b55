//! Step 4: the nodes revision (`meta.nodes_revision`), the last revision whose batch changed a
//! node, which stamps the caches derived from the nodes (the planner's pose index parts in the
//! `derived` tree).
//!
//! A version-3 store never recorded it, so the step sets it to the store's current revision: no
//! node changed after that, which is all a stamp needs (the first derived cache of a migrated
//! store is built against it and kept until a node changes). The bump of the schema version is
//! what makes the stamp trustworthy: code of version 3 refuses this store, so no writer that
//! does not move the nodes revision can change a node behind a cache. The `derived` tree itself
//! is a cache and needs no step: it is created empty when the store is opened.

use spade_storage::keys::{self, meta, tree};
use spade_storage::{RawStore, Result};

pub const NAME: &str = "nodes revision stamp for derived caches";

pub fn apply(raw: &RawStore) -> Result<()> {
    let meta_tree = raw.tree(tree::META)?;
    if meta_tree.get(meta::NODES_REVISION)?.is_some() {
        return Ok(());
    }
    let revision = meta_tree
        .get(meta::REVISION)?
        .and_then(|bytes| keys::read_u64(&bytes))
        .unwrap_or(0);
    meta_tree.insert(meta::NODES_REVISION, &revision.to_be_bytes())?;
    raw.flush()
}
