//! `spade.v1.SceneGraph`: batch mutations and queries.

use std::sync::Arc;

use prost::Message;
use spade_model::read::SceneRead;
use spade_model::{EdgeId, Layer, NodeId, Scope};
use spade_planner::{MapWarning, PlanError, change_warnings};
use spade_proto::convert::{
    bounded, edge_from_wire, edge_to_wire, layer_from_wire, map_warning_to_wire, node_from_wire,
    node_to_wire, optional_id, reason_from_wire, required_point, scope_from_wire,
    session_from_wire,
};
use spade_proto::v1::{self, batch_op::Op, scene_graph_server::SceneGraph};
use spade_proto::{WireError, WireErrorKind};
use spade_storage::{Error as StoreError, WriteBatch};
use tonic::{Request, Response, Status};

use crate::blocking;
use crate::deadline::Deadline;
use crate::error::{InRequest, RpcError};
use crate::state::State;

/// Page size when a request asks for none.
const DEFAULT_PAGE: u32 = 1_000;
/// The largest page.
const MAX_PAGE: u32 = 10_000;

/// `spade.v1.SceneGraph` over one server's state.
pub struct SceneGraphService {
    state: Arc<State>,
}

impl SceneGraphService {
    pub(crate) fn new(state: Arc<State>) -> SceneGraphService {
        SceneGraphService { state }
    }

    pub(crate) fn state(&self) -> &State {
        &self.state
    }
}

fn page_size(limit: u32, message: &'static str) -> Result<usize, RpcError> {
    match limit {
        0 => Ok(DEFAULT_PAGE as usize),
        limit if limit <= MAX_PAGE => Ok(limit as usize),
        limit => Err(RpcError::invalid(
            message,
            "limit",
            format!("at most {MAX_PAGE}, got {limit}"),
        )),
    }
}

/// The batch of a request, converted; the ops are the store's to validate.
fn batch_from_wire(
    request: &v1::ApplyBatchRequest,
    max_ops: usize,
) -> Result<WriteBatch, RpcError> {
    const MESSAGE: &str = "ApplyBatchRequest";
    if request.ops.len() > max_ops {
        return Err(RpcError::TooManyOps {
            count: request.ops.len(),
            limit: max_ops,
        });
    }
    session_from_wire(&request.session, "session").in_request(MESSAGE)?;
    let mut batch = WriteBatch::new(&request.session);
    if let Some(reason) = reason_from_wire(&request.reason, "reason").in_request(MESSAGE)? {
        batch = batch.with_reason(reason);
    }
    for (index, op) in request.ops.iter().enumerate() {
        let path = format!("ops[{index}]");
        let Some(op) = &op.op else {
            let options = "upsert_node, delete_node_id, delete_node_cascade_id, upsert_edge, \
                           delete_edge_id";
            let source = WireError::new(path, WireErrorKind::MissingOneOf { options });
            return Err(RpcError::Wire {
                message: MESSAGE,
                source,
            });
        };
        match op {
            Op::UpsertNode(node) => {
                let node =
                    node_from_wire(node, &format!("{path}.upsert_node")).in_request(MESSAGE)?;
                batch.upsert_node(node);
            }
            Op::DeleteNodeId(node_id) => {
                batch.delete_node(NodeId(*node_id));
            }
            Op::DeleteNodeCascadeId(node_id) => {
                batch.delete_node_cascade(NodeId(*node_id));
            }
            Op::UpsertEdge(edge) => {
                let edge =
                    edge_from_wire(edge, &format!("{path}.upsert_edge")).in_request(MESSAGE)?;
                batch.upsert_edge(edge);
            }
            Op::DeleteEdgeId(edge_id) => {
                batch.delete_edge(EdgeId(*edge_id));
            }
        }
    }
    Ok(batch)
}

/// Refuses a radius query that finds more than [`crate::Limits::max_radius_results`] nodes.
pub(crate) fn radius_results_within(
    (message, field): (&'static str, &'static str),
    found: usize,
    most: usize,
) -> Result<(), RpcError> {
    if found > most {
        return Err(RpcError::OverLimit {
            message,
            field,
            cost: format!("more than {most} nodes within the radius"),
            limit: "max_radius_results",
            value: u64::try_from(most).unwrap_or(u64::MAX),
        });
    }
    Ok(())
}

