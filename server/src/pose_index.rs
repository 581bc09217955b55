//! The planner's pose index at open: from the copy of its parts the store keeps, when that copy
//! reflects the store's current nodes, else read from every node (and the copy refreshed).
//!
//! Reading and decoding every node is most of a cold start of a large map; the stored
//! [`PoseIndexParts`] are one value, validated and deserialised in a fraction of that (the
//! cold suite, BENCHMARKS.md). The planner stays pure and the store generic: this is
//! the one place that knows both. A missing, stale or damaged copy is never an error: the index
//! is built from the nodes as without a copy. A copy built from another store's records, or from
//! another history of these (records restored from a backup beside a newer cache), is never
//! read: the store answers only copies of the records' own lineage ([`Store::get_derived`]).

use spade_planner::{POSE_INDEX_PARTS_VERSION, PlanError, PoseIndex, PoseIndexParts};
use spade_storage::Store;

/// Where [`load_or_build_index`] got the index from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IndexSource {
    /// The stored parts, current for the store's nodes revision.
    Stored,
    /// Every node read (no current stored copy); the copy was then written.
    Built,
}

/// The name the parts are stored under in the store's derived data: a new layout of
/// [`PoseIndexParts`] is a new name, so an archive of the old one is never read as it.
pub fn parts_name() -> String {
    format!("planner.pose_index_parts.v{POSE_INDEX_PARTS_VERSION}")
}

/// The pose index of the store's current nodes: [`PoseIndex::from_parts`] of the stored parts
/// when their stamp equals [`Store::nodes_revision`], else [`PoseIndex::build`] from the nodes,
/// storing the parts read for the next open.
///
/// # Errors
/// [`PlanError::Scene`] if the store cannot be read, [`PlanError::Inconsistent`] as
/// [`PoseIndex::build`]. A stored copy that fails to decode or to build, or that cannot be
/// written, is logged and rebuilt, not returned as an error.
pub fn load_or_build_index(store: &Store) -> Result<(PoseIndex, IndexSource), PlanError> {
    let name = parts_name();
    // Read before the nodes: a node write that lands while they are read moves the nodes
    // revision past this stamp, so the copy written below is then stale, never wrongly current.
    let nodes_revision = store.nodes_revision().map_err(scene_error)?;
    match store.get_derived::<PoseIndexParts>(&name) {
        Ok(Some((stamp, parts))) if stamp == nodes_revision => match PoseIndex::from_parts(parts) {
            Ok(index) => return Ok((index, IndexSource::Stored)),
            Err(error) => {
                tracing::warn!(%error, "stored pose index parts do not build; rebuilding them");
            }
        },
        Ok(Some((stamp, _))) => {
            tracing::debug!(stamp, nodes_revision, "stored pose index parts are stale");
        }
        Ok(None) => tracing::debug!("no stored pose index parts"),
        Err(error) => {
            tracing::warn!(%error, "stored pose index parts are damaged; rebuilding them");
        }
    }
    let parts = PoseIndexParts::from_scene(store)?;
    if let Err(error) = store.put_derived(&name, nodes_revision, &parts) {
        tracing::warn!(%error, "cannot store the pose index parts; the next open reads every node");
    }
    Ok((PoseIndex::from_parts(parts)?, IndexSource::Built))
}

fn scene_error(error: spade_storage::Error) -> PlanError {
    PlanError::Scene {
        source: Box::new(error),
    }
}

#[cfg(test)]
mod tests {
    use spade_model::{Edge, EdgeId, Node, NodeId, Relation, TraversalStatus};
    use spade_storage::WriteBatch;

    use super::*;

    /// Two one-level targets of two poses each, joined by a crossing.
    fn small_map() -> WriteBatch {
        let mut batch = WriteBatch::new("fixture");
        for (target, x) in [(1u64, 0.0), (5, 40.0)] {
            batch
                .upsert_node(Node::target(
                    NodeId(target),
                    &format!("kiosk-{target}"),
                    "kiosk",
                    [x, 0.0, 0.0],
                ))
                .upsert_node(Node::level(
                    NodeId(target + 1),
                    NodeId(target),
                    "level-0",
                    0,
                    [x, 0.0, 0.0],
                ))
                .upsert_node(Node::pose(
                    NodeId(target + 2),
                    NodeId(target + 1),
                    "pose-0",
                    [x - 5.0, 0.0, 1.5],
                    0.0,
                ))
                .upsert_node(Node::pose(
                    NodeId(target + 3),
                    NodeId(target + 1),
                    "pose-1",
                    [x + 5.0, 0.0, 1.5],
                    0.0,
                ))
                .upsert_edge(Edge::new(
                    EdgeId(target),
                    NodeId(target + 2),
                    NodeId(target + 3),
                    Relation::traversable(10.0),
                ));
        }
        batch.upsert_edge(Edge::new(
            EdgeId(9),
            NodeId(4),
            NodeId(7),
            Relation::traversable(30.0),
        ));
        batch
    }

    fn open(dir: &std::path::Path) -> Store {
        spade_migrations::open(dir).expect("open")
    }

