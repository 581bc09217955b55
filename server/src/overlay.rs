//! The exact planner's overlay at open: from the copy the store keeps in its cache, brought up
//! to the store's revision from the change records (customising only the cells they touch),
//! else built from the local graphs (and the copy written).
//!
//! The copy is written when the overlay is built and when the server stops, so a restart after a
//! clean stop reads it as is and one after a crash customises what changed since. A missing,
//! damaged or unusable copy is never an error: the overlay is built as without one.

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
