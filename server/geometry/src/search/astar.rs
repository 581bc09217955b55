//! A* over the lattice, from the anchor to any goal node, within the expansion budget.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::collision::distance;
use crate::key::VoxelKey;

use super::cells::{Clearance, NO_STEP, Open};
use super::lattice::Lattice;
use super::{NoDetourReason, SearchOptions, SearchStats};

impl PartialEq for Open {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Open {}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Open {
    /// The heap pops the lowest `f`, then the deepest `g`, then the lowest node (packed keys
    /// order as nodes do): deterministic. Both costs are sums of lengths, never
    /// negative, and such floats order as their bits do: integer comparisons, for the heap's
    /// hottest loop.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .f
            .to_bits()
            .cmp(&self.f.to_bits())
            .then(self.g.to_bits().cmp(&other.g.to_bits()))
            .then(other.key.cmp(&self.key))
    }
}

/// A* from node 0 to any node marked a goal; the path's nodes, start first, or why there is
/// none. Euclidean heuristic to `to_m`; at most `options.max_expansions` expansions.
pub(super) fn a_star(
    lattice: &mut Lattice<'_>,
    to_m: [f64; 3],
    options: &SearchOptions,
    stats: &mut SearchStats,
) -> Result<Vec<VoxelKey>, NoDetourReason> {
    let setup = std::sync::Arc::clone(&lattice.setup);
    let steps = &setup.steps;
    let key_steps: Vec<i64> = steps.iter().map(|s| lattice.key_step(s.offset)).collect();
    // Sized for the budget's worth of expansions (about two new nodes each), so that a search
    // that runs its budget out never rehashes or regrows.
    let expected = usize::try_from(options.max_expansions.saturating_mul(2))
        .unwrap_or(usize::MAX)
        .min(1 << 16);
    lattice.cells.reserve_sparse(expected);
    let mut buffer = std::mem::take(&mut lattice.cells.open);
    buffer.reserve(expected);
    let mut open = BinaryHeap::from(buffer);
    let start = VoxelKey::new(0, 0, 0);
    lattice.cell(start, stats).g = 0.0;
    open.push(Open {
        f: distance(lattice.point(start), to_m),
        g: 0.0,
        key: lattice.key(start),
    });
    let outcome = expand(lattice, &mut open, steps, &key_steps, to_m, options, stats);
    let mut buffer = open.into_vec();
    buffer.clear();
    lattice.cells.open = buffer;
    outcome
}

/// The A* loop: pops until a goal is closed, the budget is spent or the open list is empty.
fn expand(
    lattice: &mut Lattice<'_>,
    open: &mut BinaryHeap<Open>,
    steps: &[super::setup::Step],
    key_steps: &[i64],
    to_m: [f64; 3],
    options: &SearchOptions,
    stats: &mut SearchStats,
) -> Result<Vec<VoxelKey>, NoDetourReason> {
    while let Some(Open { g, key, .. }) = open.pop() {
        let node = lattice.node_of(key);
        let cell = lattice.cell(node, stats);
        if cell.closed || g > cell.g {
            continue;
        }
        cell.closed = true;
        let from = cell.clearance;
        if cell.goal {
            return Ok(path_to(lattice, node, steps));
        }
        if stats.expansions >= options.max_expansions {
            return Err(NoDetourReason::BudgetExhausted {
                max_expansions: options.max_expansions,
            });
        }
        stats.expansions += 1;
        let interior = lattice.is_interior(node);
        for (step_index, (step, key_step)) in steps.iter().zip(key_steps).enumerate() {
            let next = node.offset(step.offset);
            if !interior && !lattice.in_bounds(next) {
                continue;
            }
            let tentative = g + step.length_m;
            let cell = lattice.cell(next, stats);
            if cell.closed || cell.g <= tentative || cell.clearance == Clearance::Blocked {
                continue;
            }
            if !lattice.step_is_free(node, from, step) {
                continue;
            }
            let cell = lattice.cell(next, stats);
            cell.g = tentative;
            // At most 26 steps: the index fits.
            cell.parent_step = step_index as u8;
            open.push(Open {
                f: tentative + distance(lattice.point(next), to_m),
                g: tentative,
                key: key.wrapping_add_signed(*key_step),
            });
        }
    }
    Err(NoDetourReason::Sealed)
}

/// The nodes from the start to `goal`, following each node's step back.
fn path_to(lattice: &Lattice<'_>, goal: VoxelKey, steps: &[super::setup::Step]) -> Vec<VoxelKey> {
    let mut path = vec![goal];
    let mut at = goal;
    while let Some(step) = lattice
        .cells
        .get(lattice.index(at))
        .filter(|cell| cell.parent_step != NO_STEP)
        .and_then(|cell| steps.get(usize::from(cell.parent_step)))
    {
        let back = step.offset.map(|o| -o);
        at = at.offset(back);
        path.push(at);
    }
    path.reverse();
    path
}
