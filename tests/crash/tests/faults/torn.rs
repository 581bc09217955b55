//! A torn last write of the log: the records' file as a power cut in the middle of the last
//! batch's log write leaves it. The bytes that write changed (found by comparing the file
//! before and after it) reach the disk up to a cut; after the cut the file holds its old bytes,
//! zeros (a block allocated but never written), or garbage. sled checks each log message's
//! CRC at recovery, so the last batch must be found whole or not at all, and every earlier one
//! whole.

use std::path::Path;

use rand::{Rng, SeedableRng};
use spade_crash::copy_dir;
use spade_crash::workload::Batch;

use crate::support::{Found, apply, consistent, found, one_at_a_time, start};

/// Cuts tried inside the changed range, besides its two ends.
const CUTS: usize = 10;

/// What lies after the cut.
#[derive(Clone, Copy, Debug)]
enum Tail {
    OldBytes,
    Zeros,
    Garbage,
    /// Only one 4 KiB page after the cut holds its old bytes; the rest of the write reached the
    /// disk (the kernel wrote the pages out of order).
    Hole,
}

/// The records' file with the last write torn at `cut`, inside the changed range `changed`.
fn torn(before: &[u8], after: &[u8], changed: (usize, usize), cut: usize, tail: Tail) -> Vec<u8> {
    let (_, end) = changed;
    let mut file = after.to_vec();
    let mut garbage = rand_chacha::ChaCha8Rng::seed_from_u64(cut as u64);
    let end = match tail {
        Tail::Hole => end.min(cut + 4096),
        Tail::OldBytes | Tail::Zeros | Tail::Garbage => end,
    };
    for (offset, byte) in file.iter_mut().enumerate().take(end).skip(cut) {
        *byte = match tail {
            Tail::OldBytes | Tail::Hole => before.get(offset).copied().unwrap_or(0),
            Tail::Zeros => 0,
            Tail::Garbage => garbage.random(),
        };
    }
    file
}

/// The first and one past the last byte that differ.
fn changed_range(before: &[u8], after: &[u8]) -> (usize, usize) {
    let longest = before.len().max(after.len());
    let differs = |offset: &usize| before.get(*offset) != after.get(*offset);
    let start = (0..longest).find(differs).unwrap_or(longest);
    let end = (0..longest)
        .rev()
        .find(differs)
        .map_or(start, |last| last + 1);
    (start, end)
}

/// Cuts from the start of the changed range to its end: its two ends, sector boundaries and
/// points inside sectors.
fn cuts((start, end): (usize, usize)) -> Vec<usize> {
    let mut cuts: Vec<usize> = (0..=CUTS)
        .map(|step| start + (end - start) * step / CUTS)
        .collect();
    cuts.extend([start + 1, start + 512, end - 1]);
    cuts.retain(|&cut| cut >= start && cut <= end);
    cuts.sort_unstable();
    cuts.dedup();
    cuts
}

/// Opens the store at `db`, reads `batches`, shuts down and checks it.
async fn reopen(db: &Path, batches: &[&Batch]) -> Vec<Found> {
    let served = start(db)
        .await
        .expect("a store with a torn last write opens");
    let stored = found(&served.client, batches).await;
    served.stop().await.expect("a clean shutdown");
    assert!(consistent(db), "spade check after a torn write");
    stored
}

/// Poses of the last batch whose log write is torn: a batch of a few hundred operations.
const LAST_POSES: u64 = 80;

/// Poses of the last batch whose blob file is torn: a bulk load, large enough that sled writes
/// its largest pages to blob files (`blobs/`).
const BULK_POSES: u64 = 1_500;

/// The names of the store's blob files.
fn blob_names(db: &Path) -> Vec<std::ffi::OsString> {
    let Ok(entries) = std::fs::read_dir(db.join("blobs")) else {
        return Vec::new();
    };
    let mut names: Vec<_> = entries
        .filter_map(|entry| entry.ok().map(|entry| entry.file_name()))
        .collect();
    names.sort();
    names
}

/// The store before and after its last batch, and the two batches.
struct Images {
    folder: tempfile::TempDir,
    /// The store with the last batch written and flushed.
    after_dir: std::path::PathBuf,
    before: Vec<u8>,
    after: Vec<u8>,
    blobs_before: Vec<std::ffi::OsString>,
    earlier: Batch,
    last: Batch,
}

async fn images(last_poses: u64) -> Images {
    let folder = tempfile::tempdir().expect("tempdir");
    let db = folder.path().join("store");
    let served = start(&db).await.expect("a fresh store opens");
    let earlier = Batch::numbered(1, 80);
    let last = Batch::numbered(2, last_poses);
    apply(&served.client, &earlier).await.expect("acknowledged");
    let before = std::fs::read(db.join("db")).expect("read the records' file");
    let blobs_before = blob_names(&db);
    apply(&served.client, &last).await.expect("acknowledged");
    let after = std::fs::read(db.join("db")).expect("read the records' file");
    let after_dir = folder.path().join("image");
    copy_dir(&db, &after_dir).expect("copy the store");
    served.stop().await.expect("shut down");
    Images {
        folder,
        after_dir,
        before,
        after,
        blobs_before,
        earlier,
        last,
    }
}

