//! [`SceneWrite`] for the store: a status change is one batch, one revision, one change record
//! that keeps the reason.

use spade_model::read::{SceneWrite, StatusWrite};
use spade_model::{Edge, EdgeId, Relation, TraversalStatus};

use crate::{Error, Result, Store, WriteBatch};

/// The session label of status writes made through [`SceneWrite`]: the change records of
/// obstruction reports are told apart from mapping sessions by it.
pub const STATUS_SESSION: &str = "navigation";

impl Store {
    /// Writes the edge back with the new status in a batch of session [`STATUS_SESSION`] and
    /// reason `reason`; an edge that already has the status writes nothing and answers the
    /// current revision.
    ///
    /// # Errors
    /// [`Error::EdgeNotFound`], [`Error::NotTraversable`] for an edge of another relation,
    /// [`Error::TooLong`] for a reason longer than [`crate::MAX_TEXT_BYTES`], and the errors of
    /// [`Store::apply`].
    pub fn set_edge_status(
        &self,
        edge_id: EdgeId,
        status: TraversalStatus,
        reason: &str,
    ) -> Result<u64> {
        self.set_edge_statuses(&[StatusWrite {
            edge_id,
            status,
            reason,
        }])
    }

    /// Writes the edges back with their new statuses in one batch of session
    /// [`STATUS_SESSION`]: one revision, one change record, all or nothing. The record's reason
    /// is the one write's reason, or for several `edge <id> <Status>: <reason>` for each edge
    /// that changes, joined by `; `. Edges that already have their status are left out; when
    /// none is left, nothing is written and the current revision is answered.
    ///
    /// # Errors
    /// As [`Store::set_edge_status`] for any of the edges, [`Error::TooLong`] when the joined
    /// reason is longer than [`crate::MAX_TEXT_BYTES`]; then nothing is written.
    pub fn set_edge_statuses(&self, writes: &[StatusWrite<'_>]) -> Result<u64> {
        Ok(self.apply(&self.status_batch(writes)?)?.revision)
    }

    /// As [`Store::set_edge_statuses`], unless `deadline` has passed when the write is about to
    /// commit: then nothing is written and the answer is `None` ([`Store::apply_before`]).
    ///
    /// # Errors
    /// As [`Store::set_edge_statuses`].
    pub fn set_edge_statuses_before(
        &self,
        writes: &[StatusWrite<'_>],
        deadline: std::time::Instant,
    ) -> Result<Option<u64>> {
        let commit = self.apply_before(&self.status_batch(writes)?, deadline)?;
        Ok(commit.map(|commit| commit.revision))
    }

    /// As [`Store::set_edge_statuses`], but returns once the write is committed (every read
    /// sees it), before it is durable: [`Store::wait_flushed`] with the revision returned
    /// waits for that ([`Store::apply_unflushed`]).
    ///
    /// # Errors
    /// As [`Store::set_edge_statuses`], but for the flush's.
    pub fn commit_edge_statuses(&self, writes: &[StatusWrite<'_>]) -> Result<u64> {
        Ok(self.apply_unflushed(&self.status_batch(writes)?)?.revision)
    }

    /// The batch of [`Store::set_edge_statuses`]; empty when every edge has its status.
    fn status_batch(&self, writes: &[StatusWrite<'_>]) -> Result<WriteBatch> {
        let mut changed: Vec<(Edge, &StatusWrite<'_>)> = Vec::with_capacity(writes.len());
        for write in writes {
            let edge_id = write.edge_id;
            let staged = changed
                .iter_mut()
                .find(|(edge, _)| edge.id == edge_id)
                .map(|(edge, _)| edge.clone());
            let mut edge = match staged {
                Some(edge) => edge,
                None => self.edge(edge_id)?.ok_or(Error::EdgeNotFound { edge_id })?,
            };
            let relation = edge.relation.kind();
            let Relation::Traversable {
                status: current, ..
            } = &mut edge.relation
            else {
                return Err(Error::NotTraversable { edge_id, relation });
            };
            if *current == write.status {
                continue;
            }
            *current = write.status;
            changed.retain(|(staged, _)| staged.id != edge_id);
            changed.push((edge, write));
        }
        let reason = match (writes, changed.as_slice()) {
            ([only], _) => only.reason.to_owned(),
            (_, [(_, only)]) => only.reason.to_owned(),
            (_, several) => several
                .iter()
                .map(|(edge, write)| {
                    format!("edge {} {:?}: {}", edge.id, write.status, write.reason)
                })
                .collect::<Vec<_>>()
                .join("; "),
        };
        let mut batch = WriteBatch::new(STATUS_SESSION).with_reason(&reason);
        for (edge, _) in changed {
            batch.upsert_edge(edge);
        }
        Ok(batch)
    }
}

impl SceneWrite for Store {
    type WriteError = Error;

    /// As [`Store::set_edge_statuses`] ([`SceneWrite::set_edge_status`] is one such write).
    fn set_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> Result<u64> {
        Store::set_edge_statuses(self, writes)
    }

    /// As [`Store::commit_edge_statuses`].
    fn commit_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> Result<u64> {
        Store::commit_edge_statuses(self, writes)
    }

    /// As [`Store::wait_flushed`].
    fn wait_flushed(&mut self, revision: u64) -> Result<()> {
        Store::wait_flushed(self, revision)
    }
}
