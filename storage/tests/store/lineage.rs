//! The store's id and lineage, and the cache values stamped with them: a value built from
//! another store's records or from another history of these is rebuilt, never served, and the
//! first one met after open is logged as a warning.

use std::io::Write;
use std::path::Path;
use std::sync::{Arc, Mutex, PoisonError};

use spade_model::{EdgeId, NodeId, Scope, TaskMode, TraversalStatus};
use spade_storage::keys::{self, tree};
use spade_storage::raw::CACHE_DIR;
use spade_storage::{Digest, Store};

use crate::fixtures::{open_temp, small_city};

/// The change record of `revision` as committed, from whichever tree holds it.
fn record_bytes(store: &Store, revision: u64) -> Vec<u8> {
    [tree::CHANGES, tree::LARGE_CHANGES]
        .into_iter()
        .find_map(|name| {
            store
                .raw()
                .tree(name)
                .expect("tree")
                .get(&keys::id(revision))
                .expect("get")
        })
        .expect("the record")
}

#[test]
fn a_new_store_has_an_id_and_each_batch_extends_its_lineage() {
    let (_dir, store) = open_temp();
    let store_id = store.store_id();
    let start = store.lineage().expect("the lineage");
    assert_eq!((start.store_id, start.revision), (store_id, 0));
    assert_eq!(start.digest, Digest::genesis(store_id, 0));

    store.apply(&small_city()).expect("valid batch");
    let first = store.lineage().expect("the lineage");
    assert_eq!(first.revision, 1);
    assert_eq!(first.digest, start.digest.next(1, &record_bytes(&store, 1)));
    // A batch that changes nothing commits nothing, and the lineage stays.
    store.apply(&small_city()).expect("nothing to do");
    assert_eq!(store.lineage().expect("the lineage"), first);
    let revision = store
        .set_edge_status(EdgeId(3), TraversalStatus::Blocked, "test")
        .expect("a status write");
    assert_eq!(
        store.digest_at(revision).expect("read"),
        Some(first.digest.next(2, &record_bytes(&store, 2)))
    );
    assert_eq!(store.digest_at(1).expect("read"), Some(first.digest));
    assert_eq!(store.digest_at(3).expect("read"), None);

    // Another store with the same batch: another id, another history.
    let (_other_dir, other) = open_temp();
    other.apply(&small_city()).expect("valid batch");
    assert_ne!(other.store_id(), store_id);
    assert_ne!(other.digest_at(1).expect("read"), Some(first.digest));
}

/// Log lines of WARN and above, as a subscriber on this thread writes them.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Captured {
    /// Runs `work` with WARN and above captured; returns the lines logged.
    fn warnings(work: impl FnOnce()) -> Vec<String> {
        let captured = Captured::default();
        let writer = captured.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_max_level(tracing::Level::WARN)
            .with_ansi(false)
            .with_writer(move || writer.clone())
            .finish();
        tracing::subscriber::with_default(subscriber, work);
        let bytes = captured.0.lock().unwrap_or_else(PoisonError::into_inner);
        String::from_utf8_lossy(&bytes)
            .lines()
            .map(str::to_owned)
            .collect()
    }
}

/// Copies every entry of `from`'s cache trees into `to`'s.
fn copy_cache_values(from: &Store, to: &Store) {
    for name in [tree::SNAPSHOTS, tree::DERIVED] {
        let source = from.raw().cache_tree(name).expect("cache tree");
        let target = to.raw().cache_tree(name).expect("cache tree");
        for entry in source.iter() {
            let (key, value) = entry.expect("entry");
            target.insert(&key, &value).expect("copied");
        }
    }
}

