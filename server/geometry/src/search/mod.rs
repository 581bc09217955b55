//! The local detour: A* over a lattice in the occupancy map, then line-of-sight smoothing.
//!
//! The rooms: [`setup`] (the robot's stencil and lattice steps, cached per process),
//! [`lattice`] (the search's grid of nodes over the bounds and each node's clearance), [`cells`]
//! (its table of node states), [`columns`] (a one-layer lattice's slab, column by column, for
//! the clearance box test), [`astar`] (the search) and [`smooth`] (from the lattice path to
//! the verified detour). This file holds the types and [`OccupancyMap::find_detour`], which runs
//! them as named steps.

mod astar;
mod cells;
mod columns;
mod lattice;
mod setup;
mod smooth;

use std::fmt;

use crate::collision::{CheckStats, Scratch, distance, sub};
use crate::error::{Result, finite_box, finite_point};
use crate::key::VoxelKey;
use crate::map::{Bounds, OccupancyMap};
use crate::robot::{ParryShape, Robot};

use lattice::{Lattice, extent};
pub use setup::MAX_STENCIL_VOXELS;

/// Tolerance of the bounds tests, metres.
const BOUNDS_TOLERANCE_M: f64 = 1e-9;
/// How close to the start, metres, the lattice's anchor counts as the start itself (no first
/// link to check).
const SAME_POINT_M: f64 = 1e-12;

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

/// The collision check of one segment, as the search asks it: free or not.
struct SegmentCheck<'a> {
    map: &'a OccupancyMap,
    robot: &'a Robot,
    shape: ParryShape,
    scratch: Scratch,
}

impl SegmentCheck<'_> {
    fn is_free(&mut self, from_m: [f64; 3], to_m: [f64; 3], stats: &mut SearchStats) -> bool {
        let SegmentCheck {
            map,
            robot,
            shape,
            scratch,
        } = self;
        map.segment_is_free(robot, shape, from_m, to_m, scratch, &mut stats.checks)
    }
}

