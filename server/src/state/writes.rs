//! The writes in flight, counted so that shutdown can wait for them before it flushes the store.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use tokio::sync::Notify;

#[derive(Default)]
struct Counter {
    in_flight: AtomicUsize,
    done: Notify,
}

/// The count of writes in flight.
#[derive(Default)]
pub(crate) struct Writes(Arc<Counter>);

impl Writes {
    /// Counts a write in flight until the guard drops.
    pub fn guard(&self) -> WriteGuard {
        self.0.in_flight.fetch_add(1, Ordering::SeqCst);
        WriteGuard(self.0.clone())
    }

    /// Waits until no write is in flight.
    pub async fn finished(&self) {
        loop {
            let notified = self.0.done.notified();
            if self.0.in_flight.load(Ordering::SeqCst) == 0 {
                return;
            }
            notified.await;
        }
    }
}

/// A write in flight ([`Writes::guard`]).
pub(crate) struct WriteGuard(Arc<Counter>);

impl Drop for WriteGuard {
    fn drop(&mut self) {
        if self.0.in_flight.fetch_sub(1, Ordering::SeqCst) == 1 {
            self.0.done.notify_waiters();
        }
    }
}
