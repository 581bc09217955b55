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
    /// next flush that succeeds, and by a request to retry a revision it covers.
    failed: Option<(u64, sled::Error)>,
    stopping: bool,
    /// The thread ended without being asked to (it panicked): nothing more is flushed here.
    stopped: bool,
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

    /// Asks for everything committed up to `revision` to be made durable; a revision the last
    /// failed flush was to cover is tried again. Returns false when the thread has stopped:
    /// the caller must flush itself.
    pub(crate) fn request(&self, revision: u64) -> bool {
        let mut state = self.shared.lock();
        if state.stopped {
            return false;
        }
        let retry = state
            .failed
            .as_ref()
            .is_some_and(|(covering, _)| revision <= *covering);
        if retry {
            state.failed = None;
        }
        if revision > state.requested || retry {
            state.requested = state.requested.max(revision);
            self.shared.changed.notify_all();
        }
        true
    }

    /// Notes that the writer flushed everything up to `revision` itself.
    pub(crate) fn flushed(&self, revision: u64) {
        let mut state = self.shared.lock();
        state.durable = state.durable.max(revision);
        if state
            .failed
            .as_ref()
            .is_some_and(|(covering, _)| *covering <= revision)
        {
            state.failed = None;
        }
        self.shared.changed.notify_all();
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
            if state.stopped {
                return Err(Error::Engine(sled::Error::Io(std::io::Error::other(
                    "the background flusher stopped before the write was durable",
                ))));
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

/// Marks the flusher stopped if its thread unwinds, so that no waiter waits for it forever.
struct StopGuard<'a>(&'a Shared);

impl Drop for StopGuard<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.lock().stopped = true;
            self.0.changed.notify_all();
        }
    }
}

/// The flusher's loop: flush whenever a revision is requested beyond the durable one; on
/// stopping, one last flush for what is still requested.
fn run(shared: &Shared, db: &sled::Db) {
    let _guard = StopGuard(shared);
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
        let started = std::time::Instant::now();
        let flushed = db.flush();
        crate::metric::flush("background", started.elapsed().as_secs_f64());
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

#[cfg(test)]
mod tests {
    use super::*;

    fn flusher() -> (sled::Db, Flusher) {
        let db = sled::Config::new().temporary(true).open().expect("a db");
        let flusher = Flusher::start(db.clone()).expect("a flusher");
        (db, flusher)
    }

    /// As if the flush asked for up to `revision` had failed.
    fn fail_up_to(flusher: &Flusher, revision: u64) {
        let mut state = flusher.shared.lock();
        state.requested = revision;
        state.failed = Some((revision, sled::Error::Unsupported("disk gone".to_owned())));
    }

    #[test]
    fn a_requested_revision_is_waited_for_and_one_never_requested_is_not() {
        let (db, flusher) = flusher();
        db.insert(b"k", b"v").expect("insert");
        assert!(flusher.request(3));
        flusher.wait(3).expect("durable");
        flusher.wait(2).expect("covered by the flush of 3");
        // Never requested here: the batch that wrote it flushed it.
        flusher.wait(9).expect("not the flusher's");
        assert!(flusher.request(9));
        flusher.wait(9).expect("durable");
    }

    #[test]
    fn a_failed_flush_is_reported_to_its_waiters_and_tried_again_on_request() {
        let (_db, flusher) = flusher();
        fail_up_to(&flusher, 4);
        let error = flusher.wait(4).expect_err("the flush failed");
        assert!(error.to_string().contains("disk gone"), "{error}");
        // Asking for the same revision again flushes again, and this time it succeeds.
        assert!(flusher.request(4));
        flusher.wait(4).expect("flushed on the retry");
    }

    #[test]
    fn a_writer_that_flushed_itself_clears_a_failure_it_covers() {
        let (_db, flusher) = flusher();
        fail_up_to(&flusher, 4);
        flusher.flushed(5);
        flusher.wait(4).expect("durable since the writer's flush");
    }

    #[test]
    fn a_stopped_flusher_refuses_requests_and_fails_its_waiters() {
        let (_db, mut flusher) = flusher();
        // The thread ends, as if it had panicked.
        flusher.shared.lock().stopping = true;
        flusher.shared.changed.notify_all();
        if let Some(thread) = flusher.thread.take() {
            thread.join().expect("the thread ends");
        }
        {
            let mut state = flusher.shared.lock();
            state.requested = 7;
            state.stopped = true;
        }
        assert!(!flusher.request(8), "the caller must flush itself");
        let error = flusher.wait(7).expect_err("nothing flushes it");
        assert!(error.to_string().contains("stopped"), "{error}");
    }
}
