//! What a search needs of the robot before it reads the map: the stencil of voxel offsets the
//! robot standing on a node comes near, and the lattice steps with the voxels each sweeps.

use std::sync::{Arc, Mutex, PoisonError};

use crate::collision::norm;
use crate::error::{GeometryError, Result};
use crate::key::{KeySet, VoxelKey};
use crate::robot::{ParryShape, Robot};
use crate::sweep::{self, Contact};

use super::Connectivity;

/// How far a lattice node's clearance test reaches beyond the collision check's, metres: the
/// search's notion of free is stricter than the check's by this much, so every path it finds
/// passes the check despite rounding.
const STENCIL_SLACK_M: f64 = 1e-3;
/// The most voxels the robot's stencil (the voxels its shape can touch from one node) may
/// hold: a robot of metres at a resolution of millimetres is refused rather than searched.
pub const MAX_STENCIL_VOXELS: u64 = 200_000;
/// How many search setups (stencil and steps, per robot, resolution, connectivity and anchor
/// offset) the process keeps. A robot that keeps to a few heights needs a few.
const SETUP_CACHE_ENTRIES: usize = 16;

/// One lattice step: its offset, length and the voxels its sweep touches beyond its two nodes'.
pub(super) struct Step {
    pub(super) offset: [i32; 3],
    pub(super) length_m: f64,
    pub(super) extra: Vec<[i32; 3]>,
}

/// What a search needs of the robot before it reads the map: the stencil of voxel offsets the
/// robot standing on a node comes near, and the lattice steps. A pure function of the robot,
/// the resolution, the connectivity, the anchor's offset within its voxel and the axes along
/// which the lattice is one node thick (no step moves along those).
pub(super) struct Setup {
    pub(super) stencil: Vec<[i32; 3]>,
    pub(super) steps: Vec<Step>,
    /// The smallest box of voxel offsets holding the stencil and every step's extra voxels,
    /// `(lowest, highest)` per axis: a node with no occupied voxel in it is free, and so is
    /// every step out of it.
    pub(super) reach: ([i32; 3], [i32; 3]),
}

impl Setup {
    fn new(stencil: Vec<[i32; 3]>, steps: Vec<Step>) -> Setup {
        let mut lo = [0_i32; 3];
        let mut hi = [0_i32; 3];
        for offset in stencil
            .iter()
            .chain(steps.iter().flat_map(|step| step.extra.iter()))
        {
            for axis in 0..3 {
                lo[axis] = lo[axis].min(offset[axis]);
                hi[axis] = hi[axis].max(offset[axis]);
            }
        }
        Setup {
            stencil,
            steps,
            reach: (lo, hi),
        }
    }
}

/// Whether the robot moving by `motion_m` comes within `margin_m` of the voxel at `voxel_m`:
/// in closed form where it decides ([`sweep::contact`]), else with parry. A setup tests a few
/// hundred voxels per step, so this is most of what a robot's first search costs.
fn touches(
    robot: &Robot,
    shape: &ParryShape,
    motion_m: [f64; 3],
    voxel_m: [f64; 3],
    half_voxel_m: f64,
    margin_m: f64,
) -> bool {
    match sweep::contact(robot, motion_m, voxel_m, half_voxel_m, margin_m) {
        Contact::Hit => true,
        Contact::Miss => false,
        Contact::Unsure => shape
            .sweep(motion_m, voxel_m, half_voxel_m, margin_m)
            .is_some(),
    }
}

/// Refuses a robot too large for the resolution (a stencil over [`MAX_STENCIL_VOXELS`]) before
/// any work.
pub(super) fn refuse_too_large(robot: &Robot, r: f64) -> Result<()> {
    let reach = robot.reach_m().map(|m| m + STENCIL_SLACK_M + r);
    offsets_overlapping(reach.map(|m| -m), reach, r, false).map(|_| ())
}

/// What a [`Setup`] is computed from. Floats compare by their bits: a different rounding of
/// the same offset only costs a second entry.
#[derive(PartialEq)]
struct SetupKey {
    robot: Robot,
    resolution_bits: u64,
    connectivity: Connectivity,
    within_bits: [u64; 3],
    flat: [bool; 3],
}

/// The setups computed so far, least recently used first; at most [`SETUP_CACHE_ENTRIES`].
/// Process-wide rather than per map: a navigation session builds a map per goal, and a setup
/// does not depend on the map's voxels.
static SETUPS: Mutex<Vec<(SetupKey, Arc<Setup>)>> = Mutex::new(Vec::new());

