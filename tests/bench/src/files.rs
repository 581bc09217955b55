//! Folders of stores: copied (each file synced) and measured.

use std::path::Path;

use anyhow::{Context, Result};

/// Copies the folder `from` (files and folders) to `to`, each file synced to disk: otherwise
/// the kernel writes a store's gigabytes back while the measurement that follows runs, and its
/// durable writes wait behind them.
///
/// # Errors
/// If a file or folder cannot be read, created, copied or synced.
pub fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("cannot create {}", to.display()))?;
    let entries =
        std::fs::read_dir(from).with_context(|| format!("cannot read {}", from.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", from.display()))?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), &target)
                .with_context(|| format!("cannot copy to {}", target.display()))?;
            std::fs::File::open(&target)
                .and_then(|file| file.sync_all())
                .with_context(|| format!("cannot sync {}", target.display()))?;
        }
    }
    Ok(())
}

/// Bytes of every file under `dir` (0 for what cannot be read).
pub fn folder_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(Result::ok)
        .map(|entry| match entry.metadata() {
            Ok(meta) if meta.is_dir() => folder_bytes(&entry.path()),
            Ok(meta) => meta.len(),
            Err(_) => 0,
        })
        .sum()
}