fn changes_nodes(batch: &WriteBatch) -> bool {
    batch.ops().iter().any(|op| match op {
        spade_storage::Op::UpsertNode(_) | spade_storage::Op::DeleteNode { .. } => true,
        spade_storage::Op::UpsertEdge(_) | spade_storage::Op::DeleteEdge { .. } => false,
    })
}

fn node_list(store: &spade_storage::Store, ids: &[NodeId]) -> Result<v1::NodeList, StoreError> {
    let mut nodes = Vec::with_capacity(ids.len());
    for node_id in ids {
        if let Some(node) = store.node(*node_id)? {
            nodes.push(node_to_wire(&node));
        }
    }
    Ok(v1::NodeList {
        nodes,
        next_after_id: 0,
    })
}

/// Refuses a query that scans more than [`crate::Limits::max_nodes_scanned`] nodes.
fn scanned_within(message: &'static str, scanned: usize, limit: usize) -> Result<(), RpcError> {
    if scanned > limit {
        return Err(RpcError::OverLimit {
            message,
            field: "after_id",
            cost: format!("more than {limit} nodes scanned for one page"),
            limit: "max_nodes_scanned",
            value: u64::try_from(limit).unwrap_or(u64::MAX),
        });
    }
    Ok(())
}

/// A page of nodes in id order, from `after`, that `keep` accepts, scanning at most
/// `max_scanned` nodes: a full page whose scan for a next node reaches the limit is answered
/// as if there were one (the next page may be empty), a page the limit cuts short is refused.
fn page(
    message: &'static str,
    nodes: impl Iterator<Item = Result<spade_model::Node, StoreError>>,
    limit: usize,
    max_scanned: usize,
    keep: impl Fn(&spade_model::Node) -> bool,
) -> Result<v1::NodeList, RpcError> {
    let mut list = v1::NodeList::default();
    for (scanned, node) in nodes.enumerate() {
        if scanned >= max_scanned && list.nodes.len() == limit {
            list.next_after_id = list.nodes.last().map_or(0, |last| last.id);
            break;
        }
        scanned_within(message, scanned + 1, max_scanned)?;
        let node = node?;
        if !keep(&node) {
            continue;
        }
        if list.nodes.len() == limit {
            list.next_after_id = list.nodes.last().map_or(0, |last| last.id);
            break;
        }
        list.nodes.push(node_to_wire(&node));
    }
    Ok(list)
}

/// The warnings about what the revisions after `before` up to `after` touched (a batch's, and
/// any that committed meanwhile); none when nothing changed. The batch is committed already: a
/// failure to work them out is logged, not returned.
pub(crate) fn batch_warnings(state: &State, before: u64, after: u64) -> Vec<MapWarning> {
    if after <= before {
        return Vec::new();
    }
    let scene = state.scene();
    let warnings = scene
        .changes_since(before)
        .map_err(|error| PlanError::Scene {
            source: Box::new(error),
        })
        .and_then(|changes| match changes {
            Some(changes) => change_warnings(&scene, &changes),
            None => Ok(Vec::new()),
        });
    warnings.unwrap_or_else(|error| {
        tracing::warn!(%error, "the batch is committed; its map warnings could not be worked out");
        Vec::new()
    })
}

#[tonic::async_trait]
impl SceneGraph for SceneGraphService {
    async fn apply_batch(
        &self,
        request: Request<v1::ApplyBatchRequest>,
    ) -> Result<Response<v1::ApplyBatchResponse>, Status> {
        const MESSAGE: &str = "ApplyBatchRequest";
        let deadline = Deadline::of(&request, self.state.limits.default_timeout_ms);
        let bytes = request.get_ref().encoded_len();
        let _held = self.state.hold_bytes(MESSAGE, bytes, deadline).await?;
        let batch = batch_from_wire(request.get_ref(), self.state.limits.max_batch_ops)?;
        let nodes = changes_nodes(&batch);
        let state = self.state.clone();
        let guard = state.write_guard();
        let (commit, warnings) = blocking(move || {
            let _guard = guard;
            let before = state.store.revision()?;
            let commit = state
                .store
                .apply_before(&batch, deadline.at)?
                .ok_or_else(|| deadline.write_timeout(MESSAGE))?;
            if nodes && commit.nodes_changed > 0 {
                state.batch_changed_nodes();
            }
            let warnings = batch_warnings(&state, before, commit.revision);
            Ok((commit, warnings))
        })
        .await?;
        tracing::debug!(revision = commit.revision, "batch applied");
        Ok(Response::new(v1::ApplyBatchResponse {
            revision: commit.revision,
            nodes_changed: commit.nodes_changed as u64,
            edges_changed: commit.edges_changed as u64,
            warnings: warnings.iter().map(map_warning_to_wire).collect(),
        }))
    }

