//! One cell of the overlay: a target, its pose graph (every level's poses and the level
//! crossings between them), its boundary poses and the shortest distances between them inside
//! the cell.

use rkyv::{Archive, Deserialize, Serialize};
use spade_model::read::SceneRead;
use spade_model::{
    CsrGraph, NodeId, RelationKind, STATUS_NONE, STATUS_TRAVERSABLE, STATUS_UNKNOWN, Scope,
    TaskMode,
};

use crate::search::{Counters, Search};
use crate::{Result, scene_error};

/// A traversable edge from a pose of this cell to a pose of another target: one arc of the
/// overlay's crossing graph.
#[derive(Archive, Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct CrossArc {
    /// The edge.
    pub edge: u64,
    /// Its end in this cell.
    pub from: u64,
    /// The other target.
    pub to_target: u64,
    /// Its end in that target.
    pub to: u64,
    /// Its cost, metres (finite and `>= 0`: other edges are left out).
    pub weight: f64,
    /// Its status code ([`spade_model::STATUS_TRAVERSABLE`] and so on).
    pub status: u8,
}

impl CrossArc {
    /// Whether a route may use it now (not Blocked).
    pub fn is_passable(&self) -> bool {
        passable_status(self.status)
    }

    /// Its cost over `weights`: infinite if it is Blocked and only passable edges count.
    pub(crate) fn weight_over(&self, weights: super::search::Weights) -> f64 {
        match weights {
            super::search::Weights::Current if !self.is_passable() => f64::INFINITY,
            super::search::Weights::Current | super::search::Weights::Base => self.weight,
        }
    }
}

/// A target as a cell of the overlay.
///
/// The cell's graph holds every pose of the target's levels (node index = the pose's place in
/// the sorted id list, poses without edges included) and the traversable edges between them:
/// those inside each level (`Scope::Within(level)`) and the level crossings
/// (`Scope::Between(level, level)`). Boundary poses are those with a crossing edge into another
/// target. The two cliques hold, row by row, the distance inside the cell from each boundary
/// pose to each other one: over passable edges (`clique`) and over every usable edge whatever
/// its status (`base_clique`, what the landmarks are computed on, so that a Blocked edge never
/// makes a lower bound wrong). Unreachable pairs are infinite.
#[derive(Archive, Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Cell {
    /// The target.
    pub target: u64,
    /// Its levels, by id.
    pub levels: Vec<u64>,
    /// The level crossing scopes read into the graph, sorted.
    pub level_scopes: Vec<(u64, u64)>,
    /// The pose graph (node ids: every pose of the levels, ascending).
    pub graph: CsrGraph,
    /// Per arc: its weight if it may be used now, else infinity.
    pub passable: Vec<f64>,
    /// Per arc: its weight if it may be used with any status (finite, `>= 0`), else infinity.
    pub base: Vec<f64>,
    /// Crossing arcs out of the cell, by (node index of their end here, edge id): the order of
    /// the overlay node graph's arcs out of this cell.
    pub crossings: Vec<CrossArc>,
    /// Node indexes of the boundary poses, ascending.
    pub boundary: Vec<u32>,
    /// `boundary.len()` squared distances, row-major, over passable edges.
    pub clique: Vec<f64>,
    /// The same over every usable edge, statuses ignored.
    pub base_clique: Vec<f64>,
}

/// Whether an arc of this status may be used now.
pub(crate) fn passable_status(status: u8) -> bool {
    matches!(status, STATUS_TRAVERSABLE | STATUS_UNKNOWN)
}

/// Whether a weight may be searched over at all.
pub(crate) fn usable_weight(weight: f64) -> bool {
    weight.is_finite() && weight >= 0.0
}

/// One traversable pose edge of a cell, before its graph is built.
#[derive(Clone, Copy, Debug)]
struct PoseEdge {
    edge: u64,
    a: u32,
    b: u32,
    weight: f64,
    status: u8,
}

/// What a cell is built from: its levels and their poses, as the scene lists them.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct CellMembers {
    pub levels: Vec<NodeId>,
    /// Every pose of those levels, ascending.
    pub poses: Vec<u64>,
}

