//! The local detour: A* over a lattice in the occupancy map, then line-of-sight smoothing.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::fmt;
use std::sync::{Arc, Mutex, PoisonError};

use crate::collision::{CheckStats, Scratch, distance, norm, sub};
use crate::error::{GeometryError, Result, finite_box, finite_point};
use crate::key::{KeyMap, KeySet, VoxelKey};
use crate::map::{Bounds, ChunkCache, OccupancyMap};
use crate::robot::{ParryShape, Robot};

/// How far a lattice node's clearance test reaches beyond the collision check's, metres: the
/// search's notion of free is stricter than the check's by this much, so every path it finds
/// passes the check despite rounding.
const STENCIL_SLACK_M: f64 = 1e-3;
/// The most voxels the robot's stencil (the voxels its shape can touch from one node) may
/// hold: a robot of metres at a resolution of millimetres is refused rather than searched.
pub const MAX_STENCIL_VOXELS: u64 = 200_000;
/// Tolerance of the bounds tests, metres.
const BOUNDS_TOLERANCE_M: f64 = 1e-9;
/// How close to the start, metres, the lattice's anchor counts as the start itself (no first
/// link to check).
const SAME_POINT_M: f64 = 1e-12;
/// How many search setups (stencil and steps, per robot, resolution, connectivity and anchor
/// offset) the process keeps. A robot that keeps to a few heights needs a few.
const SETUP_CACHE_ENTRIES: usize = 16;

/// Which lattice neighbours a search step may reach.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Connectivity {
    /// The 6 face neighbours.
    Six,
    /// The 26 face, edge and corner neighbours (8 in a one-layer search).
    TwentySix,
}

/// How a detour is searched.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct SearchOptions {
    /// The lattice neighbours. Default [`Connectivity::TwentySix`].
    pub connectivity: Connectivity,
    /// The most nodes the search expands before it gives up. Default 200,000 (a 40 m x 40 m
    /// layer at 0.2 m is 40,000 nodes).
    pub max_expansions: u64,
    /// Where the robot's centre may go, besides the map's window. `None`: the window. A robot
    /// that keeps to the ground passes a box whose z range is the start's height, so the search
    /// is one layer (start and end at one height).
    pub bounds_m: Option<Bounds>,
}

impl Default for SearchOptions {
    fn default() -> Self {
        Self {
            connectivity: Connectivity::TwentySix,
            max_expansions: 200_000,
            bounds_m: None,
        }
    }
}

/// What a search touched.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct SearchStats {
    /// Lattice nodes expanded.
    pub expansions: u64,
    /// Lattice nodes whose clearance was tested.
    pub nodes_tested: u64,
    /// Voxels of the robot's stencil (those its shape can touch from a node).
    pub stencil_voxels: u64,
    /// Nodes of the lattice path before smoothing (0 when the direct segment was free).
    pub lattice_waypoints: u64,
    /// Every collision check the search ran: the direct segment, links to the goal, smoothing.
    pub checks: CheckStats,
}

/// A collision-free way from the blocked stretch's start to its end.
#[derive(Clone, Debug, PartialEq)]
pub struct Detour {
    /// The smoothed waypoints, map frame, metres: the start first, the end last.
    pub waypoints_m: Vec<[f64; 3]>,
    /// The lattice path before smoothing, start and end included.
    pub lattice_path_m: Vec<[f64; 3]>,
    /// Length of `waypoints_m`, metres.
    pub length_m: f64,
    /// What the search touched.
    pub stats: SearchStats,
}

/// Why there is no detour.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum NoDetourReason {
    /// The start lies outside the window or the search bounds.
    StartOutsideBounds,
    /// The end lies outside the window or the search bounds.
    GoalOutsideBounds,
    /// The robot at the start already touches an occupied voxel.
    StartBlocked,
    /// No free lattice node next to the end reaches it.
    GoalBlocked,
    /// Every node reachable within the bounds was expanded: the end is sealed off.
    Sealed,
    /// The expansion budget ran out first.
    BudgetExhausted {
        /// The budget, [`SearchOptions::max_expansions`].
        max_expansions: u64,
    },
    /// A segment of the path failed the collision check (a rounding disagreement between the
    /// search and the check; the path is withheld rather than returned unsafe).
    Unverified {
        /// The failing segment of the smoothed path.
        segment_index: usize,
    },
}

