//! An in-memory [`SceneRead`]: the planner's tests, and other crates' tests, plan over it
//! without a store.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::convert::Infallible;
use std::sync::{Arc, PoisonError, RwLock};

use spade_model::read::{SceneChanges, SceneRead, SceneWrite, StatusWrite};
use spade_model::{
    CsrGraph, Edge, EdgeId, Layer, Node, NodeId, Relation, Scope, TaskMode, TraversalStatus,
};

/// Why a [`MemoryScene`] could not be built or changed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MemorySceneError {
    /// Two nodes share an id.
    #[error("node {node_id} is given twice")]
    DuplicateNode {
        /// The repeated id.
        node_id: NodeId,
    },
    /// Two edges share an id.
    #[error("edge {edge_id} is given twice")]
    DuplicateEdge {
        /// The repeated id.
        edge_id: EdgeId,
    },
    /// A node's parent is not in the scene, or the ancestry is longer than the layers allow.
    #[error("node {node_id} has a missing or cyclic parent chain")]
    BadParent {
        /// The node whose ancestry does not resolve.
        node_id: NodeId,
    },
    /// An edge names a node that is not in the scene.
    #[error("edge {edge_id} joins node {node_id}, which is not in the scene")]
    MissingEndpoint {
        /// The edge.
        edge_id: EdgeId,
        /// The missing end.
        node_id: NodeId,
    },
    /// An edge joins a node to itself.
    #[error("edge {edge_id} joins node {node_id} to itself")]
    SelfLoop {
        /// The edge.
        edge_id: EdgeId,
        /// Both its ends.
        node_id: NodeId,
    },
    /// No edge has this id.
    #[error("no edge {edge_id}")]
    UnknownEdge {
        /// The id asked for.
        edge_id: EdgeId,
    },
    /// The edge is not a traversable one, so it has no status.
    #[error("edge {edge_id} is not traversable")]
    NotTraversable {
        /// The edge.
        edge_id: EdgeId,
    },
}

/// A 3DLSG held in memory, read through [`SceneRead`].
///
/// Every edge's [`Scope`] is computed once with [`Scope::of_edge`]; the projected CSR of a
/// (scope, mode) is built on first use and cached until a change touches that scope, as the
/// store does. Reads never fail (`Error = Infallible`).
///
/// ```
/// use spade_model::read::{SceneRead, SceneWrite};
/// use spade_model::{Edge, EdgeId, Node, NodeId, Relation, Scope, TaskMode};
/// use spade_planner::MemoryScene;
///
/// let nodes = vec![
///     Node::target(NodeId(1), "kiosk-1", "kiosk", [0.0, 0.0, 0.0]),
///     Node::level(NodeId(2), NodeId(1), "level-0", 0, [0.0, 0.0, 0.0]),
///     Node::pose(NodeId(3), NodeId(2), "pose-0", [1.0, 0.0, 1.5], 0.0),
///     Node::pose(NodeId(4), NodeId(2), "pose-1", [0.0, 1.0, 1.5], 0.0),
/// ];
/// let edges = vec![Edge::new(EdgeId(1), NodeId(3), NodeId(4), Relation::traversable(1.4))];
/// let scene = MemoryScene::new(nodes, edges)?;
/// let graph = scene.local_graph(Scope::Within(NodeId(2)), TaskMode::PathFinding)?;
/// assert_eq!(graph.arc_count(), 2);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
/// One status write of a [`MemoryScene`] through [`SceneWrite`]: what the store keeps in its
/// change record, kept in memory so that tests can check what was blocked and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StatusChange {
    /// The revision the write created.
    pub revision: u64,
    /// The edge.
    pub edge_id: EdgeId,
    /// Its status before.
    pub before: TraversalStatus,
    /// Its status after.
    pub after: TraversalStatus,
    /// Why.
    pub reason: String,
}

