//! The exact planner's overlay at open: from the copy the store keeps in its cache, brought up
//! to the store's revision from the change records (customising only the cells they touch),
//! else built from the local graphs (and the copy written).
//!
//! The copy is written when the overlay is built and when the server stops, so a restart after a
//! clean stop reads it as is and one after a crash customises what changed since. A missing,
//! damaged or unusable copy is never an error: the overlay is built as without one. A copy of
//! another store, or of another history of this one (its records restored from a backup beside
//! a newer cache), is never read, whatever its revision: the store answers only copies of the
//! records' own lineage ([`Store::get_derived`]), so that the change records a copy is brought up
//! to date from are those of the history it was built from.

use spade_planner::{OVERLAY_PARTS_VERSION, Overlay, OverlayParts, PlanError};
use spade_storage::Store;

/// Where [`load_or_build_overlay`] got the overlay from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OverlaySource {
    /// The stored copy, current for the store's revision.
    Stored,
    /// The stored copy, customised again where the store changed since it was written.
    Updated {
        /// Cells customised again.
        cells: usize,
    },
    /// Built from the local graphs (no usable copy); the copy was then written.
    Built,
}

/// The name the overlay is stored under in the store's derived data: a new layout is a new
/// name, so an archive of the old one is never read as it.
pub fn overlay_name() -> String {
    format!("planner.overlay_parts.v{OVERLAY_PARTS_VERSION}")
}

/// The overlay of the store's current revision (see the module docs).
///
/// # Errors
/// [`PlanError::Scene`] if the store cannot be read. A stored copy that fails to decode or does
/// not hold together is logged and rebuilt, not returned as an error.
pub fn load_or_build_overlay(store: &Store) -> Result<(Overlay, OverlaySource), PlanError> {
    let name = overlay_name();
    match store.get_derived::<OverlayParts>(&name) {
        Ok(Some((stamp, parts))) => match Overlay::from_parts(parts) {
            Some(stored) if stamp == stored.revision() => {
                let (overlay, customised) = stored.updated(store)?;
                let source = if overlay.revision() == stored.revision() {
                    OverlaySource::Stored
                } else {
                    OverlaySource::Updated {
                        cells: customised.cells,
                    }
                };
                return Ok((overlay, source));
            }
            Some(_) | None => {
                tracing::warn!("the stored overlay does not hold together; building it again");
            }
        },
        Ok(None) => tracing::debug!("no stored overlay"),
        Err(error) => tracing::warn!(%error, "the stored overlay is damaged; building it again"),
    }
    let (overlay, _) = Overlay::build(store)?;
    save_overlay(store, &overlay);
    Ok((overlay, OverlaySource::Built))
}

/// Writes `overlay` to the store's cache, stamped with its revision; a failure is logged (the
/// next open builds or updates the overlay instead).
pub fn save_overlay(store: &Store, overlay: &Overlay) {
    if let Err(error) = store.put_derived(&overlay_name(), overlay.revision(), &overlay.to_parts())
    {
        tracing::warn!(%error, "cannot store the overlay; the next open builds it again");
    }
}

#[cfg(test)]
mod tests {
    use spade_model::read::StatusWrite;
    use spade_model::{Edge, EdgeId, NodeId, Relation, RelationKind, TraversalStatus};
    use spade_sim::{City, IrregularConfig};
    use spade_storage::WriteBatch;

    use super::*;

    /// An irregular city (Level-0s in pieces, crossings without Target-Target edges) in a store.
    fn stored_city(dir: &std::path::Path) -> (City, Store) {
        let city = City::irregular(&IrregularConfig {
            targets: 30,
            seed: 9,
            extra_edges: 1,
        });
        let store = spade_migrations::open(dir).expect("a new store");
        let mut batch = WriteBatch::new("fixture");
        for node in &city.nodes {
            batch.upsert_node(node.clone());
        }
        for edge in &city.edges {
            batch.upsert_edge(edge.clone());
        }
        store.apply(&batch).expect("the city commits");
        (city, store)
    }

    fn rebuilt(store: &Store) -> OverlayParts {
        Overlay::build(store).expect("builds").0.to_parts()
    }

    #[test]
    fn the_stored_overlay_is_read_as_is_then_customised_where_the_store_changed() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let (city, store) = stored_city(dir.path());
        let (built, source) = load_or_build_overlay(&store).expect("built");
        assert_eq!(source, OverlaySource::Built);
        let (again, source) = load_or_build_overlay(&store).expect("read");
        assert_eq!(source, OverlaySource::Stored);
        assert_eq!(again.to_parts(), built.to_parts());

