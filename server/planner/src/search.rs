//! The shortest-path kernel: point-to-set Dijkstra over a [`CsrGraph`], and Yen's k loopless
//! shortest paths on top of it.
//!
//! One [`Search`] is reused across queries: its arrays grow to the largest graph searched and are
//! never cleared; an epoch stamp says which entries belong to the current query (MEASURED.md: a
//! tight kernel with lazy deletion, reused state and early exit).

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet};

use spade_model::CsrGraph;

/// What a search touched: the planner's evidence.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Counters {
    /// Nodes popped from the heap with their final distance.
    pub settled: u64,
    /// Arcs looked at from settled nodes, including those skipped as impassable.
    pub relaxed: u64,
}

/// What a search must not use (Yen's spur searches, local repairs).
#[derive(Clone, Debug, Default)]
pub(crate) struct Bans {
    /// Edge ids never to cross.
    pub edges: HashSet<u64>,
    /// Node indexes never to enter.
    pub nodes: HashSet<u32>,
}

impl Bans {
    fn is_empty(&self) -> bool {
        self.edges.is_empty() && self.nodes.is_empty()
    }
}

/// A goal node of a point-to-set search, with the cost of finishing from it (a crossing that
/// follows, say); the search returns the goal with the least `distance + finish_cost`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Goal {
    /// CSR index.
    pub node: u32,
    /// Cost added on arrival, `>= 0`.
    pub finish_cost: f64,
}

/// A path found by the kernel, as CSR indexes.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Path {
    /// Nodes, source first.
    pub nodes: Vec<u32>,
    /// Arcs, `arcs[i]` from `nodes[i]` to `nodes[i + 1]`.
    pub arcs: Vec<u32>,
    /// Sum of the arc weights (without the goal's finish cost).
    pub cost: f64,
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    cost: f64,
    node: u32,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Entry {}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Entry {
    /// Reversed, so that `BinaryHeap` pops the cheapest first; ties by node index.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .cost
            .total_cmp(&self.cost)
            .then_with(|| other.node.cmp(&self.node))
    }
}

const NONE: u32 = u32::MAX;

/// Whether an arc may be searched over: passable (traversable, not Blocked) with a usable
/// weight. A negative or non-finite weight would break Dijkstra, so such arcs are skipped.
pub(crate) fn arc_usable(graph: &CsrGraph, arc: usize) -> bool {
    graph.is_passable(arc)
        && graph
            .weights
            .get(arc)
            .is_some_and(|weight| weight.is_finite() && *weight >= 0.0)
}

/// Reusable Dijkstra state.
#[derive(Debug, Default)]
pub(crate) struct Search {
    dist: Vec<f64>,
    prev_node: Vec<u32>,
    prev_arc: Vec<u32>,
    stamp: Vec<u32>,
    finish: Vec<f64>,
    goal_stamp: Vec<u32>,
    epoch: u32,
    heap: BinaryHeap<Entry>,
}

impl Search {
    fn begin(&mut self, nodes: usize) {
        if self.dist.len() < nodes {
            self.dist.resize(nodes, f64::INFINITY);
            self.prev_node.resize(nodes, NONE);
            self.prev_arc.resize(nodes, NONE);
            self.stamp.resize(nodes, 0);
            self.finish.resize(nodes, 0.0);
            self.goal_stamp.resize(nodes, 0);
        }
        if self.epoch == u32::MAX {
            self.stamp.iter_mut().for_each(|stamp| *stamp = 0);
            self.goal_stamp.iter_mut().for_each(|stamp| *stamp = 0);
            self.epoch = 0;
        }
        self.epoch += 1;
        self.heap.clear();
    }

    fn distance(&self, node: usize) -> f64 {
        if self.stamp.get(node) == Some(&self.epoch) {
            self.dist.get(node).copied().unwrap_or(f64::INFINITY)
        } else {
            f64::INFINITY
        }
    }

