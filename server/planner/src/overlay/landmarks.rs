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
pub const LANDMARKS: usize = 16;
/// How many of them one query uses: those with the best bound at its start.
const ACTIVE: usize = 4;

/// The landmarks of one overlay: per landmark, its node and the distance from it to every node
/// (infinite where it cannot reach).
#[derive(Archive, Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
pub struct Landmarks {
    /// The landmark nodes.
    pub nodes: Vec<u32>,
    /// `nodes.len()` rows of one distance per overlay node.
    pub distances: Vec<Vec<f64>>,
}

impl Landmarks {
    /// Chooses and computes the landmarks of `overlay`: the first is the node farthest from
    /// node 0, each next one the node farthest from those chosen (a node none of them reaches
    /// first: so every piece of a map in pieces gets one), ties to the lowest node.
    pub(crate) fn compute(overlay: &Overlay, search: &mut OverlaySearch) -> Landmarks {
        let nodes = overlay.nodes.node_count();
        let count = LANDMARKS.min(nodes);
        let mut landmarks = Landmarks::default();
        if count == 0 {
            return landmarks;
        }
        let mut counters = Counters::default();
        // Distance from the nearest landmark chosen so far; infinite: reached by none.
        let mut nearest = vec![f64::INFINITY; nodes];
        let from_zero = distances_from(overlay, search, 0, &mut counters);
        let mut next = farthest(&from_zero, None);
        while landmarks.nodes.len() < count {
            let Some(node) = next else {
                break;
            };
            let row = distances_from(overlay, search, node, &mut counters);
            for (slot, distance) in nearest.iter_mut().zip(&row) {
                *slot = slot.min(*distance);
            }
            landmarks.nodes.push(node);
            landmarks.distances.push(row);
            next = farthest(&nearest, Some(&landmarks.nodes));
        }
        landmarks
    }

    /// The potential of one query: the [`ACTIVE`] landmarks with the best bound at `sources`
    /// towards `goal`.
    pub(crate) fn potential<'a>(
        &'a self,
        overlay: &Overlay,
        sources: &[(u32, f64)],
        goal: &GoalSide,
    ) -> LandmarkPotential<'a> {
        let first = overlay.nodes.first_of(goal.cell);
        let mut all: Vec<ActiveLandmark<'a>> = self
            .distances
            .iter()
            .map(|row| {
                // D: the landmark's distance to the goal side; M: the most a goal-cell node's
                // distance from the landmark exceeds its finish (see `ActiveLandmark::bound`).
                let mut to_goal = f64::INFINITY;
                let mut past_goal = f64::NEG_INFINITY;
                let mut goal_all_reached = true;
                for (slot, &finish) in goal.finish.iter().enumerate() {
                    let at = row
                        .get(first as usize + slot)
                        .copied()
                        .unwrap_or(f64::INFINITY);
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
                    row,
                    to_goal,
                    past_goal,
                    goal_all_reached,
                }
            })
            .collect();
        let score = |landmark: &ActiveLandmark<'_>| {
            sources
                .iter()
                .map(|(node, start)| start + landmark.bound(*node))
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
        LandmarkPotential { active }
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

/// The node of largest distance (an infinite one first), not among `taken`; ties to the
/// lowest node. `None` when every node is taken.
fn farthest(distances: &[f64], taken: Option<&[u32]>) -> Option<u32> {
    let mut best: Option<(f64, u32)> = None;
    for (node, &distance) in distances.iter().enumerate() {
        let Ok(node) = u32::try_from(node) else {
            break;
        };
        if taken.is_some_and(|taken| taken.contains(&node)) {
            continue;
        }
        if best.is_none_or(|(known, _)| distance > known) {
            best = Some((distance, node));
        }
    }
    best.map(|(_, node)| node)
}

/// One landmark as a query uses it.
pub(crate) struct ActiveLandmark<'a> {
    row: &'a [f64],
    /// `D`: the least (distance from the landmark to a goal-cell node plus that node's finish).
    to_goal: f64,
    /// `M`: the most (distance from the landmark to a goal-cell node minus its finish).
    past_goal: f64,
    /// Whether the landmark reaches every goal-cell node that has a finish: then a node it
    /// does not reach cannot reach the goal side either.
    goal_all_reached: bool,
}

impl ActiveLandmark<'_> {
    /// A lower bound of the distance from `node` to the goal side, by the triangle inequality
    /// on an undirected graph: `D - d(L, v)` and `d(L, v) - M` over the goal-cell nodes in the
    /// landmark's piece of the map (both consistent: they change by at most an edge's base
    /// weight along it). Infinite when the node cannot reach the goal side: it is in the
    /// landmark's piece and no goal-cell node is, or it is not and every goal-cell node is.
    fn bound(&self, node: u32) -> f64 {
        let at = self
            .row
            .get(node as usize)
            .copied()
            .unwrap_or(f64::INFINITY);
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
    active: Vec<ActiveLandmark<'a>>,
}

impl Potential for LandmarkPotential<'_> {
    fn at(&self, node: u32) -> f64 {
        self.active
            .iter()
            .map(|landmark| landmark.bound(node))
            .fold(0.0, f64::max)
    }
}
