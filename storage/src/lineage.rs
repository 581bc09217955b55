//! Which store the records are, and which history: what every cache value is stamped with.
//!
//! A store gets a random [`StoreId`] when it is created (schema step 6 gives one to a store that
//! older code created), and every committed batch extends its **lineage**: the revision's change
//! record, as committed, hashed into the previous revision's [`Digest`], written in the batch's
//! own transaction (`lineage` tree, by revision). Two stores, or two histories of one store (its
//! records restored from a backup and written again, so that a revision number is reused), hold
//! the same digest at a revision only if they hold the same change records up to it.
//!
//! Every value of the cache database (layer snapshots, derived data) begins with the
//! [`Lineage`] of the records it was built from: the store id, a revision no earlier than the
//! records it read, and that revision's digest. A value is served only if the records hold that
//! digest at that revision, that is if it was built from the history the records continue;
//! revision stamps then say whether it is still current. Any other value is rebuilt from the
//! records, never served, and the first one met after the store opened is logged as a warning.

use std::fmt;
use std::sync::atomic::Ordering;

use crate::keys::{self, meta};
use crate::{Error, Result, Store, corrupt};

/// A store's identity: 16 random bytes made when the store is created.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct StoreId([u8; 16]);

impl StoreId {
    /// A new random id (from the operating system's generator, through `rand`'s thread RNG).
    pub fn random() -> StoreId {
        StoreId(rand::random())
    }

    /// The id of its 16 bytes; `None` for any other length.
    pub fn from_bytes(bytes: &[u8]) -> Option<StoreId> {
        Some(StoreId(bytes.try_into().ok()?))
    }

    /// Its bytes.
    pub fn as_bytes(&self) -> &[u8; 16] {
        &self.0
    }
}

impl fmt::Display for StoreId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|byte| write!(f, "{byte:02x}"))
    }
}

impl fmt::Debug for StoreId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "StoreId({self})")
    }
}

/// The digest of a store's history up to one revision (BLAKE3, 32 bytes).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Digest([u8; 32]);

impl Digest {
    /// Where a history's chain starts: at the revision the store got its id (0 for a store
    /// created by this code, the revision it had for one that older code created).
    pub fn genesis(store_id: StoreId, revision: u64) -> Digest {
        let mut hasher = blake3::Hasher::new();
        hasher.update(b"spade store lineage: genesis\0");
        hasher.update(store_id.as_bytes());
        hasher.update(&revision.to_be_bytes());
        Digest(*hasher.finalize().as_bytes())
    }

    /// The digest of `revision`, whose change record encodes as `record`, after this one.
    pub fn next(&self, revision: u64, record: &[u8]) -> Digest {
        let mut hasher = blake3::Hasher::new();
        hasher.update(b"spade store lineage: commit\0");
        hasher.update(&self.0);
        hasher.update(&revision.to_be_bytes());
        hasher.update(record);
        Digest(*hasher.finalize().as_bytes())
    }

    /// The digest of its 32 bytes; `None` for any other length.
    pub fn from_bytes(bytes: &[u8]) -> Option<Digest> {
        Some(Digest(bytes.try_into().ok()?))
    }

    /// Its bytes.
    pub fn as_bytes(&self) -> &[u8; 32] {
        &self.0
    }
}

impl fmt::Display for Digest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|byte| write!(f, "{byte:02x}"))
    }
}

impl fmt::Debug for Digest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Digest({self})")
    }
}

/// One point of one store's history: what a cache value is stamped with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lineage {
    /// The store.
    pub store_id: StoreId,
    /// The revision.
    pub revision: u64,
    /// The digest of the history up to and including `revision`.
    pub digest: Digest,
}

impl Lineage {
    /// The length of its encoding: the store id, the revision (big-endian), the digest.
    pub const BYTES: usize = 16 + 8 + 32;

    /// Its encoding, which leads every cache value.
    pub fn to_bytes(&self) -> [u8; Lineage::BYTES] {
        let mut bytes = [0u8; Lineage::BYTES];
        bytes[..16].copy_from_slice(self.store_id.as_bytes());
        bytes[16..24].copy_from_slice(&self.revision.to_be_bytes());
        bytes[24..].copy_from_slice(self.digest.as_bytes());
        bytes
    }

    /// The lineage encoded at the start of `bytes`, and the rest; `None` if they are shorter.
    pub fn split(bytes: &[u8]) -> Option<(Lineage, &[u8])> {
        let stamp = bytes.get(..Lineage::BYTES)?;
        let lineage = Lineage {
            store_id: StoreId::from_bytes(&stamp[..16])?,
            revision: keys::read_u64(&stamp[16..24])?,
            digest: Digest::from_bytes(&stamp[24..])?,
        };
        Some((lineage, &bytes[Lineage::BYTES..]))
    }
}

/// Why a cache value is not of the records' history.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Foreign {
    /// It was built from another store's records.
    Store,
    /// From this store's records, but of another history (or of revisions these records do
    /// not have).
    History,
}

impl fmt::Display for Foreign {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Foreign::Store => "another store",
            Foreign::History => "another history of this store",
        })
    }
}