/// The setup for `robot` at resolution `r` with the anchor at `within` (relative to its
/// voxel's centre), for a lattice one node thick along the `flat` axes: from the cache, or
/// computed (outside the lock) and cached.
pub(super) fn setup(
    robot: &Robot,
    shape: &ParryShape,
    r: f64,
    within: [f64; 3],
    connectivity: Connectivity,
    flat: [bool; 3],
) -> Result<Arc<Setup>> {
    let key = SetupKey {
        robot: *robot,
        resolution_bits: r.to_bits(),
        connectivity,
        within_bits: within.map(f64::to_bits),
        flat,
    };
    {
        // A poisoned lock only means another search panicked: the entries are still whole.
        let mut cache = SETUPS.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(index) = cache.iter().position(|(k, _)| *k == key) {
            let entry = cache.remove(index);
            let found = Arc::clone(&entry.1);
            cache.push(entry);
            return Ok(found);
        }
    }
    let stencil = stencil(robot, shape, r, within)?;
    let steps = steps(robot, shape, r, within, &stencil, connectivity, flat)?;
    let computed = Arc::new(Setup::new(stencil, steps));
    let mut cache = SETUPS.lock().unwrap_or_else(PoisonError::into_inner);
    if !cache.iter().any(|(k, _)| *k == key) {
        if cache.len() >= SETUP_CACHE_ENTRIES {
            cache.remove(0);
        }
        cache.push((key, Arc::clone(&computed)));
    }
    Ok(computed)
}

/// The voxel offsets in `[lo, hi]` (inclusive) that a box from `min_m` to `max_m` relative to
/// the origin voxel's centre overlaps; refused beyond [`MAX_STENCIL_VOXELS`].
/// With `collect` false, only the count is checked and nothing is returned.
fn offsets_overlapping(
    min_m: [f64; 3],
    max_m: [f64; 3],
    r: f64,
    collect: bool,
) -> Result<Vec<[i32; 3]>> {
    let lo = min_m.map(|m| (m / r - 0.5).ceil() as i32);
    let hi = max_m.map(|m| (m / r + 0.5).floor() as i32);
    let count: u64 = (0..3)
        .map(|a| (i64::from(hi[a]) - i64::from(lo[a]) + 1).max(0) as u64)
        .product();
    if count > MAX_STENCIL_VOXELS {
        return Err(GeometryError::TooManyVoxels {
            field: "robot".to_owned(),
            voxels: count,
            limit: MAX_STENCIL_VOXELS,
        });
    }
    if !collect {
        return Ok(Vec::new());
    }
    let mut out = Vec::with_capacity(count as usize);
    for z in lo[2]..=hi[2] {
        for y in lo[1]..=hi[1] {
            for x in lo[0]..=hi[0] {
                out.push([x, y, z]);
            }
        }
    }
    Ok(out)
}

/// The voxel offsets the robot standing at `within` (relative to its voxel's centre) comes
/// within its margin (plus the slack) of.
fn stencil(robot: &Robot, shape: &ParryShape, r: f64, within: [f64; 3]) -> Result<Vec<[i32; 3]>> {
    let reach = robot.reach_m().map(|m| m + STENCIL_SLACK_M);
    let min_m = [0, 1, 2].map(|a| within[a] - reach[a]);
    let max_m = [0, 1, 2].map(|a| within[a] + reach[a]);
    let margin = robot.margin_m() + STENCIL_SLACK_M;
    let candidates = offsets_overlapping(min_m, max_m, r, true)?;
    Ok(candidates
        .into_iter()
        .filter(|d| {
            let voxel_m = [0, 1, 2].map(|a| f64::from(d[a]) * r - within[a]);
            touches(robot, shape, [0.0; 3], voxel_m, r / 2.0, margin)
        })
        .collect())
}

/// The lattice steps with, for each, the voxels its sweep touches beyond its two nodes'; none
/// that moves along a `flat` axis.
fn steps(
    robot: &Robot,
    shape: &ParryShape,
    r: f64,
    within: [f64; 3],
    stencil: &[[i32; 3]],
    connectivity: Connectivity,
    flat: [bool; 3],
) -> Result<Vec<Step>> {
    let in_stencil: KeySet<VoxelKey> = stencil.iter().map(|d| VoxelKey::from_array(*d)).collect();
    let reach = robot.reach_m().map(|m| m + STENCIL_SLACK_M);
    let margin = robot.margin_m() + STENCIL_SLACK_M;
    let mut out = Vec::new();
    for z in -1..=1_i32 {
        for y in -1..=1_i32 {
            for x in -1..=1_i32 {
                let offset = [x, y, z];
                let moves = x.abs() + y.abs() + z.abs();
                let allowed = match connectivity {
                    Connectivity::Six => moves == 1,
                    Connectivity::TwentySix => moves >= 1,
                };
                // A step along a flat axis would leave the lattice: not swept.
                if !allowed || (0..3).any(|a| flat[a] && offset[a] != 0) {
                    continue;
                }
                let motion = offset.map(|o| f64::from(o) * r);
                let min_m = [0, 1, 2].map(|a| within[a] + motion[a].min(0.0) - reach[a]);
                let max_m = [0, 1, 2].map(|a| within[a] + motion[a].max(0.0) + reach[a]);
                let extra = offsets_overlapping(min_m, max_m, r, true)?
                    .into_iter()
                    .filter(|d| {
                        let back = VoxelKey::new(d[0] - x, d[1] - y, d[2] - z);
                        if in_stencil.contains(&VoxelKey::from_array(*d))
                            || in_stencil.contains(&back)
                        {
                            return false;
                        }
                        let voxel_m = [0, 1, 2].map(|a| f64::from(d[a]) * r - within[a]);
                        touches(robot, shape, motion, voxel_m, r / 2.0, margin)
                    })
                    .collect();
                out.push(Step {
                    offset,
                    length_m: norm(motion),
                    extra,
                });
            }
        }
    }
    Ok(out)
}
