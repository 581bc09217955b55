//! Flushes off the writer's thread: a batch committed by [`Store::apply_unflushed`] is
//! visible at once and made durable by a background thread, while the writer does other work
//! (plans its route); [`Store::wait_flushed`] then waits for what is left of the flush.
//!
//! The thread keeps two revisions: the highest one asked to be durable and the highest one
//! known durable. A flush makes durable everything committed before it started, so each pass
//! flushes once for every request posted meanwhile (a group commit).
//!
//! [`Store::apply_unflushed`]: crate::Store::apply_unflushed
//! [`Store::wait_flushed`]: crate::Store::wait_flushed

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

use crate::{Error, Result};

/// The background flusher of one store's records database.
pub(crate) struct Flusher {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

struct Shared {
    state: Mutex<State>,
    changed: Condvar,
}

#[derive(Default)]
struct State {
    /// The highest revision asked to be durable.
    requested: u64,
    /// The highest revision a finished flush covered.
    durable: u64,
    /// The last flush's failure, with the highest revision it was to cover; cleared by the
    /// next flush that succeeds.
    failed: Option<(u64, sled::Error)>,
    stopping: bool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Flusher {
    /// Starts the thread that flushes `db`.
    ///
    /// # Errors
    /// [`Error::Engine`] if the operating system refuses a thread.
    pub(crate) fn start(db: sled::Db) -> Result<Flusher> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State::default()),
            changed: Condvar::new(),
        });
        let worker = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("spade-flusher".to_owned())
            .spawn(move || run(&worker, &db))
            .map_err(|error| Error::Engine(sled::Error::Io(error)))?;
        Ok(Flusher {
            shared,
            thread: Some(thread),
        })
    }

    /// Asks for everything committed up to `revision` to be made durable.
    pub(crate) fn request(&self, revision: u64) {
        let mut state = self.shared.lock();
        if revision > state.requested {
            state.requested = revision;
            self.shared.changed.notify_all();
        }
    }

    /// Waits until `revision` is durable. A revision never requested here was flushed by the
    /// batch that wrote it.
    ///
    /// # Errors
    /// [`Error::Engine`] with the flush's failure when the flush meant to cover `revision`
    /// failed.
    pub(crate) fn wait(&self, revision: u64) -> Result<()> {
        let mut state = self.shared.lock();
        loop {
            if revision > state.requested || revision <= state.durable {
                return Ok(());
            }
            if let Some((covering, error)) = &state.failed
                && revision <= *covering
            {
                return Err(Error::Engine(error.clone()));
            }
            state = self
                .shared
                .changed
                .wait(state)
                .unwrap_or_else(PoisonError::into_inner);
        }
    }
}

impl Drop for Flusher {
    fn drop(&mut self) {
        self.shared.lock().stopping = true;
        self.shared.changed.notify_all();
        if let Some(thread) = self.thread.take() {
            // The thread only flushes; a panic there has nothing left to report.
            let _ = thread.join();
        }
    }
}

/// The flusher's loop: flush whenever a revision is requested beyond the durable one; on
/// stopping, one last flush for what is still requested.
fn run(shared: &Shared, db: &sled::Db) {
    let mut state = shared.lock();
    loop {
        let pending = state.requested > state.durable
            && state
                .failed
                .as_ref()
                .is_none_or(|(covering, _)| state.requested > *covering);
        if !pending {
            if state.stopping {
                return;
            }
            state = shared
                .changed
                .wait(state)
                .unwrap_or_else(PoisonError::into_inner);
            continue;
        }
        let target = state.requested;
        drop(state);
        let flushed = db.flush();
        state = shared.lock();
        match flushed {
            Ok(_) => {
                state.durable = state.durable.max(target);
                state.failed = None;
            }
            Err(error) => {
                tracing::error!(revision = target, %error, "background flush failed");
                state.failed = Some((target, error));
            }
        }
        shared.changed.notify_all();
    }
}
