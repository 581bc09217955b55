//! The minimal CSR Dijkstra kernel the peers benchmark measures our planner against: what
//! MEASURED.md calls "a tight point-to-point Dijkstra" (CSR adjacency of the passable arcs
//! only, `BinaryHeap` with lazy deletion, distance array reused across queries and reset
//! through a touched list, early exit at the target). No path is reconstructed: it returns the
//! cost, which is all the peers return too.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use spade_model::CsrGraph;

/// A passable-arcs-only CSR: `offsets[i]..offsets[i + 1]` index `heads` and `weights`.
#[derive(Debug, Default)]
pub(crate) struct KernelGraph {
    pub offsets: Vec<u32>,
    pub heads: Vec<u32>,
    pub weights: Vec<f64>,
}

impl KernelGraph {
    /// The passable arcs of `graph` (traversable, not Blocked, finite non-negative weight),
    /// with the same node indexes.
    pub(crate) fn from_csr(graph: &CsrGraph) -> KernelGraph {
        let mut kernel = KernelGraph {
            offsets: Vec::with_capacity(graph.node_count() + 1),
            heads: Vec::with_capacity(graph.arc_count()),
            weights: Vec::with_capacity(graph.arc_count()),
        };
        kernel.offsets.push(0);
        for node in 0..graph.node_count() {
            for arc in graph.arcs(node) {
                let (Some(&head), Some(&weight)) = (graph.targets.get(arc), graph.weights.get(arc))
                else {
                    continue;
                };
                if graph.is_passable(arc) && weight.is_finite() && weight >= 0.0 {
                    kernel.heads.push(head);
                    kernel.weights.push(weight);
                }
            }
            kernel
                .offsets
                .push(u32::try_from(kernel.heads.len()).unwrap_or(u32::MAX));
        }
        kernel
    }

    pub(crate) fn node_count(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Undirected edges: every edge is two arcs.
    pub(crate) fn edge_count(&self) -> usize {
        self.heads.len() / 2
    }

    /// `(tail, head, weight)` of every edge once, tail < head, parallel edges merged into the
    /// cheapest (which changes no shortest-path cost): the edge list the other peers are built
    /// from, so that each can use its simple-graph type.
    pub(crate) fn edges(&self) -> Vec<(u32, u32, f64)> {
        let mut edges = Vec::with_capacity(self.edge_count());
        for tail in 0..self.node_count() {
            let (start, end) = (self.offsets[tail] as usize, self.offsets[tail + 1] as usize);
            for arc in start..end {
                let head = self.heads[arc];
                if (tail as u32) < head {
                    edges.push((tail as u32, head, self.weights[arc]));
                }
            }
        }
        edges.sort_unstable_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.total_cmp(&b.2)));
        edges.dedup_by(|later, first| (later.0, later.1) == (first.0, first.1));
        edges
    }
}

/// Reused query state.
#[derive(Debug, Default)]
pub(crate) struct Kernel {
    dist: Vec<f64>,
    touched: Vec<u32>,
    heap: BinaryHeap<Reverse<(u64, u32)>>,
}

impl Kernel {
    /// The cost of the cheapest path from `source` to `target`; `None` if unreachable. Weights
    /// are non-negative, so the bits of an `f64` order as the values do.
    pub(crate) fn cost(&mut self, graph: &KernelGraph, source: u32, target: u32) -> Option<f64> {
        let nodes = graph.node_count();
        if self.dist.len() < nodes {
            self.dist.resize(nodes, f64::INFINITY);
        }
        for node in self.touched.drain(..) {
            self.dist[node as usize] = f64::INFINITY;
        }
        self.heap.clear();
        if source as usize >= nodes || target as usize >= nodes {
            return None;
        }
        self.dist[source as usize] = 0.0;
        self.touched.push(source);
        self.heap.push(Reverse((0f64.to_bits(), source)));
        while let Some(Reverse((bits, node))) = self.heap.pop() {
            let cost = f64::from_bits(bits);
            if node == target {
                return Some(cost);
            }
            if cost > self.dist[node as usize] {
                continue;
            }
            let (start, end) = (
                graph.offsets[node as usize] as usize,
                graph.offsets[node as usize + 1] as usize,
            );
            for (&head, &weight) in graph.heads[start..end]
                .iter()
                .zip(&graph.weights[start..end])
            {
                let next = cost + weight;
                let slot = &mut self.dist[head as usize];
                if next < *slot {
                    if slot.is_infinite() {
                        self.touched.push(head);
                    }
                    *slot = next;
                    self.heap.push(Reverse((next.to_bits(), head)));
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use spade_model::{Edge, EdgeId, NodeId, Relation, TaskMode, TraversalStatus};

    use super::*;

    #[test]
    fn kernel_finds_the_cheaper_way_and_skips_blocked_arcs() {
        let edge = |id: u64, a: u64, b: u64, cost: f64| {
            Edge::new(
                EdgeId(id),
                NodeId(a),
                NodeId(b),
                Relation::traversable(cost),
            )
        };
        let blocked = Edge::new(
            EdgeId(4),
            NodeId(1),
            NodeId(4),
            Relation::Traversable {
                cost: 0.1,
                status: TraversalStatus::Blocked,
            },
        );
        let edges = [
            edge(1, 1, 2, 1.0),
            edge(2, 2, 4, 1.0),
            edge(3, 1, 4, 5.0),
            blocked,
        ];
        let graph = KernelGraph::from_csr(&CsrGraph::from_edges(1, TaskMode::PathFinding, &edges));
        assert_eq!(graph.edge_count(), 3);
        assert_eq!(graph.edges().len(), 3);
        let mut kernel = Kernel::default();
        assert_eq!(kernel.cost(&graph, 0, 2), Some(2.0));
        assert_eq!(kernel.cost(&graph, 2, 0), Some(2.0));
        assert_eq!(kernel.cost(&graph, 0, 9), None);
    }
}