impl fmt::Display for NoDetourReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NoDetourReason::StartOutsideBounds => f.write_str("the start is outside the bounds"),
            NoDetourReason::GoalOutsideBounds => f.write_str("the end is outside the bounds"),
            NoDetourReason::StartBlocked => f.write_str("the robot is blocked at the start"),
            NoDetourReason::GoalBlocked => f.write_str("the robot cannot stand at the end"),
            NoDetourReason::Sealed => f.write_str("no way around within the bounds"),
            NoDetourReason::BudgetExhausted { max_expansions } => {
                write!(f, "no way around within {max_expansions} expansions")
            }
            NoDetourReason::Unverified { segment_index } => {
                write!(
                    f,
                    "segment {segment_index} of the found path failed the check"
                )
            }
        }
    }
}

/// No detour, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct NoDetour {
    /// Why.
    pub reason: NoDetourReason,
    /// What the search touched.
    pub stats: SearchStats,
}

/// The result of [`OccupancyMap::find_detour`].
#[derive(Clone, Debug, PartialEq)]
pub enum DetourOutcome {
    /// A way around.
    Found(Detour),
    /// None within the bounds and budget.
    NotFound(NoDetour),
}

impl DetourOutcome {
    /// The detour, if one was found.
    pub fn found(&self) -> Option<&Detour> {
        match self {
            DetourOutcome::Found(detour) => Some(detour),
            DetourOutcome::NotFound(_) => None,
        }
    }

    /// Why none was found, if none was.
    pub fn reason(&self) -> Option<NoDetourReason> {
        match self {
            DetourOutcome::Found(_) => None,
            DetourOutcome::NotFound(none) => Some(none.reason),
        }
    }

    /// What the search touched.
    pub fn stats(&self) -> &SearchStats {
        match self {
            DetourOutcome::Found(detour) => &detour.stats,
            DetourOutcome::NotFound(none) => &none.stats,
        }
    }
}

/// One lattice step: its offset, length and the voxels its sweep touches beyond its two nodes'.
struct Step {
    offset: [i32; 3],
    length_m: f64,
    extra: Vec<[i32; 3]>,
}

/// An open node of the search.
#[derive(Copy, Clone, Debug)]
struct Open {
    f: f64,
    g: f64,
    node: VoxelKey,
}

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
    /// The heap pops the lowest `f`, then the deepest `g`, then the lowest node: deterministic.
    /// Both costs are sums of lengths, never negative, and such floats order as their bits do:
    /// integer comparisons, for the heap's hottest loop.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .f
            .to_bits()
            .cmp(&self.f.to_bits())
            .then(self.g.to_bits().cmp(&other.g.to_bits()))
            .then(other.node.cmp(&self.node))
    }
}

/// What the search knows of one lattice node: its clearance (tested once) and its A* state.
#[derive(Copy, Clone)]
struct Cell {
    clearance: Clearance,
    /// The cost of the best path found to it so far; infinite while none is.
    g: f64,
    parent: Option<VoxelKey>,
    closed: bool,
}