impl Images {
    /// A copy of the store after the last batch, changed by `tear`; what it holds of the two
    /// batches once reopened.
    async fn torn(&self, name: &str, tear: impl FnOnce(&Path)) -> [Found; 2] {
        let variant = self.folder.path().join(name);
        copy_dir(&self.after_dir, &variant).expect("copy the image");
        tear(&variant);
        let stored = reopen(&variant, &[&self.earlier, &self.last]).await;
        std::fs::remove_dir_all(&variant).expect("remove the variant");
        assert_eq!(stored[0], Found::Whole, "{name}: the earlier batch");
        assert_ne!(stored[1], Found::Partial, "{name}: the last batch in part");
        [stored[0], stored[1]]
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_torn_last_log_write_reopens_with_every_earlier_batch_and_the_last_whole_or_absent() {
    let _one = one_at_a_time().await;
    let images = images(LAST_POSES).await;
    let changed = changed_range(&images.before, &images.after);
    assert!(
        changed.0 < changed.1,
        "the last batch changed the records' file"
    );
    let mut rows = Vec::new();
    for tail in [Tail::OldBytes, Tail::Zeros, Tail::Garbage, Tail::Hole] {
        let (mut whole, mut absent) = (0, 0);
        for cut in cuts(changed) {
            let file = torn(&images.before, &images.after, changed, cut, tail);
            let name = format!("{tail:?}-{cut}");
            let [_, last] = images
                .torn(&name, |variant| {
                    std::fs::write(variant.join("db"), file).expect("write the torn file");
                })
                .await;
            if last == Found::Whole {
                whole += 1;
            } else {
                absent += 1;
            }
            if cut == changed.0 {
                assert_eq!(last, Found::Absent, "{tail:?}: nothing of the write");
            }
            if cut == changed.1 {
                assert_eq!(last, Found::Whole, "{tail:?}: all of the write");
            }
        }
        rows.push(format!("{tail:?}: whole {whole}, absent {absent}"));
    }
    eprintln!(
        "fault \"torn last write\" (a batch of {LAST_POSES} poses; bytes {}..{} of the records' file, cut at {} points): every variant opened, the earlier batch whole, check clean; the last batch: {}",
        changed.0,
        changed.1,
        cuts(changed).len(),
        rows.join("; ")
    );
}

/// A bulk load's blob file (sled writes its largest pages to files of their own) cut short
/// or emptied, as a power cut before the file's pages reached the disk leaves it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_torn_blob_of_the_last_batch_reopens_with_every_earlier_batch_and_the_last_whole_or_absent()
 {
    let _one = one_at_a_time().await;
    let images = images(BULK_POSES).await;
    let mut rows = Vec::new();
    let new_blobs: Vec<_> = blob_names(&images.after_dir)
        .into_iter()
        .filter(|name| !images.blobs_before.contains(name))
        .collect();
    assert!(
        !new_blobs.is_empty(),
        "a bulk batch of {BULK_POSES} poses writes a blob"
    );
    for blob in &new_blobs {
        let length = std::fs::metadata(images.after_dir.join("blobs").join(blob))
            .expect("blob")
            .len();
        let mut found = Vec::new();
        for keep in [0, length / 2, length - 1] {
            let name = format!("blob-{}-{keep}", blob.to_string_lossy());
            let [_, last] = images
                .torn(&name, |variant| {
                    let file = std::fs::OpenOptions::new()
                        .write(true)
                        .open(variant.join("blobs").join(blob))
                        .expect("open the blob");
                    file.set_len(keep).expect("truncate the blob");
                })
                .await;
            found.push(format!("{keep} of {length} bytes: {last:?}"));
        }
        rows.push(format!("blob cut to {}", found.join(", ")));
    }
    eprintln!(
        "fault \"torn blob\" (a batch of {BULK_POSES} poses): every variant opened, the earlier batch whole, check clean; the last batch with its {}",
        rows.join("; ")
    );
}

/// sled 0.34.7 reads a leftover `snap.*.generating` file as the latest snapshot
/// (spacejam/sled#1527): an open killed while it wrote its snapshot, or one that met a full
/// disk there, left the store refusing every later open as corrupt.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_snapshot_write_interrupted_at_open_leaves_a_store_that_opens() {
    let _one = one_at_a_time().await;
    let folder = tempfile::tempdir().expect("tempdir");
    let db = folder.path().join("store");
    let served = start(&db).await.expect("a fresh store opens");
    let batch = Batch::numbered(1, 20);
    apply(&served.client, &batch).await.expect("acknowledged");
    served.stop().await.expect("shut down");
    for leftover in [&b""[..], b"half a snapshot"] {
        std::fs::write(db.join("snap.7FFFFFFFFFFFFFFF.generating"), leftover)
            .expect("leave an interrupted snapshot write");
        assert_eq!(reopen(&db, &[&batch]).await, [Found::Whole]);
    }
}