fn not_found(reason: NoDetourReason, stats: SearchStats) -> Result<DetourOutcome> {
    Ok(DetourOutcome::NotFound(NoDetour { reason, stats }))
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
    /// [`GeometryError::NotFinite`](crate::GeometryError::NotFinite) for a bad coordinate of
    /// `from_m`, `to_m` or the bounds, [`GeometryError::InvertedBox`](crate::GeometryError)
    /// for inverted bounds, [`GeometryError::TooManyVoxels`](crate::GeometryError) for a robot
    /// that covers more than [`MAX_STENCIL_VOXELS`] voxels. No way around is not an error: it
    /// is [`DetourOutcome::NotFound`] with its reason.
    pub fn find_detour(
        &self,
        robot: &Robot,
        from_m: [f64; 3],
        to_m: [f64; 3],
        options: &SearchOptions,
    ) -> Result<DetourOutcome> {
        let mut stats = SearchStats::default();
        let bounds = match self.search_bounds(from_m, to_m, options)? {
            Ok(bounds) => bounds,
            Err(reason) => return not_found(reason, stats),
        };
        setup::refuse_too_large(robot, self.resolution_m())?;
        let mut check = SegmentCheck {
            map: self,
            robot,
            shape: robot.parry(),
            scratch: Scratch::default(),
        };
        if check.is_free(from_m, to_m, &mut stats) {
            return Ok(DetourOutcome::Found(Detour {
                waypoints_m: vec![from_m, to_m],
                lattice_path_m: vec![from_m, to_m],
                length_m: distance(from_m, to_m),
                stats,
            }));
        }
        let Some(mut lattice) =
            self.start_lattice(&mut check, from_m, &bounds, options, &mut stats)?
        else {
            return not_found(NoDetourReason::StartBlocked, stats);
        };
        if !mark_goals(&mut lattice, &mut check, to_m, &mut stats) {
            return not_found(NoDetourReason::GoalBlocked, stats);
        }
        let nodes = match astar::a_star(&mut lattice, to_m, options, &mut stats) {
            Ok(nodes) => nodes,
            Err(reason) => return not_found(reason, stats),
        };
        stats.lattice_waypoints = nodes.len() as u64;
        // The start, when the lattice does not begin on it: its link to the anchor is checked.
        let lead = (distance(lattice.anchor, from_m) > SAME_POINT_M).then_some(from_m);
        let (lattice_path, turns) = smooth::lattice_path(&lattice, lead, &nodes, to_m);
        drop(lattice);
        let waypoints = match smooth::shortcut(&turns, |a, b| check.is_free(a, b, &mut stats)) {
            Ok(waypoints) => waypoints,
            Err(reason) => return not_found(reason, stats),
        };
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

    /// The search's bounds (the window, cut to `options.bounds_m`), or why the start or the
    /// end lies outside them.
    fn search_bounds(
        &self,
        from_m: [f64; 3],
        to_m: [f64; 3],
        options: &SearchOptions,
    ) -> Result<std::result::Result<Bounds, NoDetourReason>> {
        finite_point(from_m, || "from_m".to_owned())?;
        finite_point(to_m, || "to_m".to_owned())?;
        if let Some(bounds) = &options.bounds_m {
            finite_box(bounds.min_m, bounds.max_m, "options.bounds_m.")?;
        }
        let window = self.window();
        let bounds = match &options.bounds_m {
            Some(bounds) => window.intersection(bounds),
            None => Some(window),
        };
        let Some(bounds) = bounds.filter(|b| b.contains(from_m, BOUNDS_TOLERANCE_M)) else {
            return Ok(Err(NoDetourReason::StartOutsideBounds));
        };
        if !bounds.contains(to_m, BOUNDS_TOLERANCE_M) {
            return Ok(Err(NoDetourReason::GoalOutsideBounds));
        }
        Ok(Ok(bounds))
    }

    /// The lattice the search runs on: anchored at the start voxel's centre (kept inside the
    /// bounds), or, if the robot cannot stand there or reach it from the start, at the start
    /// itself; `None` if neither is free.
    fn start_lattice<'a>(
        &'a self,
        check: &mut SegmentCheck<'_>,
        from_m: [f64; 3],
        bounds: &Bounds,
        options: &SearchOptions,
        stats: &mut SearchStats,
    ) -> Result<Option<Lattice<'a>>> {
        let r = self.resolution_m();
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
        for anchor in anchors {
            let within = sub(anchor, origin_centre);
            let (lo, hi) = extent(anchor, bounds, r);
            let flat = [0, 1, 2].map(|a| lo[a] == 0 && hi[a] == 0);
            let setup = setup::setup(
                check.robot,
                &check.shape,
                r,
                within,
                options.connectivity,
                flat,
            )?;
            stats.stencil_voxels = setup.stencil.len() as u64;
            let mut lattice = Lattice::new(self, anchor, origin_voxel, (lo, hi), setup);
            if !lattice.is_free(start, stats) {
                continue;
            }
            if distance(anchor, from_m) <= SAME_POINT_M || check.is_free(from_m, anchor, stats) {
                return Ok(Some(lattice));
            }
        }
        Ok(None)
    }
}

/// Marks the goal nodes: the free nodes at the corners of the lattice cell holding the end,
/// each with a free link to the end. Whether there is one.
fn mark_goals(
    lattice: &mut Lattice<'_>,
    check: &mut SegmentCheck<'_>,
    to_m: [f64; 3],
    stats: &mut SearchStats,
) -> bool {
    let r = check.map.resolution_m();
    let cell = sub(to_m, lattice.anchor).map(|d| (d / r).floor() as i32);
    let mut any = false;
    for corner in 0..8 {
        let node = VoxelKey::new(cell[0] + (corner & 1), cell[1] + ((corner >> 1) & 1), {
            cell[2] + ((corner >> 2) & 1)
        });
        if !lattice.in_bounds(node) {
            continue;
        }
        if lattice
            .cells
            .get(lattice.index(node))
            .is_some_and(|c| c.goal)
        {
            continue;
        }
        if lattice.is_free(node, stats) && check.is_free(lattice.point(node), to_m, stats) {
            lattice.cell(node, stats).goal = true;
            any = true;
        }
    }
    any
}