#[test]
fn cache_values_of_another_store_are_rebuilt_and_warned_about_once() {
    let levels = [Scope::Within(NodeId(2)), Scope::Within(NodeId(7))];
    let (_a_dir, a) = open_temp();
    let (_b_dir, b) = open_temp();
    for store in [&a, &b] {
        store.apply(&small_city()).expect("valid batch");
    }
    // Same revisions, same scope stamps, same nodes revision: only the lineage tells them apart.
    for level in levels {
        a.snapshot(level, TaskMode::PathFinding).expect("built");
    }
    a.put_derived("ids", 1, &vec![1u64, 2]).expect("put");
    copy_cache_values(&a, &b);

    let warnings = Captured::warnings(|| {
        for level in levels {
            let snapshot = b.snapshot(level, TaskMode::PathFinding).expect("rebuilt");
            assert!(snapshot.was_rebuilt(), "{level}");
        }
        assert_eq!(b.get_derived::<Vec<u64>>("ids").expect("read"), None);
    });
    assert_eq!(warnings.len(), 1, "{warnings:#?}");
    assert!(
        warnings[0].contains("another store") && warnings[0].contains("never served"),
        "{}",
        warnings[0]
    );
    // What b stored itself is its own: served.
    for level in levels {
        assert!(
            !b.snapshot(level, TaskMode::PathFinding)
                .expect("stored")
                .was_rebuilt()
        );
    }
    b.put_derived("ids", 1, &vec![3u64]).expect("put");
    assert_eq!(
        b.get_derived::<Vec<u64>>("ids").expect("read"),
        Some((1, vec![3]))
    );
}

/// Copies the closed store at `store`'s records, but not its cache, into `to`.
fn copy_records(store: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("a folder");
    for entry in std::fs::read_dir(store).expect("a folder") {
        let entry = entry.expect("an entry");
        if entry.file_name() == CACHE_DIR {
            continue;
        }
        let target = to.join(entry.file_name());
        if entry.file_type().expect("a type").is_dir() {
            copy_records(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).expect("copied");
        }
    }
}

#[test]
fn cache_values_of_another_history_are_rebuilt_and_those_of_the_shared_one_kept() {
    let folders = tempfile::tempdir().expect("tempdir");
    let (dir, backup) = (folders.path().join("store"), folders.path().join("backup"));
    let (poses, crossing) = (
        Scope::Within(NodeId(2)),
        Scope::between(NodeId(1), NodeId(6)),
    );
    {
        let store = spade_migrations::open(&dir).expect("create");
        store.apply(&small_city()).expect("valid batch");
        store
            .snapshot(crossing, TaskMode::PathFinding)
            .expect("built");
        store.close().expect("closed");
    }
    copy_records(&dir, &backup);
    // The newer history: revision 2 blocks the edge of the level's poses.
    {
        let store = spade_migrations::open(&dir).expect("reopen");
        store
            .set_edge_status(EdgeId(3), TraversalStatus::Blocked, "newer")
            .expect("a status write");
        store.snapshot(poses, TaskMode::PathFinding).expect("built");
        store.put_derived("ids", 2, &vec![2u64]).expect("put");
        store.close().expect("closed");
    }
    // The backup restored beside that cache, and another revision 2 in the same scope.
    for entry in std::fs::read_dir(&dir).expect("a folder") {
        let entry = entry.expect("an entry");
        if entry.file_name() == CACHE_DIR {
            continue;
        }
        if entry.file_type().expect("a type").is_dir() {
            std::fs::remove_dir_all(entry.path()).expect("removed");
        } else {
            std::fs::remove_file(entry.path()).expect("removed");
        }
    }
    copy_records(&backup, &dir);
    let store = spade_migrations::open(&dir).expect("restored");
    let revision = store
        .set_edge_status(EdgeId(3), TraversalStatus::Unknown, "restored")
        .expect("a status write");
    assert_eq!(revision, 2, "the revision number is reused");
    assert_eq!(store.scope_revision(poses).expect("read"), 2);

    let warnings = Captured::warnings(|| {
        // Stamped at revision 2 of the other history: rebuilt, with these records' status.
        let snapshot = store
            .snapshot(poses, TaskMode::PathFinding)
            .expect("rebuilt");
        assert!(snapshot.was_rebuilt());
        let status = spade_model::status_code(&spade_model::Relation::Traversable {
            cost: 0.0,
            status: TraversalStatus::Unknown,
        });
        let graph = snapshot.graph().expect("valid");
        assert!(graph.status.iter().all(|code| *code == status));
        assert_eq!(store.get_derived::<Vec<u64>>("ids").expect("read"), None);
    });
    assert_eq!(warnings.len(), 1, "{warnings:#?}");
    assert!(warnings[0].contains("another history"), "{}", warnings[0]);
    // Stamped at revision 1, which both histories share: still current, served.
    assert!(
        !store
            .snapshot(crossing, TaskMode::PathFinding)
            .expect("stored")
            .was_rebuilt()
    );
}
