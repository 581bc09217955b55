//! Byte-level access to a store's trees, for schema migrations and the store itself.
//!
//! Migrations work on keys and values as they are on disk, before the typed [`crate::Store`]
//! may open the store; this module is how they do that without naming sled.

use std::path::{Path, PathBuf};

use crate::codec::FORMAT;
use crate::keys::{meta, tree};
use crate::{Error, Result};

/// How long [`RawStore::open`] waits for another holder of the store's lock to let go.
const LOCK_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

fn is_lock_error(error: &sled::Error) -> bool {
    matches!(error, sled::Error::Io(io) if io.to_string().contains("could not acquire lock"))
}

/// The folder, inside a store's folder, of its cache database.
pub const CACHE_DIR: &str = "cache";

/// An open store at the byte level: two sled databases in one folder.
///
/// * The **records** database (the folder itself) holds everything that is the map: the
///   primary data, its indexes, the counters and the change log. Every acknowledged write
///   batch flushes it.
/// * The **cache** database (its `cache` subfolder, [`CACHE_DIR`]) holds what readers compute
///   from the records and keep for the next read or the next process: the layer snapshots and
///   the derived data. It is never flushed by a write batch, so what a read stores does not
///   ride on the next durable write's flush (the replanning suite's mission writes,
///   BENCHMARKS.md). Losing any of it loses nothing: every entry is stamped and rebuilt when
///   missing, stale or damaged, and a cache database that does not open is removed and
///   started again.
#[derive(Clone)]
pub struct RawStore {
    db: sled::Db,
    cache: sled::Db,
    path: PathBuf,
}

/// One tree of a [`RawStore`].
#[derive(Clone)]
pub struct RawTree {
    pub(crate) tree: sled::Tree,
}

/// A key and its value.
pub type Entry = (Vec<u8>, Vec<u8>);

/// Every entry of every tree, by tree name.
pub type Dump = std::collections::BTreeMap<String, Vec<Entry>>;

/// Removes the snapshot files an interrupted snapshot write left in `path`; whether it found
/// any. sled 0.34.7 writes a snapshot to `snap.<lsn>.generating`, syncs it and renames it, but
/// at open reads the highest `snap.*` file, that one included (spacejam/sled#1527): a kill,
/// power cut or full disk between its creation and its rename leaves a store that every open
/// refuses as corrupt. The older snapshot is removed only after the rename, so recovery starts
/// from it and replays the log (the fault tests, tests/crash).
///
/// # Errors
/// [`Error::Engine`] if the folder cannot be read or the file removed.
fn remove_interrupted_snapshots(path: &Path) -> Result<bool> {
    let mut removed = false;
    for entry in std::fs::read_dir(path).map_err(sled::Error::from)? {
        let entry = entry.map_err(sled::Error::from)?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with("snap.") && name.ends_with(".generating") {
            tracing::warn!(
                file = %entry.path().display(),
                "removing an interrupted snapshot write, which sled would read as the latest snapshot"
            );
            std::fs::remove_file(entry.path()).map_err(sled::Error::from)?;
            removed = true;
        }
    }
    Ok(removed)
}

