//! The flat baselines: one Dijkstra over the whole Pose layer.
//!
//! * `flat`: the paper's "original graph": every edge between two poses, of every relation, in
//!   one adjacency; the search skips the arcs that are not traversable (or Blocked) on the fly.
//! * `flat-subsampled`: the same over the traversable pose edges only (Blocked ones are still
//!   skipped on the fly, as in the projected local graphs).
//!
//! Both are built once per map revision and reused across queries; a [`crate::Planner`] rebuilds
//! its graph when [`SceneRead::revision`] has moved, unless it was told of the one status change
//! that moved it ([`crate::Planner::note_edge_status`]): then the changed edge's arcs are patched
//! in place, as a flat planner that owns its graph would do.

use std::collections::HashSet;

use spade_model::read::SceneRead;
use spade_model::{
    CsrGraph, Edge, EdgeId, NodeId, Relation, RelationKind, STATUS_BLOCKED, STATUS_NONE, TaskMode,
    TraversalStatus, status_code,
};

use crate::index::PoseIndex;
use crate::search::{Bans, Counters, Goal, Path, Search, passable_weight, passable_weights};
use crate::{MAX_BLOCKED_LISTED, NoPathReason, Result, scene_error};

/// A pose-layer graph for a flat baseline.
#[derive(Clone, Debug)]
pub struct FlatGraph {
    graph: CsrGraph,
    /// Each arc's weight, or infinity where the arc may not be used (Blocked, another
    /// relation): what the search reads per arc, patched with the status.
    passable: Vec<f64>,
    /// `(edge id, arc)` for every arc, sorted: where an edge's two arcs are, for a patch.
    arcs_by_edge: Vec<(u64, u32)>,
    subsampled: bool,
    revision: u64,
}

/// A flat search's answer: the pose sequence with the edges taken.
pub(crate) struct FlatPath {
    /// `(pose, arrived by (edge, cost))`, the start first.
    pub poses: Vec<(NodeId, Option<(spade_model::EdgeId, f64)>)>,
}

impl FlatGraph {
    /// Reads every edge once and keeps those between two poses of `index` (`subsampled`: only
    /// the traversable ones), stamped with the scene's revision.
    ///
    /// # Errors
    /// [`crate::PlanError::Scene`] if the scene cannot be read.
    pub fn build<S: SceneRead>(scene: &S, index: &PoseIndex, subsampled: bool) -> Result<Self> {
        // Read before the edges: a write that lands during the read leaves the stamp behind
        // the scene, so the next plan rebuilds rather than keeps a half-old graph.
        let revision = scene.revision().map_err(scene_error)?;
        let mut edges: Vec<Edge> = Vec::new();
        scene
            .for_each_edge(&mut |edge| {
                let poses = index.pose(edge.src).is_some() && index.pose(edge.dst).is_some();
                let kept = !subsampled || edge.relation.kind() == RelationKind::Traversable;
                if poses && kept && edge.src != edge.dst {
                    edges.push(edge.clone());
                }
            })
            .map_err(scene_error)?;
        let graph = CsrGraph::from_edges(revision, TaskMode::PathFinding, &edges);
        let mut arcs_by_edge: Vec<(u64, u32)> = graph
            .edge_ids
            .iter()
            .enumerate()
            .filter_map(|(arc, edge_id)| Some((*edge_id, u32::try_from(arc).ok()?)))
            .collect();
        arcs_by_edge.sort_unstable();
        Ok(FlatGraph {
            passable: passable_weights(&graph),
            graph,
            arcs_by_edge,
            subsampled,
            revision,
        })
    }

    /// Sets the status of `edge_id`'s arcs in place and stamps the graph with `revision` (the
    /// revision the status write created). Returns how many arcs changed hands: 0 for an edge
    /// the graph does not hold (not between two poses), which is then only restamped.
    pub fn patch_status(
        &mut self,
        edge_id: EdgeId,
        status: TraversalStatus,
        revision: u64,
    ) -> usize {
        let code = status_code(&Relation::Traversable { cost: 0.0, status });
        let first = self.arcs_by_edge.partition_point(|(id, _)| *id < edge_id.0);
        let mut patched = 0;
        for (_, arc) in self
            .arcs_by_edge
            .get(first..)
            .unwrap_or(&[])
            .iter()
            .take_while(|(id, _)| *id == edge_id.0)
        {
            let arc = *arc as usize;
            if let Some(slot) = self.graph.status.get_mut(arc) {
                *slot = code;
                patched += 1;
            }
            if let Some(slot) = self.passable.get_mut(arc) {
                *slot = passable_weight(&self.graph, arc);
            }
        }
        self.revision = revision;
        patched
    }

