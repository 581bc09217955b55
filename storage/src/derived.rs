//! Derived data: caches of what a reader computes from the records (every node, every local
//! graph), kept in the store so that a fresh process can skip the computation.
//!
//! Each value is stored under a name with a stamp, the revision it reflects (the
//! [`Store::nodes_revision`] for a value derived from the nodes). The store does not interpret
//! either: the caller compares the stamp with the current revision and rebuilds on a mismatch.
//! The store stamps each value too, with the [`crate::Lineage`] of the records when it was
//! stored, and answers it only to records of that history: the caller's stamp is never compared
//! with a revision of another store or history. Like layer snapshots these are caches, kept in the
//! store's cache database: written outside the batch transactions, never flushed by them (one
//! lost in a crash is rebuilt), cleared by an index rebuild, and never compared by
//! [`Store::check_consistency`].

use rkyv::api::high::{HighSerializer, HighValidator};
use rkyv::bytecheck::CheckBytes;
use rkyv::de::Pool;
use rkyv::rancor::{self, Strategy};
use rkyv::ser::allocator::ArenaHandle;
use rkyv::util::AlignedVec;
use rkyv::{Archive, Deserialize, Serialize};

use crate::codec::{decode, encode};
use crate::keys::{self, meta};
use crate::{Result, Store, corrupt};

impl Store {
    /// The last revision whose batch changed a node (inserted, updated or deleted one); 0 for
    /// a store without nodes. Batches that change only edges leave it where it is, so a value
    /// derived from the nodes at this revision is still current.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure, [`crate::Error::Corrupt`] for a damaged
    /// stamp.
    pub fn nodes_revision(&self) -> Result<u64> {
        match self.trees().meta.get(meta::NODES_REVISION)? {
            // Every store of this schema has it once a node was written (migration step 4 sets
            // it on older stores); without it, the current revision is the safe answer.
            None => self.revision(),
            Some(bytes) => keys::read_u64(&bytes)
                .filter(|_| bytes.len() == 8)
                .ok_or_else(|| corrupt("meta.nodes_revision", "not 8 bytes")),
        }
    }

    /// Stores `value` as the derived data `name`, stamped with `stamp` (the revision it was
    /// computed from, the nodes revision for a value of the nodes), replacing what was there.
    /// Store it once it is computed: it is stamped with the records' lineage now, which must
    /// not be earlier than what it was computed from.
    ///
    /// # Errors
    /// [`crate::Error::Encode`] if the value does not encode, [`crate::Error::Engine`] on an
    /// I/O failure, [`crate::Error::Corrupt`] if the store's lineage is damaged.
    pub fn put_derived<T>(&self, name: &str, stamp: u64, value: &T) -> Result<()>
    where
        T: for<'a> Serialize<HighSerializer<AlignedVec, ArenaHandle<'a>, rancor::Error>>,
    {
        let encoded = encode(value)?;
        let lineage = self.lineage()?;
        let value = keys::cache_value(&lineage, &keys::derived_value(stamp, &encoded));
        self.trees().derived.insert(keys::derived(name), value)?;
        Ok(())
    }

    /// The derived data `name` and its stamp; `None` if none is stored, or if the one stored
    /// was built from another store's records or another history of these (never served: the
    /// first such cache value since the store opened is logged as a warning). The value is
    /// copied into an aligned buffer and validated (bytecheck) before it is deserialised.
    ///
    /// # Errors
    /// [`crate::Error::Corrupt`] if the stored value is not a valid archive of `T` (the caller
    /// rebuilds it), [`crate::Error::Engine`] on an I/O failure.
    pub fn get_derived<T>(&self, name: &str) -> Result<Option<(u64, T)>>
    where
        T: Archive,
        T::Archived: for<'a> CheckBytes<HighValidator<'a, rancor::Error>>
            + Deserialize<T, Strategy<Pool, rancor::Error>>,
    {
        let Some(bytes) = self.trees().derived.get(keys::derived(name))? else {
            return Ok(None);
        };
        let what = || format!("derived value {name}");
        let Some(bytes) = self.of_this_lineage(&bytes, &what)? else {
            return Ok(None);
        };
        let Some((stamp, value)) = keys::split_derived_value(bytes) else {
            return Err(corrupt(&what(), "shorter than its stamp"));
        };
        Ok(Some((stamp, decode(value, &what)?)))
    }

    /// Removes the derived data `name`, if any.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure.
    pub fn remove_derived(&self, name: &str) -> Result<()> {
        self.trees().derived.remove(keys::derived(name))?;
        Ok(())
    }
}
