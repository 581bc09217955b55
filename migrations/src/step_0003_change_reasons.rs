//! Step 3: change records gain a `reason` (why the batch was written: an obstruction report,
//! a cleared status). Every version-2 record is read with the frozen version-2 types and
//! rewritten in today's format with no reason.
//!
//! Progress is kept in the `changes` tree itself, under a key that is not a revision, and
//! written in the same sled batch as each chunk of rewritten records: a run that dies midway
//! resumes after the last chunk it wrote, and never reads a rewritten record as an old one.

use spade_storage::keys::{self, tree};
use spade_storage::{Error, RawStore, Result};

use crate::frozen::v2;

pub const NAME: &str = "change records gain a reason";

/// Where the step records the last revision it rewrote; `u64::MAX` once it is done.
pub const PROGRESS_KEY: &[u8] = b"~migration-0003-done-through";

/// Records rewritten per sled batch.
const CHUNK: usize = 1_000;

pub fn apply(raw: &RawStore) -> Result<()> {
    let changes = raw.tree(tree::CHANGES)?;
    let done_through = changes
        .get(PROGRESS_KEY)?
        .and_then(|bytes| keys::read_u64(&bytes))
        .unwrap_or(0);
    if done_through == u64::MAX {
        return Ok(());
    }
    let mut pending = Vec::with_capacity(CHUNK + 1);
    for entry in changes.iter() {
        let (key, value) = entry?;
        let Some(revision) = keys::read_u64(&key).filter(|_| key.len() == 8) else {
            continue;
        };
        if revision <= done_through {
            continue;
        }
        let old = v2::decode_change(&value).map_err(|reason| Error::Corrupt {
            what: format!("change record {revision}"),
            reason,
        })?;
        let new = spade_storage::codec::encode(&old.into_current())?;
        pending.push((key, Some(new.to_vec())));
        if pending.len() == CHUNK {
            pending.push((PROGRESS_KEY.to_vec(), Some(revision.to_be_bytes().to_vec())));
            changes.apply(pending.drain(..))?;
        }
    }
    pending.push((PROGRESS_KEY.to_vec(), Some(u64::MAX.to_be_bytes().to_vec())));
    changes.apply(pending)?;
    raw.flush()
}