/// Opens the sled database at `path` with its background flusher off, waiting up to
/// [`LOCK_WAIT`] for another holder of its lock to let go.
///
/// # Errors
/// [`Error::Locked`] if the lock is still held then, [`Error::Engine`] if sled cannot open it.
fn open_sled(path: &Path) -> Result<sled::Db> {
    let config = sled::Config::new().path(path).flush_every_ms(None);
    // sled's file lock outlives a closed store for a moment, while its background threads let
    // go of it: a store closed and reopened by one process must wait that out.
    let started = std::time::Instant::now();
    let deadline = started + LOCK_WAIT;
    let mut snapshots_removed = false;
    loop {
        match config.open() {
            Ok(db) => {
                tracing::debug!(
                    path = %path.display(),
                    open_ms = started.elapsed().as_millis() as u64,
                    "opened sled"
                );
                return Ok(db);
            }
            Err(error) if is_lock_error(&error) => {
                if std::time::Instant::now() >= deadline {
                    return Err(Error::Locked {
                        path: path.to_owned(),
                    });
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            // sled took the lock before it read the snapshot: no other process is writing one.
            Err(error @ sled::Error::Corruption { .. }) => {
                if snapshots_removed || !remove_interrupted_snapshots(path)? {
                    return Err(error.into());
                }
                snapshots_removed = true;
            }
            Err(error) => return Err(error.into()),
        }
    }
}

impl RawStore {
    /// Opens the store at `path`, creating an empty one if there is none.
    ///
    /// The background flushers are off: every acknowledged write batch flushes the records;
    /// the cache is flushed by [`RawStore::flush_cache`] and when the store is dropped.
    ///
    /// # Errors
    /// [`Error::Locked`] if another process holds it, [`Error::Engine`] if sled cannot open its
    /// records (the files are damaged, the path is not a directory) or cannot create a cache.
    pub fn open(path: &Path) -> Result<RawStore> {
        let db = open_sled(path)?;
        // Only the holder of the records' lock gets here, so the cache's lock is free (but for
        // the moment its last holder's threads take to let go).
        let cache_path = path.join(CACHE_DIR);
        let cache = match open_sled(&cache_path) {
            Err(Error::Engine(error)) => {
                tracing::warn!(
                    path = %cache_path.display(),
                    %error,
                    "the store's cache does not open; starting it again (it is rebuilt from the records)"
                );
                std::fs::remove_dir_all(&cache_path).map_err(sled::Error::from)?;
                open_sled(&cache_path)?
            }
            // The store is what a caller waits for, not its cache folder.
            Err(Error::Locked { .. }) => {
                return Err(Error::Locked {
                    path: path.to_owned(),
                });
            }
            opened => opened?,
        };
        Ok(RawStore {
            db,
            cache,
            path: path.to_owned(),
        })
    }

    /// The folder the store lives in.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One tree, by name (see [`crate::keys::tree`]); created if missing.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn tree(&self, name: &str) -> Result<RawTree> {
        Ok(RawTree {
            tree: self.db.open_tree(name)?,
        })
    }

    /// One tree of the cache database, by name ([`crate::keys::tree::SNAPSHOTS`],
    /// [`crate::keys::tree::DERIVED`]); created if missing.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn cache_tree(&self, name: &str) -> Result<RawTree> {
        Ok(RawTree {
            tree: self.cache.open_tree(name)?,
        })
    }

    /// Removes a whole tree of the records, if it exists.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn drop_tree(&self, name: &str) -> Result<()> {
        self.db.drop_tree(name)?;
        Ok(())
    }

    /// Names of the record trees that exist, sorted (the cache's are not among them).
    pub fn tree_names(&self) -> Vec<String> {
        let mut names: Vec<String> = self
            .db
            .tree_names()
            .iter()
            .map(|name| String::from_utf8_lossy(name).into_owned())
            .collect();
        names.sort();
        names
    }

    /// Every entry of every record tree: what tests compare to check that nothing changed.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn dump(&self) -> Result<Dump> {
        self.tree_names()
            .into_iter()
            .map(|name| {
                let entries = self.tree(&name)?.iter().collect::<Result<Vec<Entry>>>()?;
                Ok((name, entries))
            })
            .collect()
    }

    /// The schema version recorded in the store; `None` for a store never initialised.
    ///
    /// # Errors
    /// [`Error::Corrupt`] if the recorded version is not 4 bytes.
    pub fn schema_version(&self) -> Result<Option<u32>> {
        let meta_tree = self.tree(tree::META)?;
        let Some(bytes) = meta_tree.get(meta::SCHEMA_VERSION)? else {
            return Ok(None);
        };
        let raw: [u8; 4] = bytes.as_slice().try_into().map_err(|_| Error::Corrupt {
            what: "meta.schema_version".to_owned(),
            reason: format!("{} bytes, expected 4", bytes.len()),
        })?;
        Ok(Some(u32::from_be_bytes(raw)))
    }

    /// Records the schema version and flushes.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn set_schema_version(&self, version: u32) -> Result<()> {
        self.tree(tree::META)?
            .insert(meta::SCHEMA_VERSION, &version.to_be_bytes())?;
        self.flush()
    }

    /// Checks that the store's values are in this build's rkyv format, recording it in a store
    /// that has none yet.
    ///
    /// # Errors
    /// [`Error::FormatMismatch`] for a store of another format.
    pub fn check_format(&self) -> Result<()> {
        let meta_tree = self.tree(tree::META)?;
        match meta_tree.get(meta::FORMAT)? {
            None => meta_tree.insert(meta::FORMAT, FORMAT.as_bytes()),
            Some(found) if found == FORMAT.as_bytes() => Ok(()),
            Some(found) => Err(Error::FormatMismatch {
                found: String::from_utf8_lossy(&found).into_owned(),
                expected: FORMAT.to_owned(),
            }),
        }
    }

    /// Makes every record written so far durable (not the cache: see
    /// [`RawStore::flush_cache`]).
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn flush(&self) -> Result<()> {
        self.db.flush()?;
        Ok(())
    }

    /// Writes out the cache database, so that the next process finds what readers stored.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn flush_cache(&self) -> Result<()> {
        self.cache.flush()?;
        Ok(())
    }

    pub(crate) fn db(&self) -> &sled::Db {
        &self.db
    }

    pub(crate) fn cache(&self) -> &sled::Db {
        &self.cache
    }
}

impl RawTree {
    /// The value of `key`.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn get(&self, key: &[u8]) -> Result<Option<Vec<u8>>> {
        Ok(self.tree.get(key)?.map(|value| value.to_vec()))
    }

    /// Sets `key` to `value`.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn insert(&self, key: &[u8], value: &[u8]) -> Result<()> {
        self.tree.insert(key, value)?;
        Ok(())
    }

    /// Removes `key`.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn remove(&self, key: &[u8]) -> Result<()> {
        self.tree.remove(key)?;
        Ok(())
    }

    /// Applies many inserts (`Some`) and removals (`None`) atomically within this tree.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn apply(
        &self,
        writes: impl IntoIterator<Item = (Vec<u8>, Option<Vec<u8>>)>,
    ) -> Result<()> {
        let mut batch = sled::Batch::default();
        for (key, value) in writes {
            match value {
                Some(value) => batch.insert(key, value),
                None => batch.remove(key),
            }
        }
        self.tree.apply_batch(batch)?;
        Ok(())
    }

    /// Every entry whose key starts with `prefix`, in key order.
    pub fn scan_prefix(&self, prefix: &[u8]) -> impl Iterator<Item = Result<Entry>> + use<> {
        self.tree.scan_prefix(prefix).map(|entry| {
            let (key, value) = entry?;
            Ok((key.to_vec(), value.to_vec()))
        })
    }

    /// Every entry, in key order.
    pub fn iter(&self) -> impl Iterator<Item = Result<Entry>> + use<> {
        self.scan_prefix(&[])
    }

    /// Removes every entry.
    ///
    /// # Errors
    /// [`Error::Engine`] on an I/O failure.
    pub fn clear(&self) -> Result<()> {
        self.tree.clear()?;
        Ok(())
    }

    /// The number of entries (a full scan).
    pub fn len(&self) -> usize {
        self.tree.len()
    }

    /// Whether the tree is empty.
    pub fn is_empty(&self) -> bool {
        self.tree.is_empty()
    }
}