    async fn get_node(
        &self,
        request: Request<v1::GetNodeRequest>,
    ) -> Result<Response<v1::Node>, Status> {
        let node_id = NodeId(request.get_ref().node_id);
        let state = self.state.clone();
        let node = blocking(move || Ok(state.store.node(node_id)?)).await?;
        let node = node.ok_or_else(|| RpcError::node_not_found(node_id))?;
        Ok(Response::new(node_to_wire(&node)))
    }

    async fn get_edge(
        &self,
        request: Request<v1::GetEdgeRequest>,
    ) -> Result<Response<v1::Edge>, Status> {
        let edge_id = EdgeId(request.get_ref().edge_id);
        let state = self.state.clone();
        let edge = blocking(move || Ok(state.store.edge(edge_id)?)).await?;
        let edge = edge.ok_or_else(|| RpcError::edge_not_found(edge_id))?;
        Ok(Response::new(edge_to_wire(&edge)))
    }

    async fn list_children(
        &self,
        request: Request<v1::ListChildrenRequest>,
    ) -> Result<Response<v1::NodeList>, Status> {
        const MESSAGE: &str = "ListChildrenRequest";
        let scope = scope_from_wire(&request.get_ref().scope, "scope").in_request(MESSAGE)?;
        let state = self.state.clone();
        let list = blocking(move || {
            if let Scope::Within(parent) = scope
                && state.store.node(parent)?.is_none()
            {
                return Err(RpcError::node_not_found(parent));
            }
            if let Scope::Between(..) = scope {
                return Err(RpcError::invalid(
                    MESSAGE,
                    "scope",
                    "a between scope has no children: give within_id or global",
                ));
            }
            let ids = state.store.children(scope)?;
            Ok(node_list(&state.store, &ids)?)
        })
        .await?;
        Ok(Response::new(list))
    }

    async fn find_by_name(
        &self,
        request: Request<v1::FindByNameRequest>,
    ) -> Result<Response<v1::Node>, Status> {
        let request = request.into_inner();
        // No node has a name over the bound: such a lookup is the client's mistake.
        bounded(&request.name, "name").in_request("FindByNameRequest")?;
        let scope = optional_id(request.parent_id).map_or(Scope::Global, Scope::Within);
        let state = self.state.clone();
        let node = blocking(move || {
            let name = request.name;
            let node_id = state
                .store
                .child_by_name(scope, &name)?
                .ok_or(RpcError::NameNotFound { name, scope })?;
            // Found by name, then deleted before it was read.
            state
                .store
                .node(node_id)?
                .ok_or_else(|| RpcError::node_not_found(node_id))
        })
        .await?;
        Ok(Response::new(node_to_wire(&node)))
    }

    async fn find_all_by_name(
        &self,
        request: Request<v1::FindAllByNameRequest>,
    ) -> Result<Response<v1::NodeList>, Status> {
        const MESSAGE: &str = "FindAllByNameRequest";
        let request = request.into_inner();
        bounded(&request.name, "name").in_request(MESSAGE)?;
        let limit = page_size(request.limit, MESSAGE)?;
        let parent = optional_id(request.parent_id);
        let state = self.state.clone();
        let list = blocking(move || {
            if let Some(parent) = parent
                && state.store.node(parent)?.is_none()
            {
                return Err(RpcError::node_not_found(parent));
            }
            let scope = parent.map_or(Scope::Global, Scope::Within);
            let children = state.store.children(scope)?;
            scanned_within(MESSAGE, children.len(), state.limits.max_nodes_scanned)?;
            // Scanned in full above: the page's own scan bound never bites. A child deleted
            // since the children were read is passed over.
            let nodes = children
                .into_iter()
                .filter(|id| id.0 > request.after_id)
                .filter_map(|id| state.store.node(id).transpose());
            page(MESSAGE, nodes, limit, usize::MAX, |node| {
                spade_interop::answers_to(node, &request.name)
            })
        })
        .await?;
        Ok(Response::new(list))
    }