    /// The cheapest path from `source` to any of `goals` (by distance plus finish cost), not
    /// using impassable arcs nor anything in `bans`. Stops as soon as no cheaper goal can follow.
    pub(crate) fn shortest(
        &mut self,
        graph: &CsrGraph,
        source: u32,
        goals: &[Goal],
        bans: Option<&Bans>,
        counters: &mut Counters,
    ) -> Option<Path> {
        let nodes = graph.node_count();
        if source as usize >= nodes || goals.is_empty() {
            return None;
        }
        self.begin(nodes);
        let epoch = self.epoch;
        for goal in goals {
            let slot = goal.node as usize;
            if slot >= nodes || !(goal.finish_cost >= 0.0 && goal.finish_cost.is_finite()) {
                continue;
            }
            if self.goal_stamp[slot] != epoch || goal.finish_cost < self.finish[slot] {
                self.finish[slot] = goal.finish_cost;
            }
            self.goal_stamp[slot] = epoch;
        }
        let bans = bans.filter(|bans| !bans.is_empty());
        if bans.is_some_and(|bans| bans.nodes.contains(&source)) {
            return None;
        }
        let source_slot = source as usize;
        self.dist[source_slot] = 0.0;
        self.prev_node[source_slot] = NONE;
        self.prev_arc[source_slot] = NONE;
        self.stamp[source_slot] = epoch;
        self.heap.push(Entry {
            cost: 0.0,
            node: source,
        });
        let mut best: Option<(u32, f64)> = None;
        while let Some(Entry { cost, node }) = self.heap.pop() {
            if best.is_some_and(|(_, total)| cost >= total) {
                break;
            }
            let slot = node as usize;
            if cost > self.dist[slot] {
                continue; // stale entry (lazy deletion)
            }
            counters.settled += 1;
            if self.goal_stamp[slot] == epoch {
                let total = cost + self.finish[slot];
                if best.is_none_or(|(_, known)| total < known) {
                    best = Some((node, total));
                }
            }
            for arc in graph.arcs(slot) {
                counters.relaxed += 1;
                if !arc_usable(graph, arc) {
                    continue;
                }
                let (Some(&head), Some(&weight)) = (graph.targets.get(arc), graph.weights.get(arc))
                else {
                    continue;
                };
                if let Some(bans) = bans {
                    let edge = graph.edge_ids.get(arc).copied().unwrap_or_default();
                    if bans.edges.contains(&edge) || bans.nodes.contains(&head) {
                        continue;
                    }
                }
                let head_slot = head as usize;
                if head_slot >= nodes {
                    continue;
                }
                let next = cost + weight;
                if next < self.distance(head_slot) {
                    self.dist[head_slot] = next;
                    self.prev_node[head_slot] = node;
                    self.prev_arc[head_slot] = u32::try_from(arc).unwrap_or(NONE);
                    self.stamp[head_slot] = epoch;
                    self.heap.push(Entry {
                        cost: next,
                        node: head,
                    });
                }
            }
        }
        let (goal, _) = best?;
        self.path_to(goal)
    }

    /// The path the last search found to `node`, walking the predecessors back to the source.
    fn path_to(&self, node: u32) -> Option<Path> {
        let slot = node as usize;
        let cost = self.distance(slot);
        if !cost.is_finite() {
            return None;
        }
        let mut nodes = vec![node];
        let mut arcs = Vec::new();
        let mut current = slot;
        while self.prev_node[current] != NONE {
            arcs.push(self.prev_arc[current]);
            nodes.push(self.prev_node[current]);
            current = self.prev_node[current] as usize;
            if nodes.len() > self.dist.len() + 1 {
                return None; // a cycle in the predecessors would be a kernel bug
            }
        }
        nodes.reverse();
        arcs.reverse();
        Some(Path { nodes, arcs, cost })
    }

    /// Up to `k` loopless shortest paths from `source` to `target`, cheapest first (Yen).
    /// Paths differ in their node sequences: parallel edges do not make an alternative.
    pub(crate) fn k_shortest(
        &mut self,
        graph: &CsrGraph,
        source: u32,
        target: u32,
        k: usize,
        base: &Bans,
        counters: &mut Counters,
    ) -> Vec<Path> {
        let goal = [Goal {
            node: target,
            finish_cost: 0.0,
        }];
        let mut found: Vec<Path> = Vec::new();
        if k == 0 {
            return found;
        }
        let Some(first) = self.shortest(graph, source, &goal, Some(base), counters) else {
            return found;
        };
        found.push(first);
        let mut candidates: Vec<Path> = Vec::new();
        while found.len() < k {
            let Some(last) = found.last().cloned() else {
                break;
            };
            for spur_at in 0..last.nodes.len().saturating_sub(1) {
                let root_nodes = &last.nodes[..=spur_at];
                let root_arcs = &last.arcs[..spur_at];
                let mut bans = base.clone();
                for path in &found {
                    if path.nodes.len() > spur_at + 1 && path.nodes[..=spur_at] == *root_nodes {
                        let (from, to) = (path.nodes[spur_at], path.nodes[spur_at + 1]);
                        ban_between(graph, from, to, &mut bans);
                    }
                }
                bans.nodes.extend(root_nodes[..spur_at].iter().copied());
                let spur = root_nodes[spur_at];
                let Some(spur_path) = self.shortest(graph, spur, &goal, Some(&bans), counters)
                else {
                    continue;
                };
                let root_cost: f64 = root_arcs
                    .iter()
                    .filter_map(|arc| graph.weights.get(*arc as usize))
                    .sum();
                let mut nodes = root_nodes.to_vec();
                nodes.extend_from_slice(&spur_path.nodes[1..]);
                let mut arcs = root_arcs.to_vec();
                arcs.extend_from_slice(&spur_path.arcs);
                let candidate = Path {
                    nodes,
                    arcs,
                    cost: root_cost + spur_path.cost,
                };
                let known = found
                    .iter()
                    .chain(candidates.iter())
                    .any(|path| path.nodes == candidate.nodes);
                if !known {
                    candidates.push(candidate);
                }
            }
            // The cheapest candidate next; ties by node sequence, for determinism.
            let Some(best) = candidates
                .iter()
                .enumerate()
                .min_by(|(_, a), (_, b)| a.cost.total_cmp(&b.cost).then(a.nodes.cmp(&b.nodes)))
                .map(|(index, _)| index)
            else {
                break;
            };
            found.push(candidates.swap_remove(best));
        }
        found
    }
}

