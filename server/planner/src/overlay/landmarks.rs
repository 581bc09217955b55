//! Landmarks (ALT: A*, landmarks, triangle inequality) over the overlay: the distance from a
//! few chosen nodes to every node, over every usable edge whatever its status, so that the
//! lower bounds they give stay true when edges are Blocked (a Blocked edge only makes routes
//! longer). Any change that could make a route shorter (a cost lowered, an edge or a pose
//! added) recomputes them.

use rkyv::{Archive, Deserialize, Serialize};

use super::Overlay;
use super::search::{GoalSide, OverlayQuery, OverlaySearch, Potential, Weights, Zero};
use crate::search::Counters;

/// How many landmarks an overlay keeps (fewer when it has fewer nodes).
pub const LANDMARKS: usize = 32;
/// How many of them one query uses: those with the best bound at its start.
const ACTIVE: usize = 4;

/// The landmarks of one overlay: their nodes and the distance from each to every node
/// (infinite where it cannot reach), node by node, so that a node's distances are read
/// together.
#[derive(Archive, Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
pub struct Landmarks {
    /// The landmark nodes.
    pub nodes: Vec<u32>,
    /// `nodes.len()` distances per overlay node: node `v`'s from landmark `l` at
    /// `v * nodes.len() + l`.
    pub distances: Vec<f64>,
}

/// The smallest piece of the map (in overlay nodes) that gets a landmark: smaller pieces (dead
/// ends, islands) get none, so that the landmarks go where queries need goal direction.
const MIN_PIECE_NODES: usize = 32;

impl Landmarks {
    /// Chooses and computes the landmarks of `overlay`. The map's pieces (connected with
    /// statuses ignored) of at least [`MIN_PIECE_NODES`] nodes share the [`LANDMARKS`] by size,
    /// each at least one; inside a piece, the first is the node farthest from its lowest node,
    /// each next the node farthest from those chosen there (ties to the lowest node).
    pub(crate) fn compute(overlay: &Overlay, search: &mut OverlaySearch) -> Landmarks {
        let nodes = overlay.nodes.node_count();
        let mut landmarks = Landmarks::default();
        let mut counters = Counters::default();
        let mut rows: Vec<Vec<f64>> = Vec::new();
        for (first, count) in shares(&pieces(overlay)) {
            let from_first = distances_from(overlay, search, first, &mut counters);
            // Distance from the nearest landmark chosen in this piece.
            let mut nearest = vec![f64::INFINITY; nodes];
            let mut next = farthest(&from_first, &[]);
            let chosen_before = landmarks.nodes.len();
            while landmarks.nodes.len() < chosen_before + count {
                let Some(node) = next else {
                    break;
                };
                let row = distances_from(overlay, search, node, &mut counters);
                for (slot, distance) in nearest.iter_mut().zip(&row) {
                    *slot = slot.min(*distance);
                }
                landmarks.nodes.push(node);
                rows.push(row);
                next = farthest(&nearest, &landmarks.nodes);
            }
        }
        landmarks.distances = (0..nodes)
            .flat_map(|node| {
                rows.iter()
                    .map(move |row| row.get(node).copied().unwrap_or(f64::INFINITY))
            })
            .collect();
        landmarks
    }

    /// Whether the distances fit an overlay of `nodes` nodes.
    pub(crate) fn fits(&self, nodes: usize) -> bool {
        self.distances.len() == nodes * self.nodes.len()
    }

    /// The distance from landmark `column` to `node`.
    fn at(&self, node: u32, column: usize) -> f64 {
        self.distances
            .get(node as usize * self.nodes.len() + column)
            .copied()
            .unwrap_or(f64::INFINITY)
    }

