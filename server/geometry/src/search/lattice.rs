//! The search's lattice: nodes at `anchor + resolution * k` inside the bounds, so every node
//! sits at the same offset within its voxel and one stencil serves them all; each node's
//! clearance is tested once, through the stencil.

use std::sync::Arc;

use crate::key::VoxelKey;
use crate::map::{Bounds, ChunkCache, OccupancyMap};

use super::cells::{Cells, Clearance, NodeState};
use super::columns::Columns;
use super::setup::{Setup, Step};
use super::{BOUNDS_TOLERANCE_M, SearchStats};

/// Bits per axis of a packed node key: more than the most nodes along an axis (a window is at
/// most 4096 voxels across).
const KEY_BITS: u32 = 13;
const KEY_MASK: u64 = (1 << KEY_BITS) - 1;

/// The lattice of one search, and what it knows of its nodes. A node is named by its integer
/// coordinates relative to the anchor (node 0); [`Cells`] holds it at its rank in `(x, y, z)`
/// order within the lattice's extent, and the open list by its packed key.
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
    /// The slab's columns, for a lattice one node thick along z.
    columns: Option<Columns>,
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
    columns: Option<&mut Columns>,
    cache: &mut ChunkCache,
) -> Clearance {
    let (lo, hi) = (base.offset(setup.reach.0), base.offset(setup.reach.1));
    let in_columns =
        columns.and_then(|columns| columns.any_occupied(map, [lo.x, lo.y], [hi.x, hi.y]));
    let occupied = in_columns.unwrap_or_else(|| map.any_occupied_between(lo, hi));
    if !occupied {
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
        // The bounds lie in the window, at most 4096 voxels across.
        debug_assert!(dims.iter().all(|n| *n <= KEY_MASK), "{dims:?}");
        // One node thick along z: every node's box test reads the same heights.
        let columns = (dims[2] == 1).then(|| {
            let (reach_lo, reach_hi) = setup.reach;
            let o = origin_voxel.to_array();
            let voxels_lo = [0, 1].map(|a| o[a] + lo[a] + reach_lo[a]);
            let voxels_hi = [0, 1].map(|a| o[a] + hi[a] + reach_hi[a]);
            Columns::covering(
                voxels_lo,
                voxels_hi,
                (o[2] + reach_lo[2], o[2] + reach_hi[2]),
            )
        });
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
            columns: columns.flatten(),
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

    /// The index of the in-bounds `node` in [`Cells`]: its rank in `(x, y, z)` order.
    pub(super) fn index(&self, node: VoxelKey) -> u64 {
        let rel = self.relative(node);
        (rel[0] * self.dims[1] + rel[1]) * self.dims[2] + rel[2]
    }

    /// The in-bounds `node` packed in one integer, [`KEY_BITS`] per axis, x highest: packed
    /// keys order as nodes do, a step adds a constant to them, and they unpack with shifts.
    pub(super) fn key(&self, node: VoxelKey) -> u64 {
        let rel = self.relative(node);
        (rel[0] << (2 * KEY_BITS)) | (rel[1] << KEY_BITS) | rel[2]
    }

    /// The node of a packed key.
    pub(super) fn node_of(&self, key: u64) -> VoxelKey {
        let field = |shift: u32| (key >> shift) & KEY_MASK;
        // Each field is below the node count along its axis, at most 4098: the casts keep it.
        VoxelKey::new(
            self.lo[0] + field(2 * KEY_BITS) as i32,
            self.lo[1] + field(KEY_BITS) as i32,
            self.lo[2] + field(0) as i32,
        )
    }

    /// What a step by `offset` adds to a packed key, between in-bounds nodes.
    pub(super) fn key_step(&self, offset: [i32; 3]) -> i64 {
        (i64::from(offset[0]) << (2 * KEY_BITS))
            + (i64::from(offset[1]) << KEY_BITS)
            + i64::from(offset[2])
    }

    fn relative(&self, node: VoxelKey) -> [u64; 3] {
        let k = node.to_array();
        [0, 1, 2].map(|a| (i64::from(k[a]) - i64::from(self.lo[a])) as u64)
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
        self.cell(node, stats).clearance
    }

    /// The state of the in-bounds `node`, its clearance tested ([`test_clearance`]) when it is
    /// first met.
    pub(super) fn cell(&mut self, node: VoxelKey, stats: &mut SearchStats) -> &mut NodeState {
        let index = self.index(node);
        let Lattice {
            map,
            origin_voxel,
            setup,
            cells,
            columns,
            cache,
            ..
        } = self;
        cells.get_or_insert_with(index, || {
            stats.nodes_tested += 1;
            let base = origin_voxel.offset(node.to_array());
            test_clearance(map, base, setup, columns.as_mut(), cache)
        })
    }

    /// Whether no voxel within the setup's reach of `node` is occupied, asked of the map
    /// chunk by chunk.
    #[cfg(test)]
    pub(super) fn reach_is_empty(&self, node: VoxelKey) -> bool {
        let base = self.origin_voxel.offset(node.to_array());
        let (lo, hi) = self.setup.reach;
        !self
            .map
            .any_occupied_between(base.offset(lo), base.offset(hi))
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
        // One node thick along z where the setup is: the slab's columns serve its box tests.
        let z = if flat[2] { 0 } else { 100 };
        let (lo, hi) = ([-100, -100, -z], [100, 100, z]);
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
        #![proptest_config(ProptestConfig::with_cases(96))]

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
                // Column by column or chunk by chunk, the box test is the same.
                prop_assert_eq!(
                    known == Clearance::Clear,
                    lattice.reach_is_empty(node),
                    "node {:?}",
                    node
                );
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