#[derive(Debug)]
pub struct MemoryScene {
    nodes: BTreeMap<NodeId, Node>,
    edges: BTreeMap<EdgeId, Edge>,
    children: HashMap<Scope, Vec<NodeId>>,
    by_class: HashMap<String, Vec<NodeId>>,
    scope_edges: HashMap<Scope, Vec<EdgeId>>,
    edge_scope: HashMap<EdgeId, Scope>,
    scope_revision: HashMap<Scope, u64>,
    revision: u64,
    cache: RwLock<HashMap<(Scope, TaskMode), Arc<CsrGraph>>>,
    loads: RwLock<Vec<(Scope, TaskMode)>>,
    status_log: Vec<StatusChange>,
    /// What each revision after the first changed, oldest first.
    history: Vec<SceneChanges>,
    /// The oldest revision [`SceneRead::changes_since`] answers from.
    history_from: u64,
}

/// One change of a [`MemoryScene::apply`] batch.
#[derive(Clone, Debug, PartialEq)]
pub enum MemoryChange {
    /// Insert or replace a node.
    PutNode(Node),
    /// Remove a node and every edge at it (its children must go too, in the same batch).
    RemoveNode(NodeId),
    /// Insert or replace an edge.
    PutEdge(Edge),
    /// Remove an edge.
    RemoveEdge(EdgeId),
}

impl MemoryScene {
    /// A scene of these nodes and edges.
    ///
    /// # Errors
    /// [`MemorySceneError`] for a repeated id, a parent or edge end that is not in the scene, a
    /// parent chain deeper than the four layers, or a self-loop.
    pub fn new(nodes: Vec<Node>, edges: Vec<Edge>) -> Result<MemoryScene, MemorySceneError> {
        let mut by_id = BTreeMap::new();
        for node in nodes {
            let node_id = node.id;
            if by_id.insert(node_id, node).is_some() {
                return Err(MemorySceneError::DuplicateNode { node_id });
            }
        }
        let mut children: HashMap<Scope, Vec<NodeId>> = HashMap::new();
        let mut by_class: HashMap<String, Vec<NodeId>> = HashMap::new();
        let mut ancestry: HashMap<NodeId, Vec<NodeId>> = HashMap::new();
        for node in by_id.values() {
            children.entry(node.member_of()).or_default().push(node.id);
            by_class
                .entry(node.class.clone())
                .or_default()
                .push(node.id);
            let mut chain = vec![node.id];
            let mut current = node;
            while let Some(parent) = current.parent {
                let Some(parent_node) = by_id.get(&parent) else {
                    return Err(MemorySceneError::BadParent { node_id: node.id });
                };
                chain.push(parent);
                if chain.len() > Layer::ALL.len() {
                    return Err(MemorySceneError::BadParent { node_id: node.id });
                }
                current = parent_node;
            }
            ancestry.insert(node.id, chain);
        }
        let mut by_edge = BTreeMap::new();
        let mut scope_edges: HashMap<Scope, Vec<EdgeId>> = HashMap::new();
        let mut edge_scope = HashMap::new();
        for edge in edges {
            let edge_id = edge.id;
            let end = |node_id: NodeId| {
                ancestry
                    .get(&node_id)
                    .ok_or(MemorySceneError::MissingEndpoint { edge_id, node_id })
            };
            let (src, dst) = (end(edge.src)?, end(edge.dst)?);
            let scope = Scope::of_edge(src, dst).ok_or(MemorySceneError::SelfLoop {
                edge_id,
                node_id: edge.src,
            })?;
            if by_edge.insert(edge_id, edge).is_some() {
                return Err(MemorySceneError::DuplicateEdge { edge_id });
            }
            scope_edges.entry(scope).or_default().push(edge_id);
            edge_scope.insert(edge_id, scope);
        }
        // Ids were visited in ascending order, so every list is sorted already.
        Ok(MemoryScene {
            nodes: by_id,
            edges: by_edge,
            children,
            by_class,
            scope_edges,
            edge_scope,
            scope_revision: HashMap::new(),
            revision: 1,
            cache: RwLock::new(HashMap::new()),
            loads: RwLock::new(Vec::new()),
            status_log: Vec::new(),
            history: Vec::new(),
            history_from: 1,
        })
    }