    async fn find_by_class(
        &self,
        request: Request<v1::FindByClassRequest>,
    ) -> Result<Response<v1::NodeList>, Status> {
        const MESSAGE: &str = "FindByClassRequest";
        let request = request.into_inner();
        bounded(&request.semantic_class, "semantic_class").in_request(MESSAGE)?;
        let limit = page_size(request.limit, MESSAGE)?;
        let state = self.state.clone();
        let list = blocking(move || {
            let class = state.store.nodes_by_class(&request.semantic_class)?;
            let max_scanned = state.limits.max_nodes_scanned;
            scanned_within("FindByClassRequest", class.len(), max_scanned)?;
            let ids: Vec<NodeId> = class
                .into_iter()
                .filter(|node| node.0 > request.after_id)
                .collect();
            let more = ids.len() > limit;
            let mut list = node_list(&state.store, ids.get(..limit).unwrap_or(&ids))?;
            if more {
                list.next_after_id = list.nodes.last().map_or(0, |last| last.id);
            }
            Ok(list)
        })
        .await?;
        Ok(Response::new(list))
    }

    async fn find_by_layer(
        &self,
        request: Request<v1::FindByLayerRequest>,
    ) -> Result<Response<v1::NodeList>, Status> {
        const MESSAGE: &str = "FindByLayerRequest";
        let request = request.into_inner();
        let layer = layer_from_wire(request.layer, "layer").in_request(MESSAGE)?;
        let limit = page_size(request.limit, MESSAGE)?;
        let state = self.state.clone();
        let list = blocking(move || {
            let nodes = state.store.nodes_after(NodeId(request.after_id));
            let max_scanned = state.limits.max_nodes_scanned;
            page(MESSAGE, nodes, limit, max_scanned, |node| {
                node.layer() == layer
            })
        })
        .await?;
        Ok(Response::new(list))
    }

    async fn nodes_within_radius(
        &self,
        request: Request<v1::NodesWithinRadiusRequest>,
    ) -> Result<Response<v1::NodeList>, Status> {
        const MESSAGE: &str = "NodesWithinRadiusRequest";
        let request = request.into_inner();
        let center = required_point(&request.center, "center").in_request(MESSAGE)?;
        if !(request.radius_m.is_finite() && request.radius_m > 0.0) {
            return Err(RpcError::invalid(
                MESSAGE,
                "radius_m",
                format!("must be finite and > 0, got {}", request.radius_m),
            )
            .into());
        }
        let layer: Option<Layer> = match request.layer {
            0 => None,
            layer => Some(layer_from_wire(layer, "layer").in_request(MESSAGE)?),
        };
        let limit = page_size(request.limit, MESSAGE)?;
        let state = self.state.clone();
        let list = blocking(move || {
            let index = state.index()?;
            let most = state.limits.max_radius_results;
            let hits = index.nodes_within(center, request.radius_m, layer, most.saturating_add(1));
            radius_results_within((MESSAGE, "radius_m"), hits.len(), most)?;
            let ids: Vec<NodeId> = hits.into_iter().take(limit).map(|(node, _)| node).collect();
            Ok(node_list(&state.store, &ids)?)
        })
        .await?;
        Ok(Response::new(list))
    }

    async fn edges_of(
        &self,
        request: Request<v1::EdgesOfRequest>,
    ) -> Result<Response<v1::EdgeList>, Status> {
        let node_id = NodeId(request.get_ref().node_id);
        let state = self.state.clone();
        let list = blocking(move || {
            if state.store.node(node_id)?.is_none() {
                return Err(RpcError::node_not_found(node_id));
            }
            let mut edges = Vec::new();
            for edge_id in state.store.edges_of(node_id)? {
                if let Some(edge) = state.store.edge(edge_id)? {
                    edges.push(edge_to_wire(&edge));
                }
            }
            Ok(v1::EdgeList { edges })
        })
        .await?;
        Ok(Response::new(list))
    }
}