    /// The potential of one query: the [`ACTIVE`] landmarks with the best bound at `sources`
    /// towards `goal`.
    pub(crate) fn potential(
        &self,
        overlay: &Overlay,
        sources: &[(u32, f64)],
        goal: &GoalSide,
    ) -> LandmarkPotential<'_> {
        let first = overlay.nodes.first_of(goal.cell);
        let mut all: Vec<ActiveLandmark> = (0..self.nodes.len())
            .map(|column| {
                // D: the landmark's distance to the goal side; M: the most a goal-cell node's
                // distance from the landmark exceeds its finish (see `ActiveLandmark::bound`).
                let mut to_goal = f64::INFINITY;
                let mut past_goal = f64::NEG_INFINITY;
                let mut goal_all_reached = true;
                for (slot, &finish) in goal.finish.iter().enumerate() {
                    let at = u32::try_from(slot)
                        .ok()
                        .and_then(|slot| first.checked_add(slot))
                        .map_or(f64::INFINITY, |node| self.at(node, column));
                    if !finish.is_finite() {
                        continue;
                    }
                    if at.is_finite() {
                        to_goal = to_goal.min(at + finish);
                        past_goal = past_goal.max(at - finish);
                    } else {
                        goal_all_reached = false;
                    }
                }
                ActiveLandmark {
                    column,
                    to_goal,
                    past_goal,
                    goal_all_reached,
                }
            })
            .collect();
        let score = |landmark: &ActiveLandmark| {
            sources
                .iter()
                .map(|(node, start)| start + landmark.bound(self.at(*node, landmark.column)))
                .fold(f64::INFINITY, f64::min)
        };
        let mut scored: Vec<(f64, usize)> = all
            .iter()
            .enumerate()
            .map(|(index, landmark)| (score(landmark), index))
            .collect();
        scored.sort_by(|(a, ia), (b, ib)| b.total_cmp(a).then(ia.cmp(ib)));
        let keep: Vec<usize> = scored
            .into_iter()
            .take(ACTIVE)
            .map(|(_, index)| index)
            .collect();
        let mut active = Vec::with_capacity(keep.len());
        for (index, landmark) in all.drain(..).enumerate() {
            if keep.contains(&index) {
                active.push(landmark);
            }
        }
        LandmarkPotential {
            landmarks: self,
            active,
        }
    }
}

fn distances_from(
    overlay: &Overlay,
    search: &mut OverlaySearch,
    node: u32,
    counters: &mut Counters,
) -> Vec<f64> {
    let sources = [(node, 0.0)];
    let query = OverlayQuery {
        weights: Weights::Base,
        sources: &sources,
        goal: None,
        best_known: f64::INFINITY,
    };
    search.run(overlay, &query, &Zero, counters);
    (0..overlay.nodes.node_count())
        .map(|other| search.distance(u32::try_from(other).unwrap_or(u32::MAX)))
        .collect()
}

/// The node of largest finite distance, not among `taken`; ties to the lowest node. `None`
/// when no such node is left.
fn farthest(distances: &[f64], taken: &[u32]) -> Option<u32> {
    let mut best: Option<(f64, u32)> = None;
    for (node, &distance) in distances.iter().enumerate() {
        let Ok(node) = u32::try_from(node) else {
            break;
        };
        if !distance.is_finite() || taken.contains(&node) {
            continue;
        }
        if best.is_none_or(|(known, _)| distance > known) {
            best = Some((distance, node));
        }
    }
    best.map(|(_, node)| node)
}

/// The pieces of the overlay (joined by any arc of finite base weight): each piece's lowest
/// node and its size, largest first (ties by lowest node).
fn pieces(overlay: &Overlay) -> Vec<(u32, usize)> {
    let graph = &overlay.nodes;
    let nodes = graph.node_count();
    let mut parent: Vec<u32> = (0..nodes)
        .map(|node| u32::try_from(node).unwrap_or(0))
        .collect();
    fn root(parent: &mut [u32], node: u32) -> u32 {
        let mut at = node;
        while let Some(&up) = parent.get(at as usize) {
            if up == at {
                break;
            }
            // Path halving.
            let grand = parent.get(up as usize).copied().unwrap_or(up);
            if let Some(slot) = parent.get_mut(at as usize) {
                *slot = grand;
            }
            at = grand;
        }
        at
    }
    let join = |parent: &mut Vec<u32>, a: u32, b: u32| {
        let (ra, rb) = (root(parent, a), root(parent, b));
        if ra != rb
            && let Some(slot) = parent.get_mut(ra.max(rb) as usize)
        {
            *slot = ra.min(rb);
        }
    };
    for node in 0..nodes {
        let Ok(node) = u32::try_from(node) else { break };
        let Some(cell) = graph.cell_of(node) else {
            continue;
        };
        for arc in graph.arcs(node) {
            if let (Some(&head), Some(crossing)) =
                (graph.heads.get(arc), overlay.crossing(cell, arc))
                && head != super::NO_NODE
                && crossing.weight_over(Weights::Base).is_finite()
            {
                join(&mut parent, node, head);
            }
        }
        if let Some(slot) = graph.slot_of(node)
            && let Some(row) = overlay.clique_row(cell, slot as usize, Weights::Base)
        {
            let first = graph.first_of(cell);
            for (other, weight) in row.iter().enumerate() {
                if weight.is_finite() {
                    join(&mut parent, node, first + other as u32);
                }
            }
        }
    }
    let mut sizes: std::collections::BTreeMap<u32, usize> = std::collections::BTreeMap::new();
    for node in 0..nodes {
        let Ok(node) = u32::try_from(node) else { break };
        *sizes.entry(root(&mut parent, node)).or_default() += 1;
    }
    // A root is its piece's lowest node (joins keep the lower root).
    let mut pieces: Vec<(u32, usize)> = sizes.into_iter().collect();
    pieces.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    pieces
}