    /// The scene revision the graph was built from.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Whether this is the traversable-only graph.
    pub fn is_subsampled(&self) -> bool {
        self.subsampled
    }

    /// The pose-layer CSR the baseline searches (benchmarks export it to other libraries).
    pub fn graph(&self) -> &CsrGraph {
        &self.graph
    }

    /// Edges in the adjacency: the graph size the baseline exposes to every query.
    pub fn edge_count(&self) -> usize {
        self.graph.arc_count() / 2
    }

    /// The cheapest path from `start` to any of `goals`, not over `avoid_edges`; `None` if there
    /// is none.
    pub(crate) fn shortest(
        &self,
        search: &mut Search,
        start: NodeId,
        goals: &[NodeId],
        avoid_edges: &[EdgeId],
        counters: &mut Counters,
    ) -> Option<FlatPath> {
        if goals.contains(&start) {
            return Some(FlatPath {
                poses: vec![(start, None)],
            });
        }
        let slot = |node: NodeId| {
            self.graph
                .index_of(node)
                .and_then(|index| u32::try_from(index).ok())
        };
        let source = slot(start)?;
        let wanted: HashSet<u32> = goals.iter().filter_map(|goal| slot(*goal)).collect();
        let mut goal_slots: Vec<Goal> = wanted
            .into_iter()
            .map(|node| Goal {
                node,
                finish_cost: 0.0,
            })
            .collect();
        goal_slots.sort_unstable_by_key(|goal| goal.node);
        let bans = (!avoid_edges.is_empty()).then(|| Bans {
            edges: avoid_edges.iter().map(|edge_id| edge_id.0).collect(),
            nodes: HashSet::new(),
        });
        let Path { nodes, arcs, .. } = search.shortest_passable(
            &self.graph,
            &self.passable,
            source,
            &goal_slots,
            bans.as_ref(),
            counters,
        )?;
        let mut poses = vec![(start, None)];
        for (step, arc) in arcs.iter().enumerate() {
            let arc = *arc as usize;
            let head = nodes.get(step + 1).copied()? as usize;
            let pose = self.graph.node_at(head)?;
            let edge = self.graph.edge_at(arc)?;
            let cost = self.graph.weights.get(arc).copied()?;
            poses.push((pose, Some((edge, cost))));
        }
        Some(FlatPath { poses })
    }

    /// Why [`FlatGraph::shortest`] found no route from `start` to `goals`: the Blocked edges on
    /// the shortest route with statuses ignored, or none such route at all.
    pub(crate) fn explain(
        &self,
        search: &mut Search,
        start: NodeId,
        goals: &[NodeId],
    ) -> NoPathReason {
        let base: Vec<f64> = self
            .graph
            .weights
            .iter()
            .zip(&self.graph.status)
            .map(|(&weight, &status)| {
                if status != STATUS_NONE && weight.is_finite() && weight >= 0.0 {
                    weight
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        let slot = |node: NodeId| {
            self.graph
                .index_of(node)
                .and_then(|index| u32::try_from(index).ok())
        };
        let Some(source) = slot(start) else {
            return NoPathReason::Disconnected;
        };
        let goal_slots: Vec<Goal> = goals
            .iter()
            .filter_map(|goal| slot(*goal))
            .map(|node| Goal {
                node,
                finish_cost: 0.0,
            })
            .collect();
        let found = search.shortest_passable(
            &self.graph,
            &base,
            source,
            &goal_slots,
            None,
            &mut Counters::default(),
        );
        let Some(path) = found else {
            return NoPathReason::Disconnected;
        };
        let mut edges: Vec<EdgeId> = Vec::new();
        for arc in path.arcs {
            let arc = arc as usize;
            if self.graph.status.get(arc) == Some(&STATUS_BLOCKED)
                && let Some(edge) = self.graph.edge_at(arc)
                && !edges.contains(&edge)
            {
                edges.push(edge);
            }
        }
        edges.truncate(MAX_BLOCKED_LISTED);
        NoPathReason::Blocked { edges }
    }
}