    /// Applies a batch of node and edge changes as one revision, as a store's batch does, and
    /// returns it. The whole batch is checked as [`MemoryScene::new`] checks a scene; a batch
    /// that would leave a bad scene changes nothing.
    ///
    /// # Errors
    /// As [`MemoryScene::new`] for the scene the batch would leave; [`MemorySceneError::UnknownEdge`]
    /// for an edge removed that is not there.
    pub fn apply(&mut self, changes: Vec<MemoryChange>) -> Result<u64, MemorySceneError> {
        let mut nodes = self.nodes.clone();
        let mut edges = self.edges.clone();
        for change in changes {
            match change {
                MemoryChange::PutNode(node) => {
                    nodes.insert(node.id, node);
                }
                MemoryChange::RemoveNode(node_id) => {
                    nodes.remove(&node_id);
                    edges.retain(|_, edge| edge.src != node_id && edge.dst != node_id);
                }
                MemoryChange::PutEdge(edge) => {
                    edges.insert(edge.id, edge);
                }
                MemoryChange::RemoveEdge(edge_id) => {
                    if edges.remove(&edge_id).is_none() {
                        return Err(MemorySceneError::UnknownEdge { edge_id });
                    }
                }
            }
        }
        let mut next =
            MemoryScene::new(nodes.into_values().collect(), edges.into_values().collect())?;
        let revision = self.revision + 1;
        let mut edge_scopes = BTreeSet::new();
        for (edge_id, edge) in &next.edges {
            if self.edges.get(edge_id) != Some(edge) {
                edge_scopes.extend(self.edge_scope.get(edge_id).copied());
                edge_scopes.extend(next.edge_scope.get(edge_id).copied());
            }
        }
        for edge_id in self.edges.keys().filter(|id| !next.edges.contains_key(id)) {
            edge_scopes.extend(self.edge_scope.get(edge_id).copied());
        }
        let mut member_scopes = BTreeSet::new();
        for (node_id, node) in &next.nodes {
            if let Some(before) = self.nodes.get(node_id) {
                if before != node {
                    member_scopes.insert(before.member_of());
                    member_scopes.insert(node.member_of());
                }
            } else {
                member_scopes.insert(node.member_of());
            }
        }
        for (node_id, node) in &self.nodes {
            if !next.nodes.contains_key(node_id) {
                member_scopes.insert(node.member_of());
            }
        }
        next.revision = revision;
        next.scope_revision = self.scope_revision.clone();
        for scope in &edge_scopes {
            next.scope_revision.insert(*scope, revision);
        }
        next.status_log = std::mem::take(&mut self.status_log);
        next.history = std::mem::take(&mut self.history);
        next.history_from = self.history_from;
        next.history.push(SceneChanges {
            revision,
            edge_scopes: edge_scopes.into_iter().collect(),
            member_scopes: member_scopes.into_iter().collect(),
        });
        *self = next;
        Ok(revision)
    }

    /// Forgets what changed so far: [`SceneRead::changes_since`] answers `None` for every
    /// revision before the current one (as a store whose history was folded would).
    pub fn forget_history(&mut self) {
        self.history.clear();
        self.history_from = self.revision;
    }

    /// Logs that `revision` changed the statuses of edges in `scopes`.
    fn log_status_change(&mut self, revision: u64, scopes: impl IntoIterator<Item = Scope>) {
        let edge_scopes: BTreeSet<Scope> = scopes.into_iter().collect();
        match self.history.last_mut() {
            Some(last) if last.revision == revision => {
                let merged: BTreeSet<Scope> = last
                    .edge_scopes
                    .iter()
                    .copied()
                    .chain(edge_scopes)
                    .collect();
                last.edge_scopes = merged.into_iter().collect();
            }
            _ => self.history.push(SceneChanges {
                revision,
                edge_scopes: edge_scopes.into_iter().collect(),
                member_scopes: Vec::new(),
            }),
        }
    }

