//! The shortest-path kernel: point-to-set Dijkstra over a [`CsrGraph`], and Yen's k loopless
//! shortest paths on top of it.
//!
//! One [`Search`] is reused across queries: its arrays grow to the largest graph searched and are
//! never cleared; an epoch stamp says which entries belong to the current query (MEASURED.md: a
//! tight kernel with lazy deletion, reused state and early exit).

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet};

use spade_model::{CsrGraph, STATUS_TRAVERSABLE, STATUS_UNKNOWN};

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
    /// The bits of the (finite, non-negative) cost: for such floats the bits order as the
    /// values do, so the heap compares integers.
    cost_bits: u64,
    node: u32,
}

impl Entry {
    fn new(cost: f64, node: u32) -> Entry {
        debug_assert!(cost >= 0.0 && cost.is_finite());
        Entry {
            cost_bits: cost.to_bits(),
            node,
        }
    }

    fn cost(self) -> f64 {
        f64::from_bits(self.cost_bits)
    }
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
            .cost_bits
            .cmp(&self.cost_bits)
            .then_with(|| other.node.cmp(&self.node))
    }
}

const NONE: u32 = u32::MAX;

/// Whether an arc of this status and weight may be searched over: passable (traversable, not
/// Blocked) with a usable weight. A negative or non-finite weight would break Dijkstra, so
/// such arcs are skipped.
fn usable(status: u8, weight: f64) -> bool {
    matches!(status, STATUS_TRAVERSABLE | STATUS_UNKNOWN) && weight >= 0.0 && weight.is_finite()
}

/// Every arc's weight if the arc is [`usable`], else `f64::INFINITY`: what
/// [`Search::shortest_passable`] reads instead of the status and weight arrays.
pub(crate) fn passable_weights(graph: &CsrGraph) -> Vec<f64> {
    (0..graph.arc_count())
        .map(|arc| passable_weight(graph, arc))
        .collect()
}

/// One arc's entry of [`passable_weights`].
pub(crate) fn passable_weight(graph: &CsrGraph, arc: usize) -> f64 {
    match graph.weights.get(arc) {
        Some(&weight) if arc_usable(graph, arc) => weight,
        _ => f64::INFINITY,
    }
}

/// Whether an arc may be searched over ([`usable`] of its status and weight).
pub(crate) fn arc_usable(graph: &CsrGraph, arc: usize) -> bool {
    match (graph.status.get(arc), graph.weights.get(arc)) {
        (Some(&status), Some(&weight)) => usable(status, weight),
        _ => false,
    }
}

/// One node's search state, 16 bytes kept together so that a relaxation touches one cache
/// line of a small array. The predecessor node is not stored: it is the tail of `prev_arc`,
/// found from the CSR offsets when a path is read back.
#[derive(Clone, Copy, Debug)]
struct NodeState {
    dist: f64,
    prev_arc: u32,
    /// The epoch `dist` and `prev_arc` belong to.
    stamp: u32,
}

impl Default for NodeState {
    fn default() -> NodeState {
        NodeState {
            dist: f64::INFINITY,
            prev_arc: NONE,
            stamp: 0,
        }
    }
}

/// Reusable Dijkstra state.
#[derive(Debug, Default)]
pub(crate) struct Search {
    state: Vec<NodeState>,
    /// The epoch a node is a goal of, and its finish cost: read only when a node is settled.
    goal_stamp: Vec<u32>,
    finish: Vec<f64>,
    epoch: u32,
    heap: BinaryHeap<Entry>,
}

impl Search {
    fn begin(&mut self, nodes: usize) {
        if self.state.len() < nodes {
            self.state.resize(nodes, NodeState::default());
            self.goal_stamp.resize(nodes, 0);
            self.finish.resize(nodes, 0.0);
        }
        if self.epoch == u32::MAX {
            self.state.iter_mut().for_each(|state| state.stamp = 0);
            self.goal_stamp.iter_mut().for_each(|stamp| *stamp = 0);
            self.epoch = 0;
        }
        self.epoch += 1;
        self.heap.clear();
    }

