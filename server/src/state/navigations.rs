//! The navigation streams open, at most [`Limits::max_navigations`](crate::Limits) at once.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The count of navigation streams open, and its limit.
pub(crate) struct Navigations {
    open: Arc<AtomicUsize>,
    limit: usize,
}

impl Navigations {
    /// No stream open; at most `limit` at once.
    pub fn new(limit: usize) -> Navigations {
        Navigations {
            open: Arc::new(AtomicUsize::new(0)),
            limit,
        }
    }

    /// Takes a slot, or `None` when `limit` streams are open.
    pub fn take(&self) -> Option<NavigationSlot> {
        self.open
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |open| {
                (open < self.limit).then_some(open + 1)
            })
            .ok()
            .map(|_| NavigationSlot(self.open.clone()))
    }

    /// How many streams are open now.
    pub fn open(&self) -> usize {
        self.open.load(Ordering::SeqCst)
    }

    /// The most streams open at once.
    pub fn limit(&self) -> usize {
        self.limit
    }
}

/// A navigation stream open ([`Navigations::take`]) until it drops.
pub(crate) struct NavigationSlot(Arc<AtomicUsize>);

impl Drop for NavigationSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}
