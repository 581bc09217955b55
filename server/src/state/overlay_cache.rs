//! The newest overlay any plan brought up to date: planners start from it, and give theirs back
//! when it is newer, so that a write is customised once, not once per planner.

use std::sync::{Arc, PoisonError, RwLock};

use spade_planner::Overlay;

/// The newest overlay known.
pub(crate) struct OverlayCache {
    newest: RwLock<Arc<Overlay>>,
}

impl OverlayCache {
    /// The cache of `overlay`.
    pub fn new(overlay: Overlay) -> OverlayCache {
        OverlayCache {
            newest: RwLock::new(Arc::new(overlay)),
        }
    }

    /// The newest overlay.
    pub fn newest(&self) -> Arc<Overlay> {
        self.newest
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Keeps `overlay` if it is newer than the one kept.
    pub fn offer(&self, overlay: &Arc<Overlay>) {
        let mut newest = self.newest.write().unwrap_or_else(PoisonError::into_inner);
        if overlay.revision() > newest.revision() {
            *newest = overlay.clone();
        }
    }
}
