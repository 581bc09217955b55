//! [`SceneWrite`] for the store: a status change is one batch, one revision, one change record
//! that keeps the reason.

use spade_model::read::SceneWrite;
use spade_model::{EdgeId, Relation, TraversalStatus};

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
        let Some(mut edge) = self.edge(edge_id)? else {
            return Err(Error::EdgeNotFound { edge_id });
        };
        let relation = edge.relation.kind();
        let Relation::Traversable {
            status: current, ..
        } = &mut edge.relation
        else {
            return Err(Error::NotTraversable { edge_id, relation });
        };
        *current = status;
        let mut batch = WriteBatch::new(STATUS_SESSION).with_reason(reason);
        batch.upsert_edge(edge);
        Ok(self.apply(&batch)?.revision)
    }
}

impl SceneWrite for Store {
    type WriteError = Error;

    /// As [`Store::set_edge_status`].
    fn set_edge_status(
        &mut self,
        edge_id: EdgeId,
        status: TraversalStatus,
        reason: &str,
    ) -> Result<u64> {
        Store::set_edge_status(self, edge_id, status, reason)
    }
}
