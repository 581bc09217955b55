//! Local graphs in compressed sparse row form: what the store snapshots and planners search.

use rkyv::{Archive, Deserialize, Serialize};

use crate::{Edge, EdgeId, NodeId, Relation, TaskMode, TraversalStatus};

/// Status code of an edge without a traversal status (not a traversable edge).
pub const STATUS_NONE: u8 = u8::MAX;
/// Status code of a Traversable edge.
pub const STATUS_TRAVERSABLE: u8 = 0;
/// Status code of a Blocked edge.
pub const STATUS_BLOCKED: u8 = 1;
/// Status code of an edge of Unknown status.
pub const STATUS_UNKNOWN: u8 = 2;

/// A projected local graph in compressed sparse row form. Edges are undirected: each appears
/// once in each direction.
#[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct CsrGraph {
    /// The scope's last revision this graph reflects.
    pub revision: u64,
    /// [`TaskMode::code`] of the mode projected.
    pub mode_code: u8,
    /// Node ids, ascending; a node's index here is its CSR index.
    pub node_ids: Vec<u64>,
    /// `offsets[i]..offsets[i + 1]` are the arcs of node `i`; `node_ids.len() + 1` entries.
    pub offsets: Vec<u32>,
    /// Arc heads, as node indexes.
    pub targets: Vec<u32>,
    /// Arc weights ([`Relation::weight`]).
    pub weights: Vec<f64>,
    /// Arc traversal status: 0 Traversable, 1 Blocked, 2 Unknown, [`STATUS_NONE`] otherwise.
    pub status: Vec<u8>,
    /// Arc relation codes.
    pub relations: Vec<u8>,
    /// Arc edge ids.
    pub edge_ids: Vec<u64>,
}

/// The status code of a relation in [`CsrGraph::status`].
pub fn status_code(relation: &Relation) -> u8 {
    match relation {
        Relation::Traversable { status, .. } => match status {
            TraversalStatus::Traversable => STATUS_TRAVERSABLE,
            TraversalStatus::Blocked => STATUS_BLOCKED,
            TraversalStatus::Unknown => STATUS_UNKNOWN,
        },
        Relation::Symbolic { .. } | Relation::Observational { .. } => STATUS_NONE,
    }
}

impl CsrGraph {
    /// Builds the CSR of `edges`, stamped with `revision`.
    ///
    /// # Panics
    /// Never for a graph of fewer than 2^32 arcs, which a local graph cannot reach: node and
    /// arc indexes are u32 (`debug_assert`ed).
    pub fn from_edges(revision: u64, mode: TaskMode, edges: &[Edge]) -> CsrGraph {
        let mut node_ids: Vec<u64> = edges
            .iter()
            .flat_map(|edge| [edge.src.0, edge.dst.0])
            .collect();
        node_ids.sort_unstable();
        node_ids.dedup();
        let index = |id: u64| node_ids.binary_search(&id).unwrap_or_default();
        let mut degree = vec![0u32; node_ids.len() + 1];
        for edge in edges {
            degree[index(edge.src.0) + 1] += 1;
            degree[index(edge.dst.0) + 1] += 1;
        }
        let mut offsets = degree;
        for i in 1..offsets.len() {
            offsets[i] += offsets[i - 1];
        }
        let arcs = edges.len() * 2;
        debug_assert!(u32::try_from(arcs).is_ok());
        let mut cursor: Vec<u32> = offsets[..node_ids.len()].to_vec();
        let mut targets = vec![0u32; arcs];
        let mut weights = vec![0f64; arcs];
        let mut status = vec![STATUS_NONE; arcs];
        let mut relations = vec![0u8; arcs];
        let mut edge_ids = vec![0u64; arcs];
        for edge in edges {
            let (src, dst) = (index(edge.src.0), index(edge.dst.0));
            for (from, to) in [(src, dst), (dst, src)] {
                let slot = cursor[from] as usize;
                cursor[from] += 1;
                targets[slot] = u32::try_from(to).unwrap_or(u32::MAX);
                weights[slot] = edge.relation.weight();
                status[slot] = status_code(&edge.relation);
                relations[slot] = edge.relation.kind().code();
                edge_ids[slot] = edge.id.0;
            }
        }
        CsrGraph {
            revision,
            mode_code: mode.code(),
            node_ids,
            offsets,
            targets,
            weights,
            status,
            relations,
            edge_ids,
        }
    }
}