    /// The distance the last search found to `node` (infinite if it did not reach it).
    pub(crate) fn distance(&self, node: usize) -> f64 {
        match self.state.get(node) {
            Some(state) if state.stamp == self.epoch => state.dist,
            _ => f64::INFINITY,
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
        if goals.is_empty() {
            return None;
        }
        let goal = self.run(graph, None, &[(source, 0.0)], goals, bans, counters)?;
        self.path_to(graph, goal)
    }

    /// [`Search::shortest`] with each arc's weight read from `passable` ([`passable_weights`]
    /// of `graph`, kept up to date by its owner): one array per arc instead of status and
    /// weight, the cheaper relaxation for a graph searched many times (the flat baselines).
    /// Same paths and costs as [`Search::shortest`]; a `passable` of the wrong length finds
    /// nothing.
    pub(crate) fn shortest_passable(
        &mut self,
        graph: &CsrGraph,
        passable: &[f64],
        source: u32,
        goals: &[Goal],
        bans: Option<&Bans>,
        counters: &mut Counters,
    ) -> Option<Path> {
        if passable.len() != graph.arc_count() || goals.is_empty() {
            return None;
        }
        let goal = self.run(
            graph,
            Some(passable),
            &[(source, 0.0)],
            goals,
            bans,
            counters,
        )?;
        self.path_to(graph, goal)
    }

    /// Settles every node reachable from `sources` (each a node and the distance it starts
    /// at) over the arcs whose `passable` weight is finite, not using anything in `bans`; then
    /// [`Search::distance`] and [`Search::path_to`] read the result until the next search.
    /// Returns false (and settles nothing) for a `passable` of the wrong length.
    pub(crate) fn settle(
        &mut self,
        graph: &CsrGraph,
        passable: &[f64],
        sources: &[(u32, f64)],
        bans: Option<&Bans>,
        counters: &mut Counters,
    ) -> bool {
        if passable.len() != graph.arc_count() {
            self.begin(graph.node_count());
            return false;
        }
        self.run(graph, Some(passable), sources, &[], bans, counters);
        true
    }

    /// The search itself: from `sources`, to the cheapest of `goals` (its node), or over
    /// everything reachable when there are no goals (then `None`).
    fn run(
        &mut self,
        graph: &CsrGraph,
        passable: Option<&[f64]>,
        sources: &[(u32, f64)],
        goals: &[Goal],
        bans: Option<&Bans>,
        counters: &mut Counters,
    ) -> Option<u32> {
        let nodes = graph.node_count();
        self.begin(nodes);
        let epoch = self.epoch;
        for goal in goals {
            let slot = goal.node as usize;
            let (Some(stamp), Some(finish)) =
                (self.goal_stamp.get_mut(slot), self.finish.get_mut(slot))
            else {
                continue;
            };
            if slot >= nodes || !(goal.finish_cost >= 0.0 && goal.finish_cost.is_finite()) {
                continue;
            }
            if *stamp != epoch || goal.finish_cost < *finish {
                *finish = goal.finish_cost;
            }
            *stamp = epoch;
        }
        let bans = bans.filter(|bans| !bans.is_empty());
        for &(source, start) in sources {
            if (source as usize) >= nodes
                || !(start >= 0.0 && start.is_finite())
                || bans.is_some_and(|bans| bans.nodes.contains(&source))
            {
                continue;
            }
            let Some(state) = self.state.get_mut(source as usize) else {
                continue;
            };
            if state.stamp == epoch && state.dist <= start {
                continue;
            }
            state.dist = start;
            state.prev_arc = NONE;
            state.stamp = epoch;
            self.heap.push(Entry::new(start, source));
        }
        let mut best: Option<(u32, f64)> = None;
        while let Some(entry) = self.heap.pop() {
            let (cost, node) = (entry.cost(), entry.node);
            if best.is_some_and(|(_, total)| cost >= total) {
                break;
            }
            let slot = node as usize;
            let Some(state) = self.state.get(slot) else {
                continue;
            };
            if cost > state.dist {
                continue; // stale entry (lazy deletion)
            }
            counters.settled += 1;
            if self.goal_stamp.get(slot) == Some(&epoch) {
                let total = cost + self.finish.get(slot).copied().unwrap_or(0.0);
                if best.is_none_or(|(_, known)| total < known) {
                    best = Some((node, total));
                }
            }
            self.relax_from(graph, passable, slot, cost, bans, counters);
        }
        best.map(|(goal, _)| goal)
    }

    /// Relaxes the arcs of the settled node at `slot`, reached at `cost`.
    fn relax_from(
        &mut self,
        graph: &CsrGraph,
        passable: Option<&[f64]>,
        slot: usize,
        cost: f64,
        bans: Option<&Bans>,
        counters: &mut Counters,
    ) {
        let epoch = self.epoch;
        let arcs = graph.arcs(slot);
        let first_arc = arcs.start;
        let Some(heads) = graph.targets.get(arcs.clone()) else {
            return;
        };
        counters.relaxed += heads.len() as u64;
        let mut relax = |offset: usize, head: u32, weight: f64| {
            let arc = first_arc + offset;
            if let Some(bans) = bans {
                let edge = graph.edge_ids.get(arc).copied().unwrap_or_default();
                if bans.edges.contains(&edge) || bans.nodes.contains(&head) {
                    return;
                }
            }
            let Some(head_state) = self.state.get_mut(head as usize) else {
                return;
            };
            let next = cost + weight;
            let known = if head_state.stamp == epoch {
                head_state.dist
            } else {
                f64::INFINITY
            };
            if next < known {
                head_state.dist = next;
                head_state.prev_arc = u32::try_from(arc).unwrap_or(NONE);
                head_state.stamp = epoch;
                self.heap.push(Entry::new(next, head));
            }
        };
        match passable {
            Some(passable) => {
                let Some(weights) = passable.get(arcs) else {
                    return;
                };
                for (offset, (&head, &weight)) in heads.iter().zip(weights).enumerate() {
                    // An unusable arc's entry is infinite: skipped without its status.
                    if weight.is_finite() {
                        relax(offset, head, weight);
                    }
                }
            }
            None => {
                let (Some(weights), Some(statuses)) =
                    (graph.weights.get(arcs.clone()), graph.status.get(arcs))
                else {
                    return;
                };
                for (offset, ((&head, &weight), &status)) in
                    heads.iter().zip(weights).zip(statuses).enumerate()
                {
                    if usable(status, weight) {
                        relax(offset, head, weight);
                    }
                }
            }
        }
    }

    /// The path the last search found to `node`, walking the predecessors back to the source.
    pub(crate) fn path_to(&self, graph: &CsrGraph, node: u32) -> Option<Path> {
        let slot = node as usize;
        let cost = self.distance(slot);
        if !cost.is_finite() {
            return None;
        }
        let mut nodes = vec![node];
        let mut arcs = Vec::new();
        let mut current = self.state.get(slot)?;
        while current.prev_arc != NONE {
            let arc = current.prev_arc;
            // The tail of an arc: the last node whose arcs start at or before it.
            let tail = graph
                .offsets
                .partition_point(|&start| start <= arc)
                .checked_sub(1)?;
            arcs.push(arc);
            nodes.push(u32::try_from(tail).ok()?);
            current = self.state.get(tail)?;
            if nodes.len() > self.state.len() + 1 {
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
        if graph.targets.get(arc) == Some(&to)
            && let Some(edge) = graph.edge_ids.get(arc)
        {
            bans.edges.insert(*edge);
        }
    }
}

#[cfg(test)]
mod tests;
