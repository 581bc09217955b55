//! The session's Blocked writes: each decision's edges in one batch (one revision). A write a
//! route follows from is committed first and handed to the host to be made durable beside it
//! ([`PendingDurable`]); a write no route follows from is durable before the call returns.

use std::time::Instant;

use spade_model::read::{SceneWrite, StatusWrite};
use spade_model::{EdgeId, TraversalStatus};

use super::{BlockedEdge, Navigation};
use crate::error::{NavigationError, Result};
use crate::event::micros_since;

/// A status write the session committed (every read sees it, the session's own plans
/// included) and gave the robot a route after, not yet known durable: the host waits for it
/// ([`PendingDurable::wait`]) beside the robot acting on the route, and says when it is durable.
///
/// The edges count as blocked by the session from the commit on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PendingDurable {
    /// The revision the write created (the scene's current one if every edge had its status
    /// already).
    pub revision: u64,
    /// The step of the event that follows from it ([`Event::pending_durable`](crate::Event::pending_durable)
    /// is this revision); `None` when the decision failed before it logged an event.
    pub step: Option<u64>,
    /// The edges it marked Blocked, in the order written.
    pub edges: Vec<EdgeId>,
    /// The first of `edges`: an error of the write names it.
    first: EdgeId,
    /// When the event's decision started (the commit, for a write no event carries).
    started: Instant,
}

impl PendingDurable {
    /// Waits until the write is durable ([`SceneWrite::wait_flushed`]; at once on a scene whose
    /// writes are durable when committed). Answers the microseconds from the start of the
    /// event's decision until now: the time until the write was durable, as the host saw it.
    ///
    /// # Errors
    /// [`NavigationError::NotDurable`] if the flush meant to make it durable failed.
    pub fn wait<S: SceneWrite>(&self, scene: &mut S) -> Result<u64> {
        scene
            .wait_flushed(self.revision)
            .map_err(|error| NavigationError::NotDurable {
                revision: self.revision,
                edge_id: self.first,
                source: Box::new(error),
            })?;
        Ok(micros_since(self.started))
    }
}

/// The error of a status write, naming `edge_id`.
pub(super) fn write_error<E: std::error::Error + Send + Sync + 'static>(
    edge_id: EdgeId,
) -> impl FnOnce(E) -> NavigationError {
    move |error| NavigationError::Write {
        edge_id,
        source: Box::new(error),
    }
}

/// The status writes of `blocked`: each edge Blocked, with its reason.
fn status_writes(blocked: &[BlockedEdge]) -> Vec<StatusWrite<'_>> {
    blocked
        .iter()
        .map(|edge| StatusWrite {
            edge_id: edge.edge_id,
            status: TraversalStatus::Blocked,
            reason: &edge.reason,
        })
        .collect()
}

impl Navigation {
    /// The status writes the session committed and has not handed over yet, oldest first: the
    /// host waits for each ([`PendingDurable::wait`], on a blocking thread or after the call)
    /// and tells the robot once it is durable. Call it after every call that may write
    /// (reports and localisations); a write not taken is still made durable by the scene, but
    /// nobody is told.
    pub fn take_pending_durable(&mut self) -> Vec<PendingDurable> {
        let mut pending = std::mem::take(&mut self.pending);
        pending.append(&mut self.uncarried);
        pending
    }

    /// Marks every edge of `blocked` Blocked in one write (one revision), each with its reason,
    /// committed but not yet durable: the route that follows is given at once, and the write
    /// handed to the host ([`Navigation::take_pending_durable`]) with the next event logged.
    pub(super) fn commit_blocked<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        blocked: Vec<BlockedEdge>,
    ) -> Result<()> {
        let Some(first) = blocked.first().map(|edge| edge.edge_id) else {
            return Ok(());
        };
        let started = Instant::now();
        let committed = scene
            .commit_edge_statuses(&status_writes(&blocked))
            .map_err(write_error(first));
        self.spent.write_micros += micros_since(started);
        let revision = committed?;
        self.uncarried.push(PendingDurable {
            revision,
            step: None,
            edges: blocked.iter().map(|edge| edge.edge_id).collect(),
            first,
            started,
        });
        self.remember_blocked(blocked);
        Ok(())
    }

    /// Marks `blocked` Blocked in one durable write (no route follows from it, so nothing waits
    /// beside it), with its reason.
    pub(super) fn block_durably<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        blocked: BlockedEdge,
    ) -> Result<()> {
        let started = Instant::now();
        let written = scene
            .set_edge_statuses(&status_writes(std::slice::from_ref(&blocked)))
            .map_err(write_error(blocked.edge_id));
        self.spent.write_micros += micros_since(started);
        written?;
        self.remember_blocked(vec![blocked]);
        Ok(())
    }

    fn remember_blocked(&mut self, blocked: Vec<BlockedEdge>) {
        for edge in blocked {
            self.blocked.insert(edge.edge_id, edge);
        }
    }

    /// Hands the writes committed since the last event to the event being logged as `step`
    /// (started at `started`); answers the newest one's revision, the event's
    /// [`Event::pending_durable`](crate::Event::pending_durable).
    pub(super) fn carry_commits(&mut self, step: u64, started: Instant) -> Option<u64> {
        let mut newest = None;
        for mut pending in self.uncarried.drain(..) {
            pending.step = Some(step);
            pending.started = started;
            newest = newest.max(Some(pending.revision));
            self.pending.push(pending);
        }
        newest
    }

    /// Writes committed by a decision that failed before logging an event stay pending
    /// without one.
    pub(super) fn release_uncarried(&mut self) {
        self.pending.append(&mut self.uncarried);
    }
}
