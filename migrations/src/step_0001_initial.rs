//! Step 1, the initial schema: the primary trees (`nodes`, `edges`), the change log, the
//! children, names, classes and incidence indexes, and the `meta` entries (revision 0, zero
//! counters).

use spade_storage::keys::{meta, tree};
use spade_storage::{RawStore, Result};

pub const NAME: &str = "initial schema";

/// The trees of schema version 1.
pub const TREES: [&str; 8] = [
    tree::META,
    tree::NODES,
    tree::EDGES,
    tree::CHILDREN,
    tree::NAMES,
    tree::CLASSES,
    tree::INCIDENCE,
    tree::CHANGES,
];

pub fn apply(raw: &RawStore) -> Result<()> {
    for name in TREES {
        raw.tree(name)?;
    }
    let meta_tree = raw.tree(tree::META)?;
    if meta_tree.get(meta::REVISION)?.is_none() {
        meta_tree.insert(meta::REVISION, &0u64.to_be_bytes())?;
    }
    if meta_tree.get(meta::COUNTS)?.is_none() {
        meta_tree.insert(meta::COUNTS, &[0u8; 56])?;
    }
    raw.flush()
}