impl Store {
    /// The store's id, made when it was created.
    pub fn store_id(&self) -> StoreId {
        self.id
    }

    /// The digest of the store's history up to `revision`; `None` for a revision the store
    /// does not have, or one from before it got its id.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure, [`Error::Corrupt`] for a damaged digest.
    pub fn digest_at(&self, revision: u64) -> Result<Option<Digest>> {
        let Some(bytes) = self.trees().lineage.get(keys::id(revision))? else {
            return Ok(None);
        };
        Digest::from_bytes(&bytes)
            .map(Some)
            .ok_or_else(|| corrupt(&format!("lineage of revision {revision}"), "not 32 bytes"))
    }

    /// Where the records are now: the store id, the last committed revision and its digest.
    ///
    /// # Errors
    /// As [`Store::digest_at`]; [`Error::Corrupt`] if the current revision has no digest.
    pub fn lineage(&self) -> Result<Lineage> {
        let revision = self.revision()?;
        let digest = self
            .digest_at(revision)?
            .ok_or_else(|| corrupt(&format!("lineage of revision {revision}"), "missing"))?;
        Ok(Lineage {
            store_id: self.id,
            revision,
            digest,
        })
    }

    /// Whether a value stamped `stamp` was built from another store or another history.
    fn foreign(&self, stamp: &Lineage) -> Result<Option<Foreign>> {
        if stamp.store_id != self.id {
            return Ok(Some(Foreign::Store));
        }
        Ok(match self.digest_at(stamp.revision)? {
            Some(digest) if digest == stamp.digest => None,
            Some(_) | None => Some(Foreign::History),
        })
    }

    /// The cache value `bytes` after its lineage stamp, if the stamp is of these records'
    /// history; `None`, and the first such value since the store opened logged as a warning,
    /// if it is of another store or history.
    ///
    /// # Errors
    /// [`Error::Corrupt`] if `bytes` are shorter than a stamp, as [`Store::digest_at`].
    pub(crate) fn of_this_lineage<'a>(
        &self,
        bytes: &'a [u8],
        what: &dyn Fn() -> String,
    ) -> Result<Option<&'a [u8]>> {
        let Some((stamp, value)) = Lineage::split(bytes) else {
            return Err(corrupt(&what(), "shorter than its lineage stamp"));
        };
        let Some(foreign) = self.foreign(&stamp)? else {
            return Ok(Some(value));
        };
        metrics::counter!(crate::metric::CACHE_FOREIGN).increment(1);
        if self.foreign_warned.swap(true, Ordering::SeqCst) {
            tracing::debug!(entry = %what(), %foreign, "cache value of another lineage; rebuilding it");
        } else {
            tracing::warn!(
                path = %self.path().display(),
                entry = %what(),
                %foreign,
                store_id = %self.id,
                cached_store_id = %stamp.store_id,
                cached_revision = stamp.revision,
                "the store's cache holds values built from records other than these (a cache \
                 folder of another store, or records restored from a backup beside a newer \
                 cache); each is rebuilt from the records as it is read, never served (logged \
                 once per open)"
            );
        }
        Ok(None)
    }
}

/// The store id recorded in a store's `meta` tree.
///
/// # Errors
/// [`Error::Corrupt`] if there is none or it is not 16 bytes (schema step 6 gives every store
/// one).
pub(crate) fn recorded_store_id(meta_tree: &sled::Tree) -> Result<StoreId> {
    let bytes = meta_tree.get(meta::STORE_ID)?;
    bytes
        .as_deref()
        .and_then(StoreId::from_bytes)
        .ok_or_else(|| Error::Corrupt {
            what: "meta.store_id".to_owned(),
            reason: match bytes {
                None => "missing".to_owned(),
                Some(bytes) => format!("{} bytes, expected 16", bytes.len()),
            },
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lineage_round_trips_and_leaves_the_value() {
        let lineage = Lineage {
            store_id: StoreId::random(),
            revision: 7,
            digest: Digest::genesis(StoreId([3; 16]), 2).next(3, b"record"),
        };
        let mut bytes = lineage.to_bytes().to_vec();
        bytes.extend_from_slice(b"value");
        assert_eq!(Lineage::split(&bytes), Some((lineage, &b"value"[..])));
        assert_eq!(Lineage::split(&bytes[..Lineage::BYTES - 1]), None);
    }

    #[test]
    fn digests_differ_by_store_revision_and_record() {
        let (a, b) = (StoreId([1; 16]), StoreId([2; 16]));
        assert_ne!(Digest::genesis(a, 0), Digest::genesis(b, 0));
        assert_ne!(Digest::genesis(a, 0), Digest::genesis(a, 1));
        let start = Digest::genesis(a, 0);
        assert_eq!(start.next(1, b"x"), start.next(1, b"x"));
        assert_ne!(start.next(1, b"x"), start.next(1, b"y"));
        assert_ne!(start.next(1, b"x"), start.next(2, b"x"));
        assert_ne!(StoreId::random(), StoreId::random());
    }
}