/// What a search needs of the robot before it reads the map: the stencil of voxel offsets the
/// robot standing on a node comes near, and the lattice steps. A pure function of the robot,
/// the resolution, the connectivity, the anchor's offset within its voxel and the axes along
/// which the lattice is one node thick (no step moves along those).
struct Setup {
    stencil: Vec<[i32; 3]>,
    steps: Vec<Step>,
    /// The smallest box of voxel offsets holding the stencil and every step's extra voxels,
    /// `(lowest, highest)` per axis: a node with no occupied voxel in it is free, and so is
    /// every step out of it.
    reach: ([i32; 3], [i32; 3]),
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

/// What a search knows of a lattice node's clearance.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Clearance {
    /// The robot standing on it touches an occupied voxel.
    Blocked,
    /// The robot standing on it keeps clear; its steps are tested one by one.
    Free,
    /// No occupied voxel within the setup's reach: free, and so is every step out of it.
    Clear,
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
fn setup(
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

/// The search's lattice: nodes at `anchor + resolution * k`, so every node sits at the same
/// offset within its voxel and one stencil serves them all.
struct Lattice<'a> {
    map: &'a OccupancyMap,
    anchor: [f64; 3],
    resolution_m: f64,
    origin_voxel: VoxelKey,
    lo: [i32; 3],
    hi: [i32; 3],
    setup: Arc<Setup>,
    /// Every node whose clearance was tested, with its search state: one map, so that a step
    /// of the search looks its node up once (twice when it improves the node's cost).
    cells: KeyMap<VoxelKey, Cell>,
    cache: ChunkCache,
}

/// The clearance of the lattice node on voxel `base`: a box test first (no occupied voxel
/// within the setup's reach: [`Clearance::Clear`]), else the robot's stencil voxel by voxel.
fn test_clearance(
    map: &OccupancyMap,
    base: VoxelKey,
    setup: &Setup,
    cache: &mut ChunkCache,
) -> Clearance {
    let (lo, hi) = setup.reach;
    if !map.any_occupied_between(base.offset(lo), base.offset(hi)) {
        Clearance::Clear
    } else if stencil_is_free(map, base, &setup.stencil, cache) {
        Clearance::Free
    } else {
        Clearance::Blocked
    }
}

/// Whether none of the voxels at `stencil`'s offsets from `base` is occupied.
fn stencil_is_free(
    map: &OccupancyMap,
    base: VoxelKey,
    stencil: &[[i32; 3]],
    cache: &mut ChunkCache,
) -> bool {
    !stencil
        .iter()
        .any(|offset| map.is_occupied_cached(base.offset(*offset), cache))
}

/// The lattice nodes within `bounds` of a lattice anchored at `anchor`: the lowest and the
/// highest node index along each axis (the anchor, node 0, always included).
fn extent(anchor: [f64; 3], bounds: &Bounds, r: f64) -> ([i32; 3], [i32; 3]) {
    let mut lo = [0_i32; 3];
    let mut hi = [0_i32; 3];
    for axis in 0..3 {
        // Bounded by the window's width, at most 4096 voxels.
        let below = ((bounds.min_m[axis] - anchor[axis]) / r - BOUNDS_TOLERANCE_M).ceil();
        let above = ((bounds.max_m[axis] - anchor[axis]) / r + BOUNDS_TOLERANCE_M).floor();
        lo[axis] = (below as i32).min(0);
        hi[axis] = (above as i32).max(0);
    }
    (lo, hi)
}

impl Lattice<'_> {
    fn point(&self, node: VoxelKey) -> [f64; 3] {
        let k = node.to_array();
        [0, 1, 2].map(|a| self.anchor[a] + f64::from(k[a]) * self.resolution_m)
    }

    fn in_bounds(&self, node: VoxelKey) -> bool {
        let k = node.to_array();
        (0..3).all(|a| k[a] >= self.lo[a] && k[a] <= self.hi[a])
    }

    fn occupied(&mut self, node: VoxelKey, offset: [i32; 3]) -> bool {
        let voxel = self.origin_voxel.offset(node.to_array()).offset(offset);
        self.map.is_occupied_cached(voxel, &mut self.cache)
    }

    /// Whether the robot standing on `node` keeps clear of every occupied voxel.
    fn is_free(&mut self, node: VoxelKey, stats: &mut SearchStats) -> bool {
        self.clearance(node, stats) != Clearance::Blocked
    }

    /// What `node`'s clearance is, tested once.
    fn clearance(&mut self, node: VoxelKey, stats: &mut SearchStats) -> Clearance {
        self.cell(node, stats).clearance
    }

    /// `node`'s cell, its clearance tested ([`test_clearance`]) when it is first met.
    fn cell(&mut self, node: VoxelKey, stats: &mut SearchStats) -> &mut Cell {
        let Lattice {
            map,
            origin_voxel,
            setup,
            cells,
            cache,
            ..
        } = self;
        cells.entry(node).or_insert_with(|| {
            stats.nodes_tested += 1;
            Cell {
                clearance: test_clearance(map, origin_voxel.offset(node.to_array()), setup, cache),
                g: f64::INFINITY,
                parent: None,
                closed: false,
            }
        })
    }

    /// Whether none of the voxels of the robot's stencil on `node` is occupied.
    #[cfg(test)]
    fn stencil_is_free(&mut self, node: VoxelKey) -> bool {
        let base = self.origin_voxel.offset(node.to_array());
        stencil_is_free(self.map, base, &self.setup.stencil, &mut self.cache)
    }