impl CellMembers {
    /// Lists the levels of `target` and their poses.
    pub(crate) fn read<S: SceneRead>(scene: &S, target: NodeId) -> Result<CellMembers> {
        let levels = scene.children(Scope::Within(target)).map_err(scene_error)?;
        let mut poses = Vec::new();
        for level in &levels {
            let members = scene.children(Scope::Within(*level)).map_err(scene_error)?;
            poses.extend(members.iter().map(|pose| pose.0));
        }
        poses.sort_unstable();
        poses.dedup();
        Ok(CellMembers { levels, poses })
    }
}

impl Cell {
    /// The node index of a pose of this cell.
    pub fn index_of(&self, pose: u64) -> Option<u32> {
        self.graph
            .node_ids
            .binary_search(&pose)
            .ok()
            .and_then(|index| u32::try_from(index).ok())
    }

    /// The boundary slot of a node index, if it is a boundary pose.
    pub fn slot_of(&self, index: u32) -> Option<usize> {
        self.boundary.binary_search(&index).ok()
    }

    /// The distance inside the cell between boundary slots `from` and `to` over passable edges.
    pub fn clique_at(&self, from: usize, to: usize) -> f64 {
        let k = self.boundary.len();
        self.clique
            .get(from * k + to)
            .copied()
            .unwrap_or(f64::INFINITY)
    }

    /// Reads and customises the cell of `target`: its pose graph from the local graphs of its
    /// levels and of `level_scopes`, its crossings as given, its boundary and both cliques.
    /// The base clique of `previous` is reused when the graph's structure and base weights and
    /// the boundary are unchanged (a status write changes only the passable clique).
    pub(crate) fn build<S: SceneRead>(
        scene: &S,
        target: NodeId,
        members: &CellMembers,
        level_scopes: &[(u64, u64)],
        mut crossings: Vec<CrossArc>,
        previous: Option<&Cell>,
        search: &mut Search,
    ) -> Result<Cell> {
        let pose_index = |pose: u64| {
            members
                .poses
                .binary_search(&pose)
                .ok()
                .and_then(|index| u32::try_from(index).ok())
        };
        let mut edges: Vec<PoseEdge> = Vec::new();
        for level in &members.levels {
            let graph = scene
                .local_graph(Scope::Within(*level), TaskMode::PathFinding)
                .map_err(scene_error)?;
            collect_pose_edges(&graph, &pose_index, &mut edges);
        }
        // A level crossing is kept while it holds a pose edge of the cell (a crossing emptied
        // by a batch is dropped, as a rebuild would not list it).
        let mut kept_scopes = Vec::with_capacity(level_scopes.len());
        for &(a, b) in level_scopes {
            let graph = scene
                .local_graph(Scope::between(NodeId(a), NodeId(b)), TaskMode::PathFinding)
                .map_err(scene_error)?;
            let before = edges.len();
            collect_pose_edges(&graph, &pose_index, &mut edges);
            if edges.len() > before {
                kept_scopes.push((a.min(b), a.max(b)));
            }
        }
        let graph = pose_graph(members.poses.clone(), &mut edges);
        let passable = arc_weights(&graph, true);
        let base = arc_weights(&graph, false);

        crossings.retain(|arc| usable_weight(arc.weight) && pose_index(arc.from).is_some());
        // By tail pose, then edge: the order of the node graph's arcs out of this cell.
        crossings.sort_unstable_by_key(|arc| (pose_index(arc.from), arc.edge));
        crossings.dedup_by_key(|arc| arc.edge);
        let mut boundary: Vec<u32> = crossings
            .iter()
            .filter_map(|arc| pose_index(arc.from))
            .collect();
        boundary.dedup();

        let clique = clique_of(&graph, &passable, &boundary, search);
        let reusable = previous.filter(|previous| {
            previous.boundary == boundary
                && previous.base == base
                && previous.graph.node_ids == graph.node_ids
                && previous.graph.offsets == graph.offsets
                && previous.graph.targets == graph.targets
        });
        let base_clique = match reusable {
            Some(previous) => previous.base_clique.clone(),
            None => clique_of(&graph, &base, &boundary, search),
        };
        let mut level_scopes = kept_scopes;
        level_scopes.sort_unstable();
        level_scopes.dedup();
        Ok(Cell {
            target: target.0,
            levels: members.levels.iter().map(|level| level.0).collect(),
            level_scopes,
            graph,
            passable,
            base,
            crossings,
            boundary,
            clique,
            base_clique,
        })
    }
}

