//! The session's Blocked writes: each decision's edges in one batch (one revision), counted as
//! blocked by the session only once durable; and the error that names the edge a write failed on.

use std::time::Instant;

use spade_model::read::{SceneWrite, StatusWrite};
use spade_model::{EdgeId, TraversalStatus};

use super::{BlockedEdge, Navigation};
use crate::error::{NavigationError, Result};
use crate::event::micros_since;

/// A status write committed but maybe not yet durable: its revision and the edges it
/// blocked.
#[derive(Debug)]
pub(super) struct Unflushed {
    revision: u64,
    /// The first of `blocked`: an error of the write names it.
    first: EdgeId,
    blocked: Vec<BlockedEdge>,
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

impl Navigation {
    /// Marks one edge Blocked in one durable write, with its reason.
    pub(super) fn block<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        blocked: BlockedEdge,
    ) -> Result<()> {
        self.block_all(scene, vec![blocked])
    }

    /// Marks every edge of `blocked` Blocked in one durable write (one revision), each with
    /// its reason.
    fn block_all<S: SceneWrite>(&mut self, scene: &mut S, blocked: Vec<BlockedEdge>) -> Result<()> {
        let unflushed = self.commit_all(scene, blocked)?;
        self.wait_flushed(scene, unflushed)
    }

    /// Marks every edge of `blocked` Blocked in one write (one revision), each with its reason,
    /// committed but not yet durable: what follows (the replan) reads it while the store
    /// flushes, and [`Navigation::wait_flushed`] must come before anything is told of it.
    pub(super) fn commit_all<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        blocked: Vec<BlockedEdge>,
    ) -> Result<Option<Unflushed>> {
        let Some(first) = blocked.first().map(|edge| edge.edge_id) else {
            return Ok(None);
        };
        let writes: Vec<StatusWrite<'_>> = blocked
            .iter()
            .map(|edge| StatusWrite {
                edge_id: edge.edge_id,
                status: TraversalStatus::Blocked,
                reason: &edge.reason,
            })
            .collect();
        let started = Instant::now();
        let committed = scene
            .commit_edge_statuses(&writes)
            .map_err(write_error(first));
        self.spent.write_micros += micros_since(started);
        let revision = committed?;
        Ok(Some(Unflushed {
            revision,
            first,
            blocked,
        }))
    }

    /// Waits until the write of [`Navigation::commit_all`] (if it wrote anything) is durable,
    /// and only then counts its edges as blocked by this session; the wait counts as the
    /// write's time.
    pub(super) fn wait_flushed<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        unflushed: Option<Unflushed>,
    ) -> Result<()> {
        let Some(unflushed) = unflushed else {
            return Ok(());
        };
        let started = Instant::now();
        let flushed = scene
            .wait_flushed(unflushed.revision)
            .map_err(write_error(unflushed.first));
        self.spent.write_micros += micros_since(started);
        flushed?;
        for edge in unflushed.blocked {
            self.blocked.insert(edge.edge_id, edge);
        }
        Ok(())
    }
}
