//! `spade.v1.Tasks`: projected subgraphs per task mode, streamed in chunks.

use std::pin::Pin;
use std::sync::Arc;

use spade_model::Scope;
use spade_proto::convert::{edge_to_wire, mode_from_wire, scope_from_wire};
use spade_proto::v1::{self, tasks_server::Tasks};
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use crate::blocking;
use crate::error::{InRequest, RpcError};
use crate::state::State;

const DEFAULT_CHUNK_EDGES: u32 = 4_096;
const MAX_CHUNK_EDGES: u32 = 65_536;

/// `spade.v1.Tasks` over one server's state.
pub struct TasksService {
    state: Arc<State>,
}

impl TasksService {
    pub(crate) fn new(state: Arc<State>) -> TasksService {
        TasksService { state }
    }
}

#[tonic::async_trait]
impl Tasks for TasksService {
    type SubsampleStream =
        Pin<Box<dyn Stream<Item = Result<v1::SubsampleChunk, Status>> + Send + 'static>>;

    async fn subsample(
        &self,
        request: Request<v1::SubsampleRequest>,
    ) -> Result<Response<Self::SubsampleStream>, Status> {
        const MESSAGE: &str = "SubsampleRequest";
        let request = request.into_inner();
        let scope = scope_from_wire(&request.scope, "scope").in_request(MESSAGE)?;
        let mode = mode_from_wire(request.mode, "mode").in_request(MESSAGE)?;
        let chunk_edges = match request.chunk_edges {
            0 => DEFAULT_CHUNK_EDGES,
            size if size <= MAX_CHUNK_EDGES => size,
            size => {
                let reason = format!("at most {MAX_CHUNK_EDGES}, got {size}");
                return Err(RpcError::invalid(MESSAGE, "chunk_edges", reason).into());
            }
        };
        let state = self.state.clone();
        let chunks = blocking(move || {
            for node_id in scope_nodes(scope) {
                if state.store.node(node_id)?.is_none() {
                    return Err(RpcError::node_not_found(node_id));
                }
            }
            let revision = state.store.revision()?;
            let projection = state.store.project(scope, mode)?;
            let total_edges = projection.edges.len() as u64;
            let mut chunks: Vec<Result<v1::SubsampleChunk, Status>> = projection
                .edges
                .chunks(chunk_edges as usize)
                .enumerate()
                .map(|(index, edges)| {
                    Ok(v1::SubsampleChunk {
                        revision,
                        edges: edges.iter().map(edge_to_wire).collect(),
                        chunk_index: u32::try_from(index).unwrap_or(u32::MAX),
                        total_edges,
                        entries_read: projection.entries_read,
                    })
                })
                .collect();
            if chunks.is_empty() {
                chunks.push(Ok(v1::SubsampleChunk {
                    revision,
                    edges: Vec::new(),
                    chunk_index: 0,
                    total_edges: 0,
                    entries_read: projection.entries_read,
                }));
            }
            Ok(chunks)
        })
        .await?;
        Ok(Response::new(Box::pin(tokio_stream::iter(chunks))))
    }
}

/// The nodes a scope names, which must exist.
fn scope_nodes(scope: Scope) -> Vec<spade_model::NodeId> {
    match scope {
        Scope::Global => Vec::new(),
        Scope::Within(node) => vec![node],
        Scope::Between(a, b) => vec![a, b],
    }
}
