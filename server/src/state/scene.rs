//! The shared store as the planner reads it and the navigation writes statuses through it.

use std::sync::Arc;

use spade_model::read::{SceneRead, SceneWrite, StatusWrite};
use spade_model::{CsrGraph, Edge, Node, NodeId, Scope, TaskMode};
use spade_storage::Store;

/// The shared store as a scene (the store's methods take `&self`; the traits' writer takes
/// `&mut`, which this handle lends without owning the store).
pub(crate) struct SharedScene<'a>(pub &'a Store);
impl SceneRead for SharedScene<'_> {
    type Error = spade_storage::Error;

    fn node(&self, node_id: NodeId) -> Result<Option<Node>, Self::Error> {
        self.0.node(node_id)
    }

    fn children(&self, scope: Scope) -> Result<Vec<NodeId>, Self::Error> {
        self.0.children(scope)
    }

    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>, Self::Error> {
        self.0.child_by_name(scope, name)
    }

    fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>, Self::Error> {
        self.0.nodes_by_class(class)
    }

    fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<Arc<CsrGraph>, Self::Error> {
        self.0.local_graph(scope, mode)
    }

    fn for_each_node(&self, visit: &mut dyn FnMut(&Node)) -> Result<(), Self::Error> {
        SceneRead::for_each_node(self.0, visit)
    }

    fn for_each_edge(&self, visit: &mut dyn FnMut(&Edge)) -> Result<(), Self::Error> {
        SceneRead::for_each_edge(self.0, visit)
    }

    fn revision(&self) -> Result<u64, Self::Error> {
        self.0.revision()
    }

    fn changes_since(
        &self,
        revision: u64,
    ) -> Result<Option<spade_model::read::SceneChanges>, Self::Error> {
        self.0.changes_since(revision)
    }

    fn crossing_scopes(&self, mode: TaskMode) -> Result<Vec<Scope>, Self::Error> {
        self.0.crossing_scopes(mode)
    }
}

impl SceneWrite for SharedScene<'_> {
    type WriteError = spade_storage::Error;

    fn set_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> Result<u64, Self::WriteError> {
        self.0.set_edge_statuses(writes)
    }

    fn commit_edge_statuses(
        &mut self,
        writes: &[StatusWrite<'_>],
    ) -> Result<u64, Self::WriteError> {
        self.0.commit_edge_statuses(writes)
    }

    fn wait_flushed(&mut self, revision: u64) -> Result<(), Self::WriteError> {
        self.0.wait_flushed(revision)
    }
}
