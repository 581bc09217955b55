//! Dijkstra (and A* with landmark potentials) over the overlay's nodes: the boundary poses of
//! every cell, joined by each cell's clique and by the crossing edges between cells.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::Overlay;
use crate::search::Counters;

/// Which weights a search uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Weights {
    /// Passable edges only (what a route may use now).
    Current,
    /// Every usable edge, statuses ignored (landmarks, and why a route was not found).
    Base,
}

/// How a node was reached.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Via {
    /// A source of the search.
    Source,
    /// Through its cell from the boundary node `from` (a clique entry).
    Clique { from: u32 },
    /// Over the crossing arc `arc` of the node graph from `from`.
    Crossing { from: u32, arc: u32 },
}

#[derive(Clone, Copy, Debug)]
struct NodeState {
    dist: f64,
    /// The node's potential, computed once per search when the node is first reached
    /// (infinite: it cannot reach the goal, and is never queued).
    potential: f64,
    via: Via,
    stamp: u32,
}

impl Default for NodeState {
    fn default() -> NodeState {
        NodeState {
            dist: f64::INFINITY,
            potential: 0.0,
            via: Via::Source,
            stamp: 0,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    /// Bits of the key (distance plus potential, finite and `>= 0`): they order as the values.
    key_bits: u64,
    /// The distance the entry was pushed with: older than the node's state when stale.
    dist: f64,
    node: u32,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .key_bits
            .cmp(&self.key_bits)
            .then_with(|| other.node.cmp(&self.node))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The goal side of a query: the boundary nodes of the goal cell and, for each, the distance
/// inside that cell to the nearest goal pose (infinite where none is reachable).
#[derive(Clone, Debug, Default)]
pub(crate) struct GoalSide {
    /// The goal cell.
    pub cell: u32,
    /// Per boundary slot of that cell.
    pub finish: Vec<f64>,
}

/// What one overlay search is asked.
#[derive(Clone, Copy, Debug)]
pub(crate) struct OverlayQuery<'a> {
    /// The weights it uses.
    pub weights: Weights,
    /// Where it starts: overlay nodes and their starting distances.
    pub sources: &'a [(u32, f64)],
    /// Where it ends; `None`: settle everything reachable.
    pub goal: Option<&'a GoalSide>,
    /// The cost of a route found another way (it must beat it); infinite if none.
    pub best_known: f64,
}

/// A lower bound of the distance from a node to the goal side.
pub(crate) trait Potential {
    /// The bound for `node`; infinite when the node cannot reach the goal at all.
    fn at(&self, node: u32) -> f64;
}

/// No bound: plain Dijkstra.
pub(crate) struct Zero;

impl Potential for Zero {
    fn at(&self, _node: u32) -> f64 {
        0.0
    }
}

/// Reusable overlay search state (epoch-stamped, sized to the largest overlay searched).
#[derive(Debug, Default)]
pub(crate) struct OverlaySearch {
    state: Vec<NodeState>,
    epoch: u32,
    heap: BinaryHeap<Entry>,
}

impl OverlaySearch {
    fn begin(&mut self, nodes: usize) {
        if self.state.len() < nodes {
            self.state.resize(nodes, NodeState::default());
        }
        if self.epoch == u32::MAX {
            self.state.iter_mut().for_each(|state| state.stamp = 0);
            self.epoch = 0;
        }
        self.epoch += 1;
        self.heap.clear();
    }

    /// The distance the last search settled or reached `node` at.
    pub(crate) fn distance(&self, node: u32) -> f64 {
        match self.state.get(node as usize) {
            Some(state) if state.stamp == self.epoch => state.dist,
            _ => f64::INFINITY,
        }
    }

    /// How the last search reached `node`.
    pub(crate) fn via(&self, node: u32) -> Option<Via> {
        match self.state.get(node as usize) {
            Some(state) if state.stamp == self.epoch && state.dist.is_finite() => Some(state.via),
            _ => None,
        }
    }

    /// Searches `query` over `overlay`. With a goal, returns the goal-cell node where the
    /// cheapest route to a goal pose leaves the overlay and that route's cost, cheaper than
    /// the query's `best_known` (a route found another way); stops when no cheaper one can
    /// follow. Without a goal, settles everything reachable and returns `None`.
    pub(crate) fn run(
        &mut self,
        overlay: &Overlay,
        query: &OverlayQuery<'_>,
        potential: &impl Potential,
        counters: &mut Counters,
    ) -> Option<(u32, f64)> {
        let OverlayQuery {
            weights,
            sources,
            goal,
            best_known,
        } = *query;
        let graph = &overlay.nodes;
        self.begin(graph.node_count());
        for &(node, start) in sources {
            if !(start >= 0.0 && start.is_finite()) {
                continue;
            }
            self.relax(node, start, Via::Source, potential);
        }
        let mut best: Option<(u32, f64)> = None;
        let mut bound = best_known;
        while let Some(popped) = self.heap.pop() {
            let key = f64::from_bits(popped.key_bits);
            if key >= bound {
                break;
            }
            let node = popped.node;
            let Some(&state) = self.state.get(node as usize) else {
                continue;
            };
            let (Some(cell), Some(slot)) = (graph.cell_of(node), graph.slot_of(node)) else {
                continue;
            };
            let dist = state.dist;
            if popped.dist > dist {
                continue; // stale entry (lazy deletion)
            }
            counters.settled += 1;
            if let Some(goal) = goal
                && goal.cell == cell
                && let Some(finish) = goal.finish.get(slot as usize)
            {
                let total = dist + finish;
                if total < bound {
                    bound = total;
                    best = Some((node, total));
                }
            }
            // Through the cell, to its other boundary nodes.
            let first = graph.first_of(cell);
            if let Some(row) = overlay.clique_row(cell, slot as usize, weights) {
                counters.relaxed += row.len() as u64;
                for (other, &inside) in row.iter().enumerate() {
                    if other == slot as usize || !inside.is_finite() {
                        continue;
                    }
                    let head = first + other as u32;
                    self.relax(head, dist + inside, Via::Clique { from: node }, potential);
                }
            }
            // Over the crossing edges, into other cells.
            let arcs = graph.arcs(node);
            let first_arc = graph.first_arc_of(cell);
            counters.relaxed += arcs.len() as u64;
            let crossings = overlay
                .cell(cell)
                .and_then(|cell| cell.crossings.get(arcs.start.checked_sub(first_arc)?..))
                .unwrap_or(&[]);
            for (arc, crossing) in arcs.zip(crossings) {
                let Some(&head) = graph.heads.get(arc) else {
                    continue;
                };
                let weight = crossing.weight_over(weights);
                if !weight.is_finite() {
                    continue;
                }
                let via = Via::Crossing {
                    from: node,
                    arc: u32::try_from(arc).unwrap_or(u32::MAX),
                };
                self.relax(head, dist + weight, via, potential);
            }
        }
        best
    }

    fn relax(&mut self, head: u32, dist: f64, via: Via, potential: &impl Potential) {
        let epoch = self.epoch;
        let Some(state) = self.state.get_mut(head as usize) else {
            return;
        };
        if state.stamp != epoch {
            *state = NodeState {
                dist: f64::INFINITY,
                potential: potential.at(head),
                via: Via::Source,
                stamp: epoch,
            };
        }
        if state.dist <= dist || !state.potential.is_finite() {
            return;
        }
        state.dist = dist;
        state.via = via;
        self.heap.push(entry(dist + state.potential, dist, head));
    }

    /// The nodes of the last search's path to `node`, its source first, each with how it was
    /// reached.
    pub(crate) fn path_to(&self, node: u32) -> Vec<(u32, Via)> {
        let mut path = Vec::new();
        let mut at = node;
        while let Some(via) = self.via(at) {
            path.push((at, via));
            at = match via {
                Via::Source => break,
                Via::Clique { from } | Via::Crossing { from, .. } => from,
            };
            if path.len() > self.state.len() {
                return Vec::new(); // a cycle in the predecessors would be a kernel bug
            }
        }
        path.reverse();
        path
    }
}

fn entry(key: f64, dist: f64, node: u32) -> Entry {
    debug_assert!(key >= 0.0 && key.is_finite());
    Entry {
        key_bits: key.max(0.0).to_bits(),
        dist,
        node,
    }
}