/// Why arrays do not form a CSR graph, if they do not: offsets not ascending from 0 to the
/// number of arcs, an arc head out of range, per-arc arrays of different lengths.
pub fn csr_shape_problem(
    nodes: usize,
    offsets: impl ExactSizeIterator<Item = u32>,
    targets: impl ExactSizeIterator<Item = u32>,
    per_arc_lengths: [usize; 4],
) -> Option<String> {
    let arcs = targets.len();
    if offsets.len() != nodes + 1 {
        return Some(format!("{} offsets for {nodes} nodes", offsets.len()));
    }
    if let Some(length) = per_arc_lengths.iter().find(|&&length| length != arcs) {
        return Some(format!(
            "a per-arc array has {length} entries for {arcs} arcs"
        ));
    }
    let mut previous = 0u32;
    for (index, offset) in offsets.enumerate() {
        if (index == 0 && offset != 0) || offset < previous || offset as usize > arcs {
            return Some(format!("offset {index} is {offset}"));
        }
        previous = offset;
    }
    if previous as usize != arcs {
        return Some(format!("last offset {previous} for {arcs} arcs"));
    }
    for (arc, head) in targets.enumerate() {
        if head as usize >= nodes {
            return Some(format!("arc {arc} points at node index {head} of {nodes}"));
        }
    }
    None
}

impl CsrGraph {
    /// Why this graph is malformed, if it is (see [`csr_shape_problem`]).
    pub fn shape_problem(&self) -> Option<String> {
        csr_shape_problem(
            self.node_ids.len(),
            self.offsets.iter().copied(),
            self.targets.iter().copied(),
            [
                self.weights.len(),
                self.status.len(),
                self.relations.len(),
                self.edge_ids.len(),
            ],
        )
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.node_ids.len()
    }

    /// Number of arcs (twice the number of edges).
    pub fn arc_count(&self) -> usize {
        self.targets.len()
    }

    /// The CSR index of a node id.
    pub fn index_of(&self, node: NodeId) -> Option<usize> {
        self.node_ids.binary_search(&node.0).ok()
    }

    /// The node id at a CSR index.
    pub fn node_at(&self, index: usize) -> Option<NodeId> {
        self.node_ids.get(index).map(|id| NodeId(*id))
    }

    /// The arc range of the node at `index`; empty for an index out of range.
    pub fn arcs(&self, index: usize) -> std::ops::Range<usize> {
        match (self.offsets.get(index), self.offsets.get(index + 1)) {
            (Some(&start), Some(&end)) => start as usize..end as usize,
            _ => 0..0,
        }
    }

    /// The edge id of an arc.
    pub fn edge_at(&self, arc: usize) -> Option<EdgeId> {
        self.edge_ids.get(arc).map(|id| EdgeId(*id))
    }

    /// Whether an arc may be planned over: a traversable edge that is not Blocked.
    pub fn is_passable(&self, arc: usize) -> bool {
        matches!(
            self.status.get(arc),
            Some(&STATUS_TRAVERSABLE) | Some(&STATUS_UNKNOWN)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_edge_becomes_two_arcs_grouped_by_tail() {
        let edges = [
            Edge::new(
                EdgeId(1),
                NodeId(10),
                NodeId(20),
                Relation::traversable(1.0),
            ),
            Edge::new(
                EdgeId(2),
                NodeId(20),
                NodeId(30),
                Relation::Traversable {
                    cost: 2.0,
                    status: TraversalStatus::Blocked,
                },
            ),
        ];
        let graph = CsrGraph::from_edges(3, TaskMode::PathFinding, &edges);
        assert_eq!(graph.node_ids, [10, 20, 30]);
        assert_eq!(graph.offsets, [0, 1, 3, 4]);
        let middle = graph.index_of(NodeId(20)).expect("present");
        let heads: Vec<u32> = graph.arcs(middle).map(|arc| graph.targets[arc]).collect();
        assert_eq!(heads, [0, 2]);
        let blocked: Vec<bool> = graph
            .arcs(middle)
            .map(|arc| graph.is_passable(arc))
            .collect();
        assert_eq!(blocked, [true, false]);
        assert_eq!(graph.arcs(99), 0..0);
        assert_eq!(graph.shape_problem(), None);
        let mut broken = graph.clone();
        broken.targets[0] = 7;
        assert!(broken.shape_problem().is_some());
        broken = graph;
        broken.offsets.pop();
        assert!(broken.shape_problem().is_some());
    }
}
