//! The free space a store keeps on its disk: a batch that would leave less than the reserve is
//! refused before anything is written ([`Error::DiskFull`]).
//!
//! sled 0.34 may recover a multi-tree transaction whose log write met a full disk (`ENOSPC`) in
//! part. Refusing a batch while the disk still has room keeps the store's own writes from
//! getting there: what fills the disk then is another process, between the check and the
//! write, which the reserve makes unlikely but cannot rule out (storage v2 replaces the engine).

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::batch::TreeWrites;
use crate::{Error, Result};

/// How many times its encoded size a batch may take on disk: its log record, and the pages its
/// entries rewrite when sled flushes them.
const DISK_BYTES_PER_BATCH_BYTE: u64 = 3;

/// The bytes a store keeps free on its disk; 0 keeps none.
#[derive(Debug, Default)]
pub(crate) struct Reserve(AtomicU64);

impl Reserve {
    pub(crate) fn set(&self, bytes: u64) {
        self.0.store(bytes, Ordering::Relaxed);
    }

    /// Refuses `writes` if they would leave the disk holding `path` with less than the reserve.
    ///
    /// # Errors
    /// [`Error::DiskFull`]; [`Error::Engine`] if the file system cannot be asked.
    pub(crate) fn check(&self, path: &Path, writes: &TreeWrites) -> Result<()> {
        let reserve_bytes = self.0.load(Ordering::Relaxed);
        if reserve_bytes == 0 {
            return Ok(());
        }
        let batch_bytes: u64 = writes
            .values()
            .flat_map(|entries| entries.iter())
            .map(|(key, value)| (key.len() + value.as_ref().map_or(0, Vec::len)) as u64)
            .sum::<u64>()
            .saturating_mul(DISK_BYTES_PER_BATCH_BYTE);
        let free_bytes = free_bytes(path)?;
        if free_bytes < reserve_bytes.saturating_add(batch_bytes) {
            return Err(Error::DiskFull {
                path: path.to_owned(),
                free_bytes,
                reserve_bytes,
                batch_bytes,
            });
        }
        Ok(())
    }
}

/// The bytes an unprivileged writer may still use on the file system holding `path`.
fn free_bytes(path: &Path) -> Result<u64> {
    let stats = rustix::fs::statvfs(path)
        .map_err(|error| Error::Engine(sled::Error::Io(std::io::Error::from(error))))?;
    Ok(stats.f_bavail.saturating_mul(stats.f_frsize))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_write(bytes: usize) -> TreeWrites {
        let mut writes = TreeWrites::new();
        writes
            .entry("nodes")
            .or_default()
            .insert(vec![1; 8], Some(vec![0; bytes]));
        writes
    }

    #[test]
    fn a_batch_is_refused_only_when_it_would_eat_into_the_reserve() {
        let dir = tempfile::tempdir().expect("a folder");
        let reserve = Reserve::default();
        assert!(
            reserve.check(dir.path(), &one_write(1 << 20)).is_ok(),
            "no reserve"
        );
        let free = free_bytes(dir.path()).expect("free space");
        reserve.set(1024);
        assert!(reserve.check(dir.path(), &one_write(1024)).is_ok());
        reserve.set(free);
        let refused = reserve
            .check(dir.path(), &one_write(1024))
            .expect_err("the reserve is all the free space");
        let text = refused.to_string();
        assert!(matches!(refused, Error::DiskFull { .. }), "{text}");
        assert!(text.contains("min_free_disk_bytes"), "{text}");
    }
}