/// Bans every edge between the nodes at CSR indexes `from` and `to`.
pub(crate) fn ban_between(graph: &CsrGraph, from: u32, to: u32, bans: &mut Bans) {
    for arc in graph.arcs(from as usize) {
        if graph.targets.get(arc) == Some(&to) {
            if let Some(edge) = graph.edge_ids.get(arc) {
                bans.edges.insert(*edge);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use spade_model::{Edge, EdgeId, NodeId, Relation, TaskMode, TraversalStatus};

    use super::*;

    fn graph(edges: &[(u64, u64, f64)]) -> CsrGraph {
        let edges: Vec<Edge> = edges
            .iter()
            .enumerate()
            .map(|(i, &(a, b, w))| {
                Edge::new(
                    EdgeId(i as u64 + 1),
                    NodeId(a),
                    NodeId(b),
                    Relation::traversable(w),
                )
            })
            .collect();
        CsrGraph::from_edges(1, TaskMode::PathFinding, &edges)
    }

    fn goal(node: u32) -> [Goal; 1] {
        [Goal {
            node,
            finish_cost: 0.0,
        }]
    }

    #[test]
    fn finds_the_cheaper_of_two_ways() {
        // 1-2-3 costs 2, 1-3 costs 5
        let g = graph(&[(1, 2, 1.0), (2, 3, 1.0), (1, 3, 5.0)]);
        let mut search = Search::default();
        let mut counters = Counters::default();
        let path = search.shortest(&g, 0, &goal(2), None, &mut counters);
        let path = path.expect("reachable");
        assert_eq!(path.nodes, [0, 1, 2]);
        assert_eq!(path.cost, 2.0);
        assert!(counters.settled >= 3);
    }

    #[test]
    fn finish_costs_pick_the_goal_cheapest_overall() {
        let g = graph(&[(1, 2, 1.0), (1, 3, 2.0)]);
        let mut search = Search::default();
        let goals = [
            Goal {
                node: 1,
                finish_cost: 5.0,
            },
            Goal {
                node: 2,
                finish_cost: 0.5,
            },
        ];
        let path = search
            .shortest(&g, 0, &goals, None, &mut Counters::default())
            .expect("reachable");
        assert_eq!(path.nodes, [0, 2]);
    }

    #[test]
    fn blocked_arcs_are_never_used() {
        let edges = [
            Edge::new(
                EdgeId(1),
                NodeId(1),
                NodeId(2),
                Relation::Traversable {
                    cost: 1.0,
                    status: TraversalStatus::Blocked,
                },
            ),
            Edge::new(EdgeId(2), NodeId(1), NodeId(3), Relation::traversable(1.0)),
        ];
        let g = CsrGraph::from_edges(1, TaskMode::PathFinding, &edges);
        let mut search = Search::default();
        assert!(
            search
                .shortest(&g, 0, &goal(1), None, &mut Counters::default())
                .is_none()
        );
    }

    #[test]
    fn yen_lists_loopless_paths_cheapest_first() {
        // a square 1-2-4, 1-3-4 and a diagonal 1-4
        let g = graph(&[
            (1, 2, 1.0),
            (2, 4, 1.0),
            (1, 3, 1.5),
            (3, 4, 1.5),
            (1, 4, 4.0),
        ]);
        let mut search = Search::default();
        let paths = search.k_shortest(&g, 0, 3, 5, &Bans::default(), &mut Counters::default());
        let costs: Vec<f64> = paths.iter().map(|path| path.cost).collect();
        assert_eq!(costs, [2.0, 3.0, 4.0]);
    }

    #[test]
    fn state_is_reused_across_graphs_of_different_sizes() {
        let big = graph(&[(1, 2, 1.0), (2, 3, 1.0), (3, 4, 1.0)]);
        let small = graph(&[(1, 2, 7.0)]);
        let mut search = Search::default();
        let mut counters = Counters::default();
        assert!(
            search
                .shortest(&big, 0, &goal(3), None, &mut counters)
                .is_some()
        );
        let path = search.shortest(&small, 0, &goal(1), None, &mut counters);
        assert_eq!(path.map(|path| path.cost), Some(7.0));
    }
}