    /// The scene's revision: 1 when built, one more per change ([`MemoryScene::set_status`],
    /// [`SceneWrite::set_edge_status`] and [`MemoryScene::apply`]); [`SceneRead::revision`]
    /// answers the same.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// The scope an edge belongs to.
    pub fn scope_of(&self, edge_id: EdgeId) -> Option<Scope> {
        self.edge_scope.get(&edge_id).copied()
    }

    /// An edge by id.
    pub fn edge(&self, edge_id: EdgeId) -> Option<&Edge> {
        self.edges.get(&edge_id)
    }

    /// Every edge, by id.
    pub fn edges(&self) -> impl Iterator<Item = &Edge> {
        self.edges.values()
    }

    /// Sets the status of a traversable edge (an obstruction report), a new revision of its
    /// scope: the next `local_graph` of that scope is rebuilt.
    ///
    /// # Errors
    /// [`MemorySceneError::UnknownEdge`] or [`MemorySceneError::NotTraversable`].
    pub fn set_status(
        &mut self,
        edge_id: EdgeId,
        new_status: TraversalStatus,
    ) -> Result<(), MemorySceneError> {
        let edge = self
            .edges
            .get_mut(&edge_id)
            .ok_or(MemorySceneError::UnknownEdge { edge_id })?;
        let Relation::Traversable { status, .. } = &mut edge.relation else {
            return Err(MemorySceneError::NotTraversable { edge_id });
        };
        *status = new_status;
        self.revision += 1;
        self.invalidate_scope_of(edge_id);
        let scope = self.edge_scope.get(&edge_id).copied();
        self.log_status_change(self.revision, scope);
        Ok(())
    }

    /// Stamps the scope of `edge_id` with the current revision and drops its cached graphs.
    fn invalidate_scope_of(&mut self, edge_id: EdgeId) {
        if let Some(scope) = self.edge_scope.get(&edge_id).copied() {
            self.scope_revision.insert(scope, self.revision);
            self.cache
                .write()
                .unwrap_or_else(PoisonError::into_inner)
                .retain(|(cached, _), _| *cached != scope);
        }
    }

    /// The status of the traversable edge `edge_id`, or why it has none.
    fn traversal_status(&self, edge_id: EdgeId) -> Result<TraversalStatus, MemorySceneError> {
        let edge = self
            .edges
            .get(&edge_id)
            .ok_or(MemorySceneError::UnknownEdge { edge_id })?;
        match edge.relation {
            Relation::Traversable { status, .. } => Ok(status),
            Relation::Symbolic { .. } | Relation::Observational { .. } => {
                Err(MemorySceneError::NotTraversable { edge_id })
            }
        }
    }

    /// The status writes made through [`SceneWrite::set_edge_status`], oldest first (writes
    /// that changed nothing are not logged; [`MemoryScene::set_status`] writes are not either).
    pub fn status_log(&self) -> &[StatusChange] {
        &self.status_log
    }

    /// The status of a traversable edge; `None` for an unknown edge or another relation.
    pub fn status_of(&self, edge_id: EdgeId) -> Option<TraversalStatus> {
        match self.edges.get(&edge_id)?.relation {
            Relation::Traversable { status, .. } => Some(status),
            Relation::Symbolic { .. } | Relation::Observational { .. } => None,
        }
    }

    /// Every `local_graph` call so far, in call order (tests check what a planner loaded).
    pub fn loads_unsorted(&self) -> Vec<(Scope, TaskMode)> {
        self.loads
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Forgets the recorded `local_graph` calls.
    pub fn clear_loads(&self) {
        self.loads
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .clear();
    }
}

impl SceneRead for MemoryScene {
    type Error = Infallible;

    fn node(&self, node_id: NodeId) -> Result<Option<Node>, Infallible> {
        Ok(self.nodes.get(&node_id).cloned())
    }