    /// What a plan asks of an index, at a few points.
    fn answers(index: &PoseIndex) -> String {
        let mut out = format!("{} poses {:?}\n", index.pose_count(), index.target_ids());
        for x in [-6.0, 0.0, 4.0, 20.0, 36.0, 47.0, 60.0] {
            out += &format!(
                "{:?} {:?}\n",
                index.localize([x, 1.0, 1.5, 0.0], 100.0),
                index.nodes_within([x, 0.0, 1.5], 12.0, None, 10)
            );
        }
        for id in 1..=8 {
            let level = index.level(NodeId(id));
            out += &format!(
                "{:?} {:?} {:?}\n",
                index.pose(NodeId(id)),
                index.target(NodeId(id)),
                level.map(|level| (&level.name, level.transition_pose, &level.poses))
            );
        }
        out
    }

    #[test]
    fn the_stored_parts_are_used_until_a_node_changes_and_survive_reopen() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = open(dir.path());
        store.apply(&small_map()).expect("ingest");
        let built = PoseIndex::build(&store).expect("build");

        let (first, source) = load_or_build_index(&store).expect("first");
        assert_eq!(source, IndexSource::Built);
        let (second, source) = load_or_build_index(&store).expect("second");
        assert_eq!(source, IndexSource::Stored);
        assert_eq!(answers(&first), answers(&built));
        assert_eq!(answers(&second), answers(&built));

        // A status-only write changes no node: the parts stay current.
        store
            .set_edge_status(EdgeId(9), TraversalStatus::Blocked, "door closed")
            .expect("status");
        let (_, source) = load_or_build_index(&store).expect("after status");
        assert_eq!(source, IndexSource::Stored);
        drop(store);

        let store = open(dir.path());
        let (reopened, source) = load_or_build_index(&store).expect("reopened");
        assert_eq!(source, IndexSource::Stored);
        assert_eq!(answers(&reopened), answers(&built));

        // A node write makes them stale: rebuilt, with the new pose in.
        let mut batch = WriteBatch::new("new pose");
        batch.upsert_node(Node::pose(
            NodeId(20),
            NodeId(2),
            "pose-2",
            [0.0, 30.0, 1.5],
            0.0,
        ));
        store.apply(&batch).expect("write");
        let (rebuilt, source) = load_or_build_index(&store).expect("rebuilt");
        assert_eq!(source, IndexSource::Built);
        assert_eq!(
            answers(&rebuilt),
            answers(&PoseIndex::build(&store).expect("build"))
        );
        let localized = rebuilt
            .localize([0.0, 29.0, 1.5, 0.0], 5.0)
            .expect("the new pose");
        assert_eq!(localized.pose, NodeId(20));
        let (_, source) = load_or_build_index(&store).expect("again");
        assert_eq!(source, IndexSource::Stored);
    }

    #[test]
    fn damaged_stored_parts_are_rebuilt() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = open(dir.path());
        store.apply(&small_map()).expect("ingest");
        let built = answers(&PoseIndex::build(&store).expect("build"));
        load_or_build_index(&store).expect("first");
        let derived = store.raw().cache_tree("derived").expect("tree");
        let key = parts_name().into_bytes();
        let stored = derived.get(&key).expect("get").expect("stored parts");
        // The lineage stamp and the nodes revision, then the archive.
        let stamps = spade_storage::Lineage::BYTES + 8;

        // Current stamps, damaged archive: flipped bytes, then cut short; then the stamps cut.
        let mut flipped = stored.clone();
        for byte in flipped.iter_mut().skip(stamps).step_by(3) {
            *byte ^= 0xa5;
        }
        let mut cut = stored.clone();
        cut.truncate(stamps + (stored.len() - stamps) / 2);
        for damaged in [flipped, cut, stored[..stamps - 4].to_vec()] {
            derived.insert(&key, &damaged).expect("damage");
            let (index, source) = load_or_build_index(&store).expect("rebuilt, not an error");
            assert_eq!(source, IndexSource::Built);
            assert_eq!(answers(&index), built);
            let (_, source) = load_or_build_index(&store).expect("stored again");
            assert_eq!(source, IndexSource::Stored);
        }
    }

    #[test]
    fn the_parts_of_another_store_are_never_read() {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = open(dir.path());
        store.apply(&small_map()).expect("ingest");
        let other_dir = tempfile::tempdir().expect("tempdir");
        let other = open(other_dir.path());
        let mut moved = small_map();
        moved.upsert_node(Node::pose(
            NodeId(20),
            NodeId(2),
            "pose-2",
            [0.0, 30.0, 1.5],
            0.0,
        ));
        other.apply(&moved).expect("ingest");
        load_or_build_index(&other).expect("the other store's parts");
        // Its parts beside this store's records, under the same stamp (nodes revision 1).
        let key = parts_name().into_bytes();
        let parts = other
            .raw()
            .cache_tree("derived")
            .and_then(|tree| tree.get(&key))
            .expect("read")
            .expect("stored parts");
        store
            .raw()
            .cache_tree("derived")
            .and_then(|tree| tree.insert(&key, &parts))
            .expect("written");

        let (index, source) = load_or_build_index(&store).expect("built");
        assert_eq!(source, IndexSource::Built);
        assert_eq!(
            answers(&index),
            answers(&PoseIndex::build(&store).expect("build"))
        );
        assert!(index.localize([0.0, 29.0, 1.5, 0.0], 5.0).is_err());
        let (_, source) = load_or_build_index(&store).expect("again");
        assert_eq!(source, IndexSource::Stored);
    }
}
