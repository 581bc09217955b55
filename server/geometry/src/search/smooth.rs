//! From the lattice path to the detour: the points where it turns, then line-of-sight
//! shortcuts, each verified by the collision check.

use crate::collision::distance;
use crate::key::VoxelKey;

use super::NoDetourReason;
use super::lattice::Lattice;

/// The lattice path in metres, from `lead` (the start, when the lattice does not begin on it)
/// through `nodes` to `to_m`, and the subset of it kept for smoothing: the start, the end and
/// the nodes where the direction turns (a straight run is one sweep).
pub(super) fn lattice_path(
    lattice: &Lattice<'_>,
    lead: Option<[f64; 3]>,
    nodes: &[VoxelKey],
    to_m: [f64; 3],
) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut path: Vec<[f64; 3]> = lead.into_iter().collect();
    path.extend(nodes.iter().map(|n| lattice.point(*n)));
    let mut turns: Vec<[f64; 3]> = lead.into_iter().collect();
    for (index, node) in nodes.iter().enumerate() {
        let turn = match (
            index.checked_sub(1).and_then(|i| nodes.get(i)),
            nodes.get(index + 1),
        ) {
            (Some(before), Some(after)) => direction(*before, *node) != direction(*node, *after),
            (None, Some(_)) | (Some(_), None) | (None, None) => true,
        };
        if turn {
            turns.push(lattice.point(*node));
        }
    }
    // The end itself, exactly: appended, or in place of a goal node within rounding of it.
    if path
        .last()
        .is_some_and(|last| distance(*last, to_m) > 1e-12)
    {
        path.push(to_m);
        turns.push(to_m);
    } else {
        for points in [&mut path, &mut turns] {
            if let Some(last) = points.last_mut() {
                *last = to_m;
            }
        }
    }
    (path, turns)
}

/// Line-of-sight shortcuts over `turns`: from each kept point, as far along as `is_free` (the
/// collision check of one segment) allows. A link between two consecutive turns that fails is
/// [`NoDetourReason::Unverified`]: the path is withheld rather than returned unsafe.
pub(super) fn shortcut(
    turns: &[[f64; 3]],
    mut is_free: impl FnMut([f64; 3], [f64; 3]) -> bool,
) -> Result<Vec<[f64; 3]>, NoDetourReason> {
    let Some(first) = turns.first().copied() else {
        return Err(NoDetourReason::Sealed);
    };
    let mut waypoints = vec![first];
    let mut at = 0_usize;
    while at + 1 < turns.len() {
        let (Some(here), Some(next)) = (turns.get(at).copied(), turns.get(at + 1).copied()) else {
            break;
        };
        if !is_free(here, next) {
            return Err(NoDetourReason::Unverified {
                segment_index: waypoints.len() - 1,
            });
        }
        let mut reach = at + 1;
        while let Some(further) = turns.get(reach + 1).copied() {
            if !is_free(here, further) {
                break;
            }
            reach += 1;
        }
        if let Some(point) = turns.get(reach).copied() {
            waypoints.push(point);
        }
        at = reach;
    }
    Ok(waypoints)
}

fn direction(from: VoxelKey, to: VoxelKey) -> [i32; 3] {
    let (a, b) = (from.to_array(), to.to_array());
    [b[0] - a[0], b[1] - a[1], b[2] - a[2]]
}