    fn children(&self, scope: Scope) -> Result<Vec<NodeId>, Infallible> {
        Ok(self.children.get(&scope).cloned().unwrap_or_default())
    }

    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>, Infallible> {
        let members = self.children.get(&scope).map(Vec::as_slice).unwrap_or(&[]);
        Ok(members.iter().copied().find(|id| {
            self.nodes
                .get(id)
                .is_some_and(|node| node.name.as_str() == name)
        }))
    }

    fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>, Infallible> {
        Ok(self.by_class.get(class).cloned().unwrap_or_default())
    }

    fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<Arc<CsrGraph>, Infallible> {
        self.loads
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .push((scope, mode));
        let key = (scope, mode);
        if let Some(graph) = self
            .cache
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .get(&key)
        {
            return Ok(graph.clone());
        }
        let relations = mode.relations();
        let edges: Vec<Edge> = self
            .scope_edges
            .get(&scope)
            .map(Vec::as_slice)
            .unwrap_or(&[])
            .iter()
            .filter_map(|id| self.edges.get(id))
            .filter(|edge| relations.contains(&edge.relation.kind()))
            .cloned()
            .collect();
        let revision = self.scope_revision.get(&scope).copied().unwrap_or(1);
        let graph = Arc::new(CsrGraph::from_edges(revision, mode, &edges));
        self.cache
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .insert(key, graph.clone());
        Ok(graph)
    }

    fn for_each_node(&self, visit: &mut dyn FnMut(&Node)) -> Result<(), Infallible> {
        self.nodes.values().for_each(visit);
        Ok(())
    }

    fn for_each_edge(&self, visit: &mut dyn FnMut(&Edge)) -> Result<(), Infallible> {
        self.edges.values().for_each(visit);
        Ok(())
    }

    fn revision(&self) -> Result<u64, Infallible> {
        Ok(self.revision)
    }

    fn changes_since(&self, revision: u64) -> Result<Option<SceneChanges>, Infallible> {
        if revision < self.history_from {
            return Ok(None);
        }
        let parts = self
            .history
            .iter()
            .filter(|change| change.revision > revision)
            .cloned();
        Ok(Some(SceneChanges::merged(self.revision, parts)))
    }

    fn crossing_scopes(&self, mode: TaskMode) -> Result<Vec<Scope>, Infallible> {
        let relations = mode.relations();
        let mut scopes: Vec<Scope> = self
            .scope_edges
            .iter()
            .filter(|(scope, edges)| {
                matches!(scope, Scope::Between(..))
                    && edges.iter().any(|id| {
                        self.edges
                            .get(id)
                            .is_some_and(|edge| relations.contains(&edge.relation.kind()))
                    })
            })
            .map(|(scope, _)| *scope)
            .collect();
        scopes.sort_unstable();
        Ok(scopes)
    }
}

impl SceneWrite for MemoryScene {
    type WriteError = MemorySceneError;

    /// Every write checked first, then the ones that change a status applied as one revision,
    /// each logged with its own reason ([`MemoryScene::status_log`]).
    ///
    /// # Errors
    /// [`MemorySceneError::UnknownEdge`] or [`MemorySceneError::NotTraversable`] for any of the
    /// edges; then nothing is changed.
    fn set_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> Result<u64, MemorySceneError> {
        for write in writes {
            self.traversal_status(write.edge_id)?;
        }
        let revision = self.revision + 1;
        for write in writes {
            let edge_id = write.edge_id;
            let Some(edge) = self.edges.get_mut(&edge_id) else {
                continue;
            };
            let Relation::Traversable { status, .. } = &mut edge.relation else {
                continue;
            };
            let before = *status;
            if before == write.status {
                continue;
            }
            *status = write.status;
            self.revision = revision;
            self.invalidate_scope_of(edge_id);
            let scope = self.edge_scope.get(&edge_id).copied();
            self.log_status_change(revision, scope);
            self.status_log.push(StatusChange {
                revision,
                edge_id,
                before,
                after: write.status,
                reason: write.reason.to_owned(),
            });
        }
        Ok(self.revision)
    }
}