/// Every traversable pose edge of `graph` with both ends among the cell's poses, once.
fn collect_pose_edges(
    graph: &CsrGraph,
    pose_index: &impl Fn(u64) -> Option<u32>,
    edges: &mut Vec<PoseEdge>,
) {
    for (tail_slot, &tail) in graph.node_ids.iter().enumerate() {
        let Some(a) = pose_index(tail) else {
            continue;
        };
        for arc in graph.arcs(tail_slot) {
            let (Some(&head_slot), Some(&weight), Some(&status), Some(&relation), Some(&edge)) = (
                graph.targets.get(arc),
                graph.weights.get(arc),
                graph.status.get(arc),
                graph.relations.get(arc),
                graph.edge_ids.get(arc),
            ) else {
                continue;
            };
            let Some(&head) = graph.node_ids.get(head_slot as usize) else {
                continue;
            };
            // Each undirected edge once: from its smaller end.
            if head <= tail || relation != RelationKind::Traversable.code() {
                continue;
            }
            if let Some(b) = pose_index(head) {
                edges.push(PoseEdge {
                    edge,
                    a,
                    b,
                    weight,
                    status,
                });
            }
        }
    }
}

/// The CSR of a cell: `poses` as its nodes (ascending), `edges` as arcs both ways, each node's
/// arcs by edge id.
fn pose_graph(poses: Vec<u64>, edges: &mut [PoseEdge]) -> CsrGraph {
    edges.sort_unstable_by_key(|edge| edge.edge);
    let nodes = poses.len();
    let mut offsets = vec![0u32; nodes + 1];
    for edge in edges.iter() {
        for end in [edge.a, edge.b] {
            if let Some(count) = offsets.get_mut(end as usize + 1) {
                *count += 1;
            }
        }
    }
    for i in 1..offsets.len() {
        offsets[i] += offsets[i - 1];
    }
    let arcs = edges.len() * 2;
    let mut cursor: Vec<u32> = offsets[..nodes].to_vec();
    let mut targets = vec![0u32; arcs];
    let mut weights = vec![0f64; arcs];
    let mut status = vec![STATUS_NONE; arcs];
    let relations = vec![RelationKind::Traversable.code(); arcs];
    let mut edge_ids = vec![0u64; arcs];
    for edge in edges.iter() {
        for (from, to) in [(edge.a, edge.b), (edge.b, edge.a)] {
            let Some(slot) = cursor.get_mut(from as usize) else {
                continue;
            };
            let arc = *slot as usize;
            *slot += 1;
            if let (Some(head), Some(weight), Some(code), Some(id)) = (
                targets.get_mut(arc),
                weights.get_mut(arc),
                status.get_mut(arc),
                edge_ids.get_mut(arc),
            ) {
                *head = to;
                *weight = edge.weight;
                *code = edge.status;
                *id = edge.edge;
            }
        }
    }
    CsrGraph {
        revision: 0,
        mode_code: TaskMode::PathFinding.code(),
        node_ids: poses,
        offsets,
        targets,
        weights,
        status,
        relations,
        edge_ids,
    }
}

/// Per arc: its weight where usable (and passable, when `passable_only`), else infinity.
fn arc_weights(graph: &CsrGraph, passable_only: bool) -> Vec<f64> {
    graph
        .weights
        .iter()
        .zip(&graph.status)
        .map(|(&weight, &status)| {
            let status_ok = if passable_only {
                passable_status(status)
            } else {
                status != STATUS_NONE
            };
            if status_ok && usable_weight(weight) {
                weight
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// Row by row, the distance over `weights` from each boundary node to each other one.
fn clique_of(graph: &CsrGraph, weights: &[f64], boundary: &[u32], search: &mut Search) -> Vec<f64> {
    let k = boundary.len();
    let mut table = vec![f64::INFINITY; k * k];
    let mut counters = Counters::default();
    for (row, &from) in boundary.iter().enumerate() {
        search.settle(graph, weights, &[(from, 0.0)], None, &mut counters);
        for (column, &to) in boundary.iter().enumerate() {
            if let Some(entry) = table.get_mut(row * k + column) {
                *entry = search.distance(to as usize);
            }
        }
    }
    table
}