    /// Whether the step from the free `node` (of clearance `from`) to the free `node + step`
    /// keeps clear.
    fn step_is_free(&mut self, node: VoxelKey, from: Clearance, step: &Step) -> bool {
        from == Clearance::Clear || !step.extra.iter().any(|offset| self.occupied(node, *offset))
    }
}

impl OccupancyMap {
    /// A way for the robot from `from_m` to `to_m` (map frame, metres), around the occupied
    /// voxels, inside the window and `options.bounds_m`.
    ///
    /// The direct segment is tried first. Otherwise A* runs on a lattice of the map's
    /// resolution with a Euclidean heuristic. Clearance is exact for the robot's shape: a node
    /// is free if the shape standing on it keeps its margin from every occupied voxel, and a
    /// step if the shape swept along it does, both tested through a stencil of voxel offsets
    /// computed with parry (all nodes sit at the same offset within their voxels, so one
    /// stencil fits all). The path is then shortened by line-of-sight shortcuts, each one
    /// verified by the collision check, so every segment of a returned detour passes
    /// [`check_route`](Self::check_route).
    ///
    /// The lattice is anchored at the centre of the voxel holding `from_m`, moved into the
    /// bounds on any axis where it lies outside them (a one-layer search keeps the start's
    /// height), so the stencil and steps depend only on the robot, the resolution, the
    /// connectivity and that pinned offset: they are computed once and kept in a small
    /// process-wide cache, and a repeated search pays no setup. The first link, from `from_m`
    /// to the anchor (under half a voxel per axis), is checked like any segment. If the robot
    /// cannot stand on the anchor or that link is blocked, the search falls back to a lattice
    /// anchored at `from_m` itself, as without the cache, so a start close to an obstacle
    /// loses no detour, and [`NoDetourReason::StartBlocked`] keeps its meaning: the robot
    /// standing at `from_m` touches an occupied voxel.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotFinite`] for a bad coordinate of `from_m`, `to_m` or the bounds,
    /// [`GeometryError::InvertedBox`] for inverted bounds, [`GeometryError::TooManyVoxels`] for
    /// a robot that covers more than [`MAX_STENCIL_VOXELS`] voxels. No way around is not an
    /// error: it is [`DetourOutcome::NotFound`] with its reason.
    pub fn find_detour(
        &self,
        robot: &Robot,
        from_m: [f64; 3],
        to_m: [f64; 3],
        options: &SearchOptions,
    ) -> Result<DetourOutcome> {
        finite_point(from_m, || "from_m".to_owned())?;
        finite_point(to_m, || "to_m".to_owned())?;
        if let Some(bounds) = &options.bounds_m {
            finite_box(bounds.min_m, bounds.max_m, "options.bounds_m.")?;
        }
        let mut stats = SearchStats::default();
        let not_found = |reason, stats| Ok(DetourOutcome::NotFound(NoDetour { reason, stats }));
        let window = self.window();
        let bounds = match &options.bounds_m {
            Some(bounds) => window.intersection(bounds),
            None => Some(window),
        };
        let Some(bounds) = bounds.filter(|b| b.contains(from_m, BOUNDS_TOLERANCE_M)) else {
            return not_found(NoDetourReason::StartOutsideBounds, stats);
        };
        if !bounds.contains(to_m, BOUNDS_TOLERANCE_M) {
            return not_found(NoDetourReason::GoalOutsideBounds, stats);
        }

        let r = self.resolution_m();
        // Refuse a robot too large for the resolution before any work.
        let reach = robot.reach_m().map(|m| m + STENCIL_SLACK_M + r);
        offsets_overlapping(reach.map(|m| -m), reach, r, false)?;

        let shape = robot.parry();
        let mut scratch = Scratch::default();
        let mut check = |a: [f64; 3], b: [f64; 3], stats: &mut SearchStats| {
            self.check_segment(robot, &shape, a, b, &mut scratch, &mut stats.checks)
                .is_none()
        };
        if check(from_m, to_m, &mut stats) {
            return Ok(DetourOutcome::Found(Detour {
                waypoints_m: vec![from_m, to_m],
                lattice_path_m: vec![from_m, to_m],
                length_m: distance(from_m, to_m),
                stats,
            }));
        }

        // The lattice's anchor: the start voxel's centre (kept inside the bounds), or, failing
        // that, the start itself.
        let origin_voxel = self.voxel_at(from_m)?;
        let origin_centre = self.voxel_centre_m(origin_voxel);
        let centred = [0, 1, 2].map(|a| {
            origin_centre[a]
                .max(bounds.min_m[a].min(from_m[a]))
                .min(bounds.max_m[a].max(from_m[a]))
        });
        let mut anchors = vec![centred];
        if distance(centred, from_m) > SAME_POINT_M {
            anchors.push(from_m);
        }
        let start = VoxelKey::new(0, 0, 0);
        let mut chosen = None;
        for anchor in anchors {
            let within = sub(anchor, origin_centre);
            let (lo, hi) = extent(anchor, &bounds, r);
            let flat = [0, 1, 2].map(|a| lo[a] == 0 && hi[a] == 0);
            let setup = setup(robot, &shape, r, within, options.connectivity, flat)?;
            stats.stencil_voxels = setup.stencil.len() as u64;
            let mut lattice = Lattice {
                map: self,
                anchor,
                resolution_m: r,
                origin_voxel,
                lo,
                hi,
                setup,
                cells: KeyMap::default(),
                cache: None,
            };
            if !lattice.is_free(start, &mut stats) {
                continue;
            }
            let linked =
                distance(anchor, from_m) <= SAME_POINT_M || check(from_m, anchor, &mut stats);
            if linked {
                chosen = Some(lattice);
                break;
            }
        }
        let Some(mut lattice) = chosen else {
            return not_found(NoDetourReason::StartBlocked, stats);
        };
        let anchor = lattice.anchor;
        // The start, when the lattice does not begin on it: its link to the anchor is checked.
        let lead = (distance(anchor, from_m) > SAME_POINT_M).then_some(from_m);

        // The goal: the free nodes at the corners of the lattice cell holding the end, each
        // with a free link to the end.
        let cell = sub(to_m, anchor).map(|d| (d / r).floor() as i32);
        let mut goals = KeySet::default();
        for corner in 0..8 {
            let node = VoxelKey::new(cell[0] + (corner & 1), cell[1] + ((corner >> 1) & 1), {
                cell[2] + ((corner >> 2) & 1)
            });
            if goals.contains(&node) || !lattice.in_bounds(node) {
                continue;
            }
            if lattice.is_free(node, &mut stats) && check(lattice.point(node), to_m, &mut stats) {
                goals.insert(node);
            }
        }
        if goals.is_empty() {
            return not_found(NoDetourReason::GoalBlocked, stats);
        }

        let setup = Arc::clone(&lattice.setup);
        let nodes = match a_star(
            &mut lattice,
            &setup.steps,
            &goals,
            to_m,
            options,
            &mut stats,
        ) {
            Ok(nodes) => nodes,
            Err(reason) => return not_found(reason, stats),
        };

        stats.lattice_waypoints = nodes.len() as u64;
        let mut lattice_path: Vec<[f64; 3]> = lead.into_iter().collect();
        lattice_path.extend(nodes.iter().map(|n| lattice.point(*n)));
        // Keep the nodes where the direction turns: a straight run is one sweep.
        let mut turns: Vec<[f64; 3]> = lead.into_iter().collect();
        for (index, node) in nodes.iter().enumerate() {
            let turn = match (
                index.checked_sub(1).and_then(|i| nodes.get(i)),
                nodes.get(index + 1),
            ) {
                (Some(before), Some(after)) => {
                    direction(*before, *node) != direction(*node, *after)
                }
                (None, Some(_)) | (Some(_), None) | (None, None) => true,
            };
            if turn {
                turns.push(lattice.point(*node));
            }
        }
        // The end itself, exactly: appended, or in place of a goal node within rounding of it.
        if lattice_path
            .last()
            .is_some_and(|last| distance(*last, to_m) > 1e-12)
        {
            lattice_path.push(to_m);
            turns.push(to_m);
        } else {
            for path in [&mut lattice_path, &mut turns] {
                if let Some(last) = path.last_mut() {
                    *last = to_m;
                }
            }
        }

        // Line-of-sight shortcuts: from each kept point, as far along as the check allows.
        let Some(first) = turns.first().copied() else {
            return not_found(NoDetourReason::Sealed, stats);
        };
        let mut waypoints = vec![first];
        let mut at = 0_usize;
        while at + 1 < turns.len() {
            let (Some(here), Some(next)) = (turns.get(at).copied(), turns.get(at + 1).copied())
            else {
                break;
            };
            if !check(here, next, &mut stats) {
                return not_found(
                    NoDetourReason::Unverified {
                        segment_index: waypoints.len() - 1,
                    },
                    stats,
                );
            }
            let mut reach = at + 1;
            while let Some(further) = turns.get(reach + 1).copied() {
                if !check(here, further, &mut stats) {
                    break;
                }
                reach += 1;
            }
            if let Some(point) = turns.get(reach).copied() {
                waypoints.push(point);
            }
            at = reach;
        }
        let length_m = waypoints
            .windows(2)
            .filter_map(|w| Some(distance(*w.first()?, *w.get(1)?)))
            .sum();
        Ok(DetourOutcome::Found(Detour {
            waypoints_m: waypoints,
            lattice_path_m: lattice_path,
            length_m,
            stats,
        }))
    }
}

