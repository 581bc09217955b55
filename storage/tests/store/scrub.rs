//! The scrub: every record read back and checked; damage named by tree and key, never silent.

use std::path::{Path, PathBuf};

use spade_model::{EdgeId, TraversalStatus};
use spade_storage::keys::{self, tree};
use spade_storage::{ScrubPace, ScrubReport, Store};

use crate::fixtures::{dump, open_temp, small_city};

/// The fixture city and two status writes: three revisions, so that two digests chain.
fn written_store() -> (tempfile::TempDir, Store) {
    let (dir, store) = open_temp();
    store.apply(&small_city()).expect("valid batch");
    for status in [TraversalStatus::Blocked, TraversalStatus::Traversable] {
        store
            .set_edge_status(EdgeId(5), status, "scrub-test door")
            .expect("status write");
    }
    (dir, store)
}

fn records_of(report: &ScrubReport, name: &str) -> u64 {
    report
        .records
        .iter()
        .find(|(tree, _)| *tree == name)
        .map_or(0, |(_, records)| *records)
}

#[test]
fn a_clean_store_scrubs_clean_with_every_tree_read_and_every_digest_chained() {
    let (_dir, store) = written_store();
    let report = store.scrub(&ScrubPace::full()).expect("scrub");
    assert!(report.is_clean(), "{report:?}");
    assert!(!report.stopped);
    let counts = store.counts().expect("counts");
    assert_eq!(
        records_of(&report, tree::NODES),
        counts.nodes.iter().sum::<u64>()
    );
    assert_eq!(
        records_of(&report, tree::EDGES),
        counts.edges.iter().sum::<u64>()
    );
    // Three change records (the tree may also hold a migration marker).
    assert!(records_of(&report, tree::CHANGES) >= 3, "{report:?}");
    // Revisions 0 to 3 have digests; 1, 2 and 3 chain onto the one before.
    assert_eq!(records_of(&report, tree::LINEAGE), 4);
    assert_eq!(report.digests_checked, 3);
    assert!(report.bytes > 0);
}

#[test]
fn each_kind_of_damage_is_reported_by_tree_and_key() {
    let (_dir, store) = written_store();
    let raw = store.raw();
    raw.tree(tree::NODES)
        .expect("tree")
        .insert(&keys::id(1), &[0xff; 3])
        .expect("damage a node");
    raw.tree(tree::LINEAGE)
        .expect("tree")
        .insert(&keys::id(1), &[7; 31])
        .expect("a short digest");
    // A change record that still decodes but is not the one its digest hashed: the reason of
    // revision 3 edited in place.
    let changes = raw.tree(tree::CHANGES).expect("tree");
    let mut record = changes.get(&keys::id(3)).expect("get").expect("record 3");
    let at = record
        .windows(10)
        .position(|window| window == b"scrub-test")
        .expect("the reason in the record");
    record[at] = b'S';
    changes
        .insert(&keys::id(3), &record)
        .expect("edit a record");
    assert_eq!(
        store
            .change(3)
            .expect("still decodes")
            .and_then(|record| record.reason),
        Some("Scrub-test door".to_owned())
    );

    let report = store.scrub(&ScrubPace::full()).expect("scrub");
    let found: Vec<(&str, Vec<u8>)> = report
        .damage
        .iter()
        .map(|damage| (damage.tree, damage.key.clone()))
        .collect();
    assert!(
        found.contains(&(tree::NODES, keys::id(1).to_vec())),
        "{report:#?}"
    );
    assert!(
        found.contains(&(tree::LINEAGE, keys::id(1).to_vec())),
        "{report:#?}"
    );
    assert!(
        found.contains(&(tree::LINEAGE, keys::id(3).to_vec())),
        "{report:#?}"
    );
    assert_eq!(report.damaged, 3, "{report:#?}");
    let edited = report
        .damage
        .iter()
        .find(|damage| damage.key == keys::id(3))
        .expect("the edited record");
    assert!(edited.problem.contains("change record 3"), "{edited:?}");
}

#[test]
fn a_scrub_asked_to_stop_stops_and_says_so() {
    let (_dir, store) = written_store();
    let report = store
        .scrub(&ScrubPace {
            bytes_per_s: Some(1 << 30),
            stop: &|| true,
        })
        .expect("scrub");
    assert!(report.stopped);
    assert!(report.is_clean());
}

/// The records' log file of the store at `dir` (sled's `db` file, not the cache's).
fn records_file(dir: &Path) -> PathBuf {
    dir.join("db")
}

/// `from`'s files into `to`, folders included, replacing what `to` held.
fn copy_dir(from: &Path, to: &Path) {
    if to.exists() {
        std::fs::remove_dir_all(to).expect("remove the old copy");
    }
    std::fs::create_dir_all(to).expect("a folder");
    for entry in std::fs::read_dir(from).expect("a folder") {
        let entry = entry.expect("an entry");
        let target = to.join(entry.file_name());
        if entry.file_type().expect("a type").is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).expect("a copy");
        }
    }
}

/// A byte flipped anywhere in the records' file of a closed store is never silent: the store
/// refuses to open, or the scrub (reading every page from disk, since nothing is cached after
/// open) reports damage, or every record reads back exactly as written (the byte was in space
/// the log no longer uses). At this size sled's recovery reads the whole log (it snapshots its
/// page table only after a million operations), so nearly every flip is refused at open; in a
/// store past its first snapshot, pages before it are read, and their CRCs checked, only when
/// something reads them, which is what the scrub does for every page.
#[test]
fn a_flipped_byte_in_the_records_file_is_refused_reported_or_harmless() {
    let (dir, store) = written_store();
    let written = dump(&store);
    store.close().expect("close");
    let saved = tempfile::tempdir().expect("a folder");
    copy_dir(dir.path(), saved.path());
    let file = records_file(dir.path());
    let pristine = std::fs::read(&file).expect("the records' file");
    let (mut refused, mut reported, mut harmless) = (0, 0, 0);
    // The log's segments are mostly unwritten space: flip among the bytes written.
    let written_bytes: Vec<usize> = (0..pristine.len())
        .filter(|&at| pristine[at] != 0)
        .collect();
    let step = (written_bytes.len() / 150).max(1);
    for &offset in written_bytes.iter().step_by(step) {
        // Opening a damaged store may write (sled's recovery, its snapshot): each flip starts
        // from the whole store as it was closed.
        copy_dir(saved.path(), dir.path());
        let mut flipped = pristine.clone();
        flipped[offset] ^= 0x5a;
        std::fs::write(&file, &flipped).expect("write the damaged file");
        let opened = spade_migrations::open(dir.path());
        let Ok(store) = opened else {
            refused += 1;
            continue;
        };
        let report = store.scrub(&ScrubPace::full());
        match report {
            Ok(report) if report.is_clean() => {
                let now = store.raw().dump();
                assert_eq!(
                    now.as_ref().ok(),
                    Some(&written),
                    "offset {offset}: the scrub was clean but the records differ"
                );
                harmless += 1;
            }
            Ok(_) | Err(_) => reported += 1,
        }
        let _ = store.close();
    }
    eprintln!(
        "flipped bytes: {refused} refused at open, {reported} reported by the scrub, {harmless} harmless"
    );
    assert!(refused + reported > 0, "no flip was noticed at all");
}
