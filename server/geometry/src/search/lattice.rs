//! The search's lattice: nodes at `anchor + resolution * k` inside the bounds, so every node
//! sits at the same offset within its voxel and one stencil serves them all; each node's
//! clearance is tested once, through the stencil.

use std::sync::Arc;

use crate::key::VoxelKey;
use crate::map::{Bounds, ChunkCache, OccupancyMap};

use super::cells::{Cells, Clearance, NodeState};
use super::setup::{Setup, Step};
use super::{BOUNDS_TOLERANCE_M, SearchStats};

/// The lattice of one search, and what it knows of its nodes. A node is named by its integer
/// coordinates relative to the anchor (node 0), and indexed in [`Cells`] by its rank in
/// `(x, y, z)` order within the lattice's extent, so that comparing indices compares nodes.
pub(super) struct Lattice<'a> {
    map: &'a OccupancyMap,
    pub(super) anchor: [f64; 3],
    resolution_m: f64,
    origin_voxel: VoxelKey,
    lo: [i32; 3],
    hi: [i32; 3],
    /// Nodes along each axis: `hi - lo + 1`.
    dims: [u64; 3],
    pub(super) setup: Arc<Setup>,
    pub(super) cells: Cells,
    cache: ChunkCache,
}

/// The lattice nodes within `bounds` of a lattice anchored at `anchor`: the lowest and the
/// highest node index along each axis (the anchor, node 0, always included).
pub(super) fn extent(anchor: [f64; 3], bounds: &Bounds, r: f64) -> ([i32; 3], [i32; 3]) {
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

impl<'a> Lattice<'a> {
    /// The lattice over `map` anchored at `anchor` (in the voxel `origin_voxel`), with the node
    /// extent `(lo, hi)` of [`extent`], searched with `setup`.
    pub(super) fn new(
        map: &'a OccupancyMap,
        anchor: [f64; 3],
        origin_voxel: VoxelKey,
        (lo, hi): ([i32; 3], [i32; 3]),
        setup: Arc<Setup>,
    ) -> Lattice<'a> {
        let dims = [0, 1, 2].map(|a| (i64::from(hi[a]) - i64::from(lo[a]) + 1) as u64);
        Lattice {
            map,
            anchor,
            resolution_m: map.resolution_m(),
            origin_voxel,
            lo,
            hi,
            dims,
            setup,
            cells: Cells::for_nodes(dims.iter().product()),
            cache: None,
        }
    }

    pub(super) fn point(&self, node: VoxelKey) -> [f64; 3] {
        let k = node.to_array();
        [0, 1, 2].map(|a| self.anchor[a] + f64::from(k[a]) * self.resolution_m)
    }

    pub(super) fn in_bounds(&self, node: VoxelKey) -> bool {
        let k = node.to_array();
        (0..3).all(|a| k[a] >= self.lo[a] && k[a] <= self.hi[a])
    }

    /// Whether every step out of `node` stays in bounds: it is inside on every axis along which
    /// the lattice has more than one node (no step moves along the others).
    pub(super) fn is_interior(&self, node: VoxelKey) -> bool {
        let k = node.to_array();
        (0..3).all(|a| self.dims[a] == 1 || (k[a] > self.lo[a] && k[a] < self.hi[a]))
    }

    /// The index of the in-bounds `node`.
    pub(super) fn index(&self, node: VoxelKey) -> u64 {
        let k = node.to_array();
        let rel = [0, 1, 2].map(|a| (i64::from(k[a]) - i64::from(self.lo[a])) as u64);
        (rel[0] * self.dims[1] + rel[1]) * self.dims[2] + rel[2]
    }

    /// The node of `index`.
    pub(super) fn node(&self, index: u64) -> VoxelKey {
        let z = index % self.dims[2];
        let rest = index / self.dims[2];
        let (y, x) = (rest % self.dims[1], rest / self.dims[1]);
        // Each is below its axis's node count, at most 4097: the casts keep the value.
        VoxelKey::new(
            self.lo[0] + x as i32,
            self.lo[1] + y as i32,
            self.lo[2] + z as i32,
        )
    }

    /// How far a step by `offset` moves a node's index (within bounds).
    pub(super) fn index_step(&self, offset: [i32; 3]) -> i64 {
        let stride = [self.dims[1] * self.dims[2], self.dims[2], 1].map(|s| s as i64);
        (0..3).map(|a| i64::from(offset[a]) * stride[a]).sum()
    }

    pub(super) fn occupied(&mut self, node: VoxelKey, offset: [i32; 3]) -> bool {
        let voxel = self.origin_voxel.offset(node.to_array()).offset(offset);
        self.map.is_occupied_cached(voxel, &mut self.cache)
    }

    /// Whether the robot standing on `node` keeps clear of every occupied voxel.
    pub(super) fn is_free(&mut self, node: VoxelKey, stats: &mut SearchStats) -> bool {
        self.clearance(node, stats) != Clearance::Blocked
    }

    /// What `node`'s clearance is, tested once.
    pub(super) fn clearance(&mut self, node: VoxelKey, stats: &mut SearchStats) -> Clearance {
        let index = self.index(node);
        self.cell(node, index, stats).clearance
    }

    /// The state of `node` (of index `index`), its clearance tested ([`test_clearance`]) when
    /// it is first met.
    pub(super) fn cell(
        &mut self,
        node: VoxelKey,
        index: u64,
        stats: &mut SearchStats,
    ) -> &mut NodeState {
        let Lattice {
            map,
            origin_voxel,
            setup,
            cells,
            cache,
            ..
        } = self;
        cells.get_or_insert_with(index, || {
            stats.nodes_tested += 1;
            test_clearance(map, origin_voxel.offset(node.to_array()), setup, cache)
        })
    }

    /// Whether none of the voxels of the robot's stencil on `node` is occupied.
    #[cfg(test)]
    pub(super) fn stencil_is_free(&mut self, node: VoxelKey) -> bool {
        let base = self.origin_voxel.offset(node.to_array());
        stencil_is_free(self.map, base, &self.setup.stencil, &mut self.cache)
    }

    /// Whether the step from the free `node` (of clearance `from`) to the free `node + step`
    /// keeps clear.
    pub(super) fn step_is_free(&mut self, node: VoxelKey, from: Clearance, step: &Step) -> bool {
        from == Clearance::Clear || !step.extra.iter().any(|offset| self.occupied(node, *offset))
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::collision::sub;
    use crate::map::MapConfig;
    use crate::robot::Robot;
    use crate::search::Connectivity;
    use crate::search::setup::setup;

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
        let (lo, hi) = ([-1000, -1000, -1000], [1000, 1000, 1000]);
        Lattice::new(map, anchor_m, origin_voxel, (lo, hi), setup)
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