/// How many landmarks each piece gets: those of at least [`MIN_PIECE_NODES`] nodes share
/// [`LANDMARKS`] by size, each at least one, the largest first (at most one per node).
fn shares(pieces: &[(u32, usize)]) -> Vec<(u32, usize)> {
    let big: Vec<(u32, usize)> = pieces
        .iter()
        .copied()
        .filter(|(_, size)| *size >= MIN_PIECE_NODES)
        .take(LANDMARKS)
        .collect();
    let big = if big.is_empty() {
        pieces.iter().copied().take(1).collect()
    } else {
        big
    };
    let total: usize = big.iter().map(|(_, size)| size).sum();
    let mut shares: Vec<(u32, usize)> = big
        .iter()
        .map(|&(first, size)| {
            let share = (LANDMARKS * size / total.max(1)).max(1).min(size);
            (first, share)
        })
        .collect();
    let mut given: usize = shares.iter().map(|(_, share)| share).sum();
    // The rest to the largest pieces, round by round.
    let mut round = 0;
    while given < LANDMARKS && round < LANDMARKS {
        for (index, (_, share)) in shares.iter_mut().enumerate() {
            if given < LANDMARKS && *share < big.get(index).map_or(0, |(_, size)| *size) {
                *share += 1;
                given += 1;
            }
        }
        round += 1;
    }
    while given > LANDMARKS {
        match shares.iter_mut().rev().find(|(_, share)| *share > 1) {
            Some((_, share)) => {
                *share -= 1;
                given -= 1;
            }
            None => break,
        }
    }
    shares
}

/// One landmark as a query uses it.
pub(crate) struct ActiveLandmark {
    /// Its column in [`Landmarks::distances`].
    column: usize,
    /// `D`: the least (distance from the landmark to a goal-cell node plus that node's finish).
    to_goal: f64,
    /// `M`: the most (distance from the landmark to a goal-cell node minus its finish).
    past_goal: f64,
    /// Whether the landmark reaches every goal-cell node that has a finish: then a node it
    /// does not reach cannot reach the goal side either.
    goal_all_reached: bool,
}

impl ActiveLandmark {
    /// A lower bound of the distance to the goal side from a node the landmark is `at` from,
    /// by the triangle inequality on an undirected graph: `D - d(L, v)` and `d(L, v) - M` over
    /// the goal-cell nodes in the landmark's piece of the map (both consistent: they change by
    /// at most an edge's base weight along it). Infinite when the node cannot reach the goal
    /// side: it is in the landmark's piece and no goal-cell node is, or it is not and every
    /// goal-cell node is.
    fn bound(&self, at: f64) -> f64 {
        match (at.is_finite(), self.to_goal.is_finite()) {
            (true, true) => (self.to_goal - at).max(at - self.past_goal).max(0.0),
            (true, false) => f64::INFINITY,
            (false, true) if self.goal_all_reached => f64::INFINITY,
            (false, true) | (false, false) => 0.0,
        }
    }
}

/// The potential of one query (the best [`ACTIVE`] landmarks' bounds).
pub(crate) struct LandmarkPotential<'a> {
    landmarks: &'a Landmarks,
    active: Vec<ActiveLandmark>,
}

impl Potential for LandmarkPotential<'_> {
    fn at(&self, node: u32) -> f64 {
        let count = self.landmarks.nodes.len();
        let row = self
            .landmarks
            .distances
            .get(node as usize * count..(node as usize + 1) * count)
            .unwrap_or(&[]);
        self.active
            .iter()
            .map(|landmark| {
                landmark.bound(row.get(landmark.column).copied().unwrap_or(f64::INFINITY))
            })
            .fold(0.0, f64::max)
    }
}