/// A* from node 0 to any of `goals`; the path's nodes, start first, or why there is none.
fn a_star(
    lattice: &mut Lattice<'_>,
    steps: &[Step],
    goals: &KeySet<VoxelKey>,
    to_m: [f64; 3],
    options: &SearchOptions,
    stats: &mut SearchStats,
) -> std::result::Result<Vec<VoxelKey>, NoDetourReason> {
    let start = VoxelKey::new(0, 0, 0);
    // Sized for the budget's worth of expansions (about two new nodes each), so that a search
    // that runs its budget out never rehashes.
    let expected = usize::try_from(options.max_expansions.saturating_mul(2))
        .unwrap_or(usize::MAX)
        .min(1 << 16);
    lattice.cells.reserve(expected);
    let mut open = BinaryHeap::with_capacity(expected);
    lattice.cell(start, stats).g = 0.0;
    open.push(Open {
        f: distance(lattice.point(start), to_m),
        g: 0.0,
        node: start,
    });
    while let Some(Open { g, node, .. }) = open.pop() {
        let cell = lattice.cell(node, stats);
        if cell.closed || g > cell.g {
            continue;
        }
        cell.closed = true;
        let from = cell.clearance;
        if goals.contains(&node) {
            let mut path = vec![node];
            let mut at = node;
            while let Some(parent) = lattice.cells.get(&at).and_then(|c| c.parent) {
                path.push(parent);
                at = parent;
            }
            path.reverse();
            return Ok(path);
        }
        if stats.expansions >= options.max_expansions {
            return Err(NoDetourReason::BudgetExhausted {
                max_expansions: options.max_expansions,
            });
        }
        stats.expansions += 1;
        for step in steps {
            let next = node.offset(step.offset);
            if !lattice.in_bounds(next) {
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
            cell.parent = Some(node);
            open.push(Open {
                f: tentative + distance(lattice.point(next), to_m),
                g: tentative,
                node: next,
            });
        }
    }
    Err(NoDetourReason::Sealed)
}

fn direction(from: VoxelKey, to: VoxelKey) -> [i32; 3] {
    let (a, b) = (from.to_array(), to.to_array());
    [b[0] - a[0], b[1] - a[1], b[2] - a[2]]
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
            shape.sweep([0.0; 3], voxel_m, r / 2.0, margin).is_some()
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
                        shape.sweep(motion, voxel_m, r / 2.0, margin).is_some()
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

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::map::MapConfig;

    /// A lattice over `map` anchored at `anchor_m`, as [`OccupancyMap::find_detour`] builds it.
    fn lattice<'a>(
        map: &'a OccupancyMap,
        robot: &Robot,
        anchor_m: [f64; 3],
        flat: [bool; 3],
    ) -> Lattice<'a> {
        let r = map.resolution_m();
        let origin_voxel = map.voxel_at(anchor_m).expect("anchor in the window");
        let within = sub(anchor_m, map.voxel_centre_m(origin_voxel));
        let setup = setup(
            robot,
            &robot.parry(),
            r,
            within,
            Connectivity::TwentySix,
            flat,
        )
        .expect("a setup");
        Lattice {
            map,
            anchor: anchor_m,
            resolution_m: r,
            origin_voxel,
            lo: [-1000; 3],
            hi: [1000; 3],
            setup,
            cells: KeyMap::default(),
            cache: None,
        }
    }

    fn obstacle() -> impl Strategy<Value = ([f64; 3], [f64; 3])> {
        (
            (-4.0..4.0_f64, -4.0..4.0_f64, 0.0..2.5_f64),
            (0.05..3.0_f64, 0.05..3.0_f64, 0.05..1.5_f64),
        )
            .prop_map(|((x, y, z), (dx, dy, dz))| ([x, y, z], [x + dx, y + dy, z + dz]))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// The box test is a shortcut, never a different answer: a node it calls clear is free
        /// by the voxel-by-voxel stencil test and every step out of it keeps clear voxel by
        /// voxel; every other node gets the stencil's own answer.
        #[test]
        fn the_clearance_box_test_agrees_with_the_stencil_on_random_obstacle_fields(
            boxes in prop::collection::vec(obstacle(), 1..8),
            anchor in (-0.5..0.5_f64, -0.5..0.5_f64, 0.8..1.2_f64),
            planar in any::<bool>(),
            nodes in prop::collection::vec((-30_i32..30, -30_i32..30, -3_i32..3), 1..80),
        ) {
            let config = MapConfig {
                half_extents_m: [10.0, 10.0, 5.0],
                ..MapConfig::default()
            };
            let mut map = OccupancyMap::new(config, [0.0, 0.0, 1.0]).expect("a map");
            for (min_m, max_m) in &boxes {
                map.insert_box(*min_m, *max_m).expect("a box");
            }
            let robot = Robot::capsule(0.3, 1.2).expect("a robot");
            let flat = [false, false, planar];
            let mut lattice = lattice(&map, &robot, [anchor.0, anchor.1, anchor.2], flat);
            let steps = Arc::clone(&lattice.setup);
            let mut stats = SearchStats::default();
            for (x, y, z) in nodes {
                let node = VoxelKey::new(x, y, if planar { 0 } else { z });
                let full = lattice.stencil_is_free(node);
                let known = lattice.clearance(node, &mut stats);
                prop_assert_eq!(known != Clearance::Blocked, full, "node {:?}", node);
                if known == Clearance::Clear {
                    for step in &steps.steps {
                        let swept_free = !step
                            .extra
                            .iter()
                            .any(|offset| lattice.occupied(node, *offset));
                        prop_assert!(swept_free, "step {:?} from {:?}", step.offset, node);
                        prop_assert!(lattice.step_is_free(node, known, step));
                    }
                }
            }
        }
    }

    #[test]
    fn a_node_diagonal_to_a_post_is_tested_voxel_by_voxel_and_one_far_from_it_is_not() {
        let config = MapConfig {
            half_extents_m: [10.0, 10.0, 5.0],
            ..MapConfig::default()
        };
        let mut map = OccupancyMap::new(config, [0.0, 0.0, 1.0]).expect("a map");
        map.insert_box([1.0, 1.0, 0.0], [1.2, 1.2, 3.0])
            .expect("a post");
        let robot = Robot::capsule(0.3, 1.2).expect("a robot");
        let mut lattice = lattice(&map, &robot, [0.1, 0.1, 1.1], [false, false, true]);
        let mut stats = SearchStats::default();
        // Walking diagonally toward the post: clear far from it; then free, but near enough
        // for the box around the robot's round stencil to hold the post, so tested voxel by
        // voxel; then blocked.
        let along: Vec<Clearance> = (-20..=5)
            .map(|k| lattice.clearance(VoxelKey::new(k, k, 0), &mut stats))
            .collect();
        assert_eq!(along.first(), Some(&Clearance::Clear));
        assert_eq!(along.last(), Some(&Clearance::Blocked));
        let first_free = along.iter().position(|c| *c == Clearance::Free);
        let first_blocked = along.iter().position(|c| *c == Clearance::Blocked);
        assert!(
            first_free.is_some_and(|free| Some(free) < first_blocked),
            "{along:?}"
        );
        let clear_run = first_free.unwrap_or(0);
        assert!(
            along[..clear_run].iter().all(|c| *c == Clearance::Clear),
            "{along:?}"
        );
    }
}
