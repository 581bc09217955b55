//! `spade.v1.Store`: size, revision, history.

use std::sync::Arc;

use spade_model::{Layer, RelationKind, TaskMode};
use spade_proto::v1::{self, store_server::Store as StoreRpc};
use tonic::{Request, Response, Status};

use crate::blocking;
use crate::error::RpcError;
use crate::state::State;

/// `spade.v1.Store` over one server's state.
pub struct StoreService {
    state: Arc<State>,
}

impl StoreService {
    pub(crate) fn new(state: Arc<State>) -> StoreService {
        StoreService { state }
    }
}

#[tonic::async_trait]
impl StoreRpc for StoreService {
    async fn import(
        &self,
        request: Request<tonic::Streaming<v1::ImportChunk>>,
    ) -> Result<Response<v1::ImportResponse>, Status> {
        let response = crate::import::import(self.state.clone(), request.into_inner()).await?;
        Ok(Response::new(response))
    }

    async fn get_stats(
        &self,
        _request: Request<v1::GetStatsRequest>,
    ) -> Result<Response<v1::StoreStats>, Status> {
        let state = self.state.clone();
        let stats = blocking(move || Ok(state.store.stats()?)).await?;
        let global = stats
            .projected_global
            .iter()
            .find(|(mode, _)| *mode == TaskMode::PathFinding)
            .map_or(0, |(_, count)| *count);
        let counts = &stats.counts;
        Ok(Response::new(v1::StoreStats {
            revision: stats.revision,
            schema_version: stats.schema_version,
            targets: counts.nodes_in(Layer::Target),
            levels: counts.nodes_in(Layer::Level),
            poses: counts.nodes_in(Layer::Pose),
            features: counts.nodes_in(Layer::Feature),
            symbolic_edges: counts.edges_of(RelationKind::Symbolic),
            traversable_edges: counts.edges_of(RelationKind::Traversable),
            observational_edges: counts.edges_of(RelationKind::Observational),
            global_path_finding_edges: global,
            active_navigations: self.state.navigations_open() as u64,
        }))
    }

    async fn get_revision(
        &self,
        _request: Request<v1::GetRevisionRequest>,
    ) -> Result<Response<v1::Revision>, Status> {
        let state = self.state.clone();
        let revision = blocking(move || Ok(state.store.revision()?)).await?;
        Ok(Response::new(v1::Revision { revision }))
    }

    async fn get_change(
        &self,
        request: Request<v1::GetChangeRequest>,
    ) -> Result<Response<v1::ChangeRecord>, Status> {
        let revision = request.get_ref().revision;
        let state = self.state.clone();
        let record = blocking(move || Ok(state.store.change(revision)?)).await?;
        let record = record.ok_or(RpcError::RevisionNotFound { revision })?;
        Ok(Response::new(v1::ChangeRecord {
            revision: record.revision,
            session: record.session,
            reason: record.reason.unwrap_or_default(),
            wall_time_ms: record.wall_time_ms,
            node_ids: record.nodes.iter().map(|change| change.node_id.0).collect(),
            edge_ids: record.edges.iter().map(|change| change.edge_id.0).collect(),
        }))
    }
}