        // A status write, a cost change and a new crossing: the stored copy is stale.
        let traversable: Vec<&Edge> = city
            .edges
            .iter()
            .filter(|edge| edge.relation.kind() == RelationKind::Traversable)
            .collect();
        store
            .set_edge_statuses(&[StatusWrite {
                edge_id: traversable[3].id,
                status: TraversalStatus::Blocked,
                reason: "test",
            }])
            .expect("a status write");
        let mut batch = WriteBatch::new("fixture");
        let mut cheaper = traversable[7].clone();
        if let Relation::Traversable { cost, .. } = &mut cheaper.relation {
            *cost *= 0.5;
        }
        batch.upsert_edge(cheaper);
        let poses: Vec<NodeId> = city
            .nodes
            .iter()
            .filter(|node| node.layer() == spade_model::Layer::Pose)
            .map(|node| node.id)
            .collect();
        batch.upsert_edge(Edge::new(
            EdgeId(city.edges.len() as u64 + 1),
            poses[0],
            poses[poses.len() - 1],
            Relation::traversable(500.0),
        ));
        store.apply(&batch).expect("a batch");
        let (updated, source) = load_or_build_overlay(&store).expect("updated");
        assert!(
            matches!(source, OverlaySource::Updated { cells } if cells > 0 && cells < 30),
            "{source:?}"
        );
        assert_eq!(updated.revision(), store.revision().expect("readable"));
        assert_eq!(updated.to_parts(), rebuilt(&store));
        save_overlay(&store, &updated);

        // A new pose joined to a street pose, and an edge removed.
        let street = city
            .nodes
            .iter()
            .find(|node| node.layer() == spade_model::Layer::Pose)
            .expect("a pose");
        let pose = spade_model::Node::pose(
            NodeId(city.nodes.len() as u64 + 100),
            street.parent.expect("a level"),
            "added",
            [
                street.position[0] + 2.0,
                street.position[1],
                street.position[2],
            ],
            0.0,
        );
        let mut batch = WriteBatch::new("fixture");
        batch.upsert_node(pose.clone());
        batch.upsert_edge(Edge::new(
            EdgeId(city.edges.len() as u64 + 2),
            pose.id,
            street.id,
            Relation::traversable(2.0),
        ));
        batch.delete_edge(traversable[11].id);
        store.apply(&batch).expect("a batch");
        let (updated, source) = load_or_build_overlay(&store).expect("updated");
        assert!(
            matches!(source, OverlaySource::Updated { .. }),
            "{source:?}"
        );
        assert_eq!(updated.to_parts(), rebuilt(&store));
    }

    #[test]
    fn a_damaged_or_foreign_stored_overlay_is_built_again() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let (_, store) = stored_city(dir.path());
        let (built, _) = load_or_build_overlay(&store).expect("built");
        // Not an overlay at all under the overlay's name.
        store
            .put_derived(&overlay_name(), built.revision(), &vec![1u64, 2, 3])
            .expect("written");
        let (again, source) = load_or_build_overlay(&store).expect("rebuilt");
        assert_eq!(source, OverlaySource::Built);
        assert_eq!(again.to_parts(), built.to_parts());
        // An overlay of a later revision than the store's (a store restored from a backup).
        let mut later = built.to_parts();
        later.revision += 10;
        store
            .put_derived(&overlay_name(), later.revision, &later)
            .expect("written");
        let (again, _) = load_or_build_overlay(&store).expect("rebuilt");
        assert_eq!(again.revision(), store.revision().expect("readable"));
        assert_eq!(again.to_parts(), built.to_parts());
    }

    #[test]
    fn an_overlay_of_another_store_is_built_again_even_when_its_revision_is_lower() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let (city, store) = stored_city(dir.path());
        let other_dir = tempfile::tempdir().expect("a temporary folder");
        let (_, other) = stored_city(other_dir.path());
        load_or_build_overlay(&other).expect("the other store's overlay");
        // This store moves on to revision 2; the other's copy, of revision 1, goes beside it.
        let edge = city
            .edges
            .iter()
            .find(|edge| edge.relation.kind() == RelationKind::Traversable)
            .expect("a traversable edge");
        store
            .set_edge_status(edge.id, TraversalStatus::Blocked, "test")
            .expect("a status write");
        let key = overlay_name().into_bytes();
        let copy = other
            .raw()
            .cache_tree("derived")
            .and_then(|tree| tree.get(&key))
            .expect("read")
            .expect("a stored overlay");
        store
            .raw()
            .cache_tree("derived")
            .and_then(|tree| tree.insert(&key, &copy))
            .expect("written");

        let (overlay, source) = load_or_build_overlay(&store).expect("built");
        assert_eq!(source, OverlaySource::Built);
        assert_eq!(overlay.to_parts(), rebuilt(&store));
        let (_, source) = load_or_build_overlay(&store).expect("read");
        assert_eq!(source, OverlaySource::Stored);
    }
}
