//! The staged state of a batch: the committed values its items touch, loaded once, and what
//! the items, applied in order, make of them.

use std::collections::{BTreeSet, HashMap};

use spade_model::{Edge, EdgeId, Layer, Node, NodeId, Scope};

use super::Op;
use super::validate::{check_edge_fields, check_node_fields};
use crate::{Error, Result, Store};

/// The committed values a batch touches, and what the batch makes of them.
pub(super) struct Stage<'s> {
    pub(super) store: &'s Store,
    pub(super) before_nodes: HashMap<NodeId, Option<Node>>,
    pub(super) after_nodes: HashMap<NodeId, Option<Node>>,
    pub(super) before_edges: HashMap<EdgeId, Option<Edge>>,
    pub(super) after_edges: HashMap<EdgeId, Option<Edge>>,
    /// Nodes upserted under each parent in this batch (some may be deleted again).
    staged_children: HashMap<NodeId, BTreeSet<NodeId>>,
    /// Edges upserted touching each node in this batch (some may be deleted again).
    staged_incidence: HashMap<NodeId, BTreeSet<EdgeId>>,
}

impl<'s> Stage<'s> {
    pub(super) fn new(store: &'s Store) -> Stage<'s> {
        Stage {
            store,
            before_nodes: HashMap::new(),
            after_nodes: HashMap::new(),
            before_edges: HashMap::new(),
            after_edges: HashMap::new(),
            staged_children: HashMap::new(),
            staged_incidence: HashMap::new(),
        }
    }

    pub(super) fn load_node(&mut self, node_id: NodeId) -> Result<()> {
        if !self.before_nodes.contains_key(&node_id) {
            let committed = self.store.node(node_id)?;
            self.before_nodes.insert(node_id, committed);
        }
        Ok(())
    }

    fn load_edge(&mut self, edge_id: EdgeId) -> Result<()> {
        if !self.before_edges.contains_key(&edge_id) {
            let committed = self.store.edge(edge_id)?;
            self.before_edges.insert(edge_id, committed);
        }
        Ok(())
    }

    /// The staged value of a loaded node: after the batch if it touches it, else committed.
    pub(super) fn node(&self, node_id: NodeId) -> Option<&Node> {
        match self.after_nodes.get(&node_id) {
            Some(after) => after.as_ref(),
            None => self.before_nodes.get(&node_id).and_then(Option::as_ref),
        }
    }

    fn edge(&self, edge_id: EdgeId) -> Option<&Edge> {
        match self.after_edges.get(&edge_id) {
            Some(after) => after.as_ref(),
            None => self.before_edges.get(&edge_id).and_then(Option::as_ref),
        }
    }

    pub(super) fn apply(&mut self, op: &Op) -> Result<()> {
        match op {
            Op::UpsertNode(node) => {
                check_node_fields(node)?;
                self.load_node(node.id)?;
                if let Some(parent) = node.parent {
                    self.staged_children
                        .entry(parent)
                        .or_default()
                        .insert(node.id);
                }
                self.after_nodes.insert(node.id, Some(node.clone()));
            }
            Op::DeleteNode { node_id, cascade } => {
                self.load_node(*node_id)?;
                if self.node(*node_id).is_none() {
                    // Deleting again what an earlier item of this batch deleted is a no-op, so
                    // that a cascade and an explicit deletion of part of it may come in any order.
                    if self.deleted_here(
                        self.before_nodes.get(node_id),
                        self.after_nodes.get(node_id),
                    ) {
                        return Ok(());
                    }
                    return Err(Error::NodeNotFound { node_id: *node_id });
                }
                if *cascade {
                    self.delete_subtree(*node_id)?;
                } else {
                    self.after_nodes.insert(*node_id, None);
                }
            }
            Op::UpsertEdge(edge) => {
                check_edge_fields(edge)?;
                self.load_edge(edge.id)?;
                for end in [edge.src, edge.dst] {
                    self.staged_incidence
                        .entry(end)
                        .or_default()
                        .insert(edge.id);
                }
                self.after_edges.insert(edge.id, Some(edge.clone()));
            }
            Op::DeleteEdge { edge_id } => {
                self.load_edge(*edge_id)?;
                if self.edge(*edge_id).is_none() {
                    if self.deleted_here(
                        self.before_edges.get(edge_id),
                        self.after_edges.get(edge_id),
                    ) {
                        return Ok(());
                    }
                    return Err(Error::EdgeNotFound { edge_id: *edge_id });
                }
                self.after_edges.insert(*edge_id, None);
            }
        }
        Ok(())
    }

    /// Whether an item existed before this batch and an earlier item of it deleted it.
    fn deleted_here<T>(&self, before: Option<&Option<T>>, after: Option<&Option<T>>) -> bool {
        matches!((before, after), (Some(Some(_)), Some(None)))
    }

    /// The children of `node_id` in the staged state, sorted.
    pub(super) fn children(&mut self, node_id: NodeId) -> Result<Vec<NodeId>> {
        let mut candidates: BTreeSet<NodeId> = self
            .store
            .children(Scope::Within(node_id))?
            .into_iter()
            .collect();
        if let Some(staged) = self.staged_children.get(&node_id) {
            candidates.extend(staged.iter().copied());
        }
        let mut children = Vec::new();
        for child in candidates {
            self.load_node(child)?;
            if self
                .node(child)
                .is_some_and(|node| node.parent == Some(node_id))
            {
                children.push(child);
            }
        }
        Ok(children)
    }

    /// The edges touching `node_id` in the staged state, sorted.
    pub(super) fn incident_edges(&mut self, node_id: NodeId) -> Result<Vec<EdgeId>> {
        let mut candidates: BTreeSet<EdgeId> = self.store.edges_of(node_id)?.into_iter().collect();
        if let Some(staged) = self.staged_incidence.get(&node_id) {
            candidates.extend(staged.iter().copied());
        }
        let mut edges = Vec::new();
        for edge_id in candidates {
            self.load_edge(edge_id)?;
            if self
                .edge(edge_id)
                .is_some_and(|edge| edge.other_end(node_id).is_some())
            {
                edges.push(edge_id);
            }
        }
        Ok(edges)
    }

    fn delete_subtree(&mut self, root: NodeId) -> Result<()> {
        let mut pending = vec![root];
        while let Some(node_id) = pending.pop() {
            pending.extend(self.children(node_id)?);
            for edge_id in self.incident_edges(node_id)? {
                self.after_edges.insert(edge_id, None);
            }
            self.after_nodes.insert(node_id, None);
        }
        Ok(())
    }

    /// The node and its ancestors, the node first. Loads what it needs.
    fn ancestry(&mut self, node_id: NodeId) -> Result<Vec<NodeId>> {
        let mut chain = vec![node_id];
        let mut current = node_id;
        // Parents never change, so the staged or the committed value gives the same chain;
        // a deleted node still has its committed value to walk through.
        while chain.len() <= Layer::ALL.len() {
            self.load_node(current)?;
            let parent = self
                .node(current)
                .or_else(|| self.before_nodes.get(&current).and_then(Option::as_ref))
                .and_then(|node| node.parent);
            match parent {
                Some(parent) => {
                    chain.push(parent);
                    current = parent;
                }
                None => break,
            }
        }
        Ok(chain)
    }

    pub(super) fn scope_of(&mut self, edge: &Edge) -> Result<Scope> {
        let src = self.ancestry(edge.src)?;
        let dst = self.ancestry(edge.dst)?;
        Scope::of_edge(&src, &dst).ok_or(Error::SelfLoop {
            edge_id: edge.id,
            node_id: edge.src,
        })
    }
}
