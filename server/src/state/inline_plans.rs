//! Plans run on the async worker that took the request: a handful at once, so that one worker is
//! always free for I/O, health and streams however many plans run.

use tokio::sync::{Semaphore, SemaphorePermit};

/// The slots of plans on the async workers.
pub(crate) struct InlinePlans(Semaphore);

impl InlinePlans {
    /// At most `slots` plans at once ([`serve`](crate::serve) gives one fewer than the workers).
    pub fn new(slots: usize) -> InlinePlans {
        InlinePlans(Semaphore::new(slots))
    }

    /// A slot, or `None` when every slot is taken.
    ///
    /// Why plans may run inline at all: handing a short plan to the blocking pool and back costs
    /// two thread wake-ups, each a halted vCPU on an idle VM (the gRPC suite, BENCHMARKS.md).
    pub fn try_take(&self) -> Option<SemaphorePermit<'_>> {
        self.0.try_acquire().ok()
    }
}
