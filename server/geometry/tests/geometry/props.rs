//! Property tests: the map behaves like a set of voxels; every detour passes the check.

use std::collections::BTreeSet;

use proptest::prelude::*;
use spade_geometry::{
    Bounds, Connectivity, DetourOutcome, NoDetourReason, OccupancyMap, Robot, SearchOptions,
    VoxelKey,
};

use crate::support::{inside, map};

const RESOLUTION_M: f64 = 0.25;

#[derive(Clone, Debug)]
enum Op {
    Points(Vec<[f64; 3]>),
    Box([f64; 3], [f64; 3]),
    Clear([f64; 3], [f64; 3]),
    ClearAll,
    Recentre([f64; 3]),
}

fn coordinate() -> impl Strategy<Value = f64> {
    // On and off voxel faces, inside and outside a 4 m window.
    prop_oneof![
        (-28_i32..=28).prop_map(|q| f64::from(q) * RESOLUTION_M),
        -7.0..7.0_f64,
    ]
}

fn point() -> impl Strategy<Value = [f64; 3]> {
    [coordinate(), coordinate(), coordinate()]
}

fn corners() -> impl Strategy<Value = ([f64; 3], [f64; 3])> {
    (point(), point()).prop_map(|(a, b)| {
        let lo = [0, 1, 2].map(|i| a[i].min(b[i]));
        let hi = [0, 1, 2].map(|i| a[i].max(b[i]));
        (lo, hi)
    })
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => prop::collection::vec(point(), 0..20).prop_map(Op::Points),
        3 => corners().prop_map(|(lo, hi)| Op::Box(lo, hi)),
        2 => corners().prop_map(|(lo, hi)| Op::Clear(lo, hi)),
        1 => Just(Op::ClearAll),
        2 => [-3.0..3.0_f64, -3.0..3.0_f64, -3.0..3.0_f64].prop_map(Op::Recentre),
    ]
}

/// The voxels of the window that the box overlaps, by brute force.
fn model_box(map: &OccupancyMap, lo: [f64; 3], hi: [f64; 3]) -> Vec<VoxelKey> {
    let (wlo, whi) = map.window_voxels();
    let r = map.resolution_m();
    let overlaps = |axis: usize, v: i32| {
        let (a, b) = (f64::from(v) * r, (f64::from(v) + 1.0) * r);
        if lo[axis] == hi[axis] {
            (lo[axis] / r).floor() as i32 == v
        } else {
            a < hi[axis] - 1e-9 * r && b > lo[axis] + 1e-9 * r
        }
    };
    let mut out = Vec::new();
    for x in wlo.x..=whi.x {
        for y in wlo.y..=whi.y {
            for z in wlo.z..=whi.z {
                if overlaps(0, x) && overlaps(1, y) && overlaps(2, z) {
                    out.push(VoxelKey::new(x, y, z));
                }
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn the_map_matches_a_set_of_voxels(ops in prop::collection::vec(op(), 1..25)) {
        let mut map = map(RESOLUTION_M, 2.0, [0.0; 3]);
        let mut model: BTreeSet<VoxelKey> = BTreeSet::new();
        for op in ops {
            match op {
                Op::Points(points) => {
                    let (wlo, whi) = map.window_voxels();
                    for p in &points {
                        let v = p.map(|c| (c / RESOLUTION_M).floor() as i32);
                        let key = VoxelKey::from_array(v);
                        if key.x >= wlo.x && key.x <= whi.x && key.y >= wlo.y && key.y <= whi.y
                            && key.z >= wlo.z && key.z <= whi.z
                        {
                            model.insert(key);
                        }
                    }
                    prop_assert!(map.insert_points(&points).is_ok());
                }
                Op::Box(lo, hi) => {
                    model.extend(model_box(&map, lo, hi));
                    prop_assert!(map.insert_box(lo, hi).is_ok());
                }
                Op::Clear(lo, hi) => {
                    for v in model_box(&map, lo, hi) {
                        model.remove(&v);
                    }
                    prop_assert!(map.clear_box(lo, hi).is_ok());
                }
                Op::ClearAll => {
                    model.clear();
                    map.clear_all();
                }
                Op::Recentre(centre) => {
                    let before = model.len() as u64;
                    let dropped = map.recentre(centre);
                    prop_assert!(dropped.is_ok());
                    let (wlo, whi) = map.window_voxels();
                    model.retain(|v| {
                        v.x >= wlo.x && v.x <= whi.x && v.y >= wlo.y && v.y <= whi.y
                            && v.z >= wlo.z && v.z <= whi.z
                    });
                    prop_assert_eq!(dropped.ok(), Some(before - model.len() as u64));
                }
            }
            prop_assert_eq!(map.len(), model.len() as u64);
            prop_assert_eq!(&map.voxels(), &model.iter().copied().collect::<Vec<_>>());
        }
    }
}

#[derive(Clone, Debug)]
struct Scene {
    boxes: Vec<([f64; 3], [f64; 3])>,
    robot: Robot,
    from: [f64; 3],
    to: [f64; 3],
    planar: bool,
    connectivity: Connectivity,
}

fn robot() -> impl Strategy<Value = Robot> {
    prop_oneof![
        (0.1..0.5_f64, 0.0..1.0_f64, 0.0..0.2_f64).prop_map(|(radius, extra, margin)| {
            Robot::capsule(radius, 2.0 * radius + extra).and_then(|r| r.with_margin_m(margin))
        }),
        ([0.1..0.5_f64, 0.1..0.5_f64, 0.1..0.6_f64], 0.0..0.2_f64)
            .prop_map(|(half, margin)| Robot::cuboid(half).and_then(|r| r.with_margin_m(margin))),
    ]
    .prop_filter_map("valid robot", Result::ok)
}

fn scene() -> impl Strategy<Value = Scene> {
    let corner = [-4.0..4.0_f64, -4.0..4.0_f64, 0.0..3.0_f64];
    let size = [0.1..3.0_f64, 0.1..3.0_f64, 0.5..3.0_f64];
    let boxes = prop::collection::vec((corner, size), 0..5).prop_map(|boxes| {
        boxes
            .into_iter()
            .map(|(lo, size)| (lo, [0, 1, 2].map(|a| lo[a] + size[a])))
            .collect::<Vec<_>>()
    });
    // Most scenes put a wall, with gaps or not, between a start on the left and an end on the
    // right, so that most searches have to go round.
    let wall = (
        -0.5..0.5_f64,
        0.2..1.0_f64,
        -4.5..3.0_f64,
        0.5..6.0_f64,
        1.0..3.0_f64,
    )
        .prop_map(|(x, thick, y, long, high)| ([x, y, 0.0], [x + thick, y + long, high]));
    let boxes = (boxes, prop::collection::vec(wall, 0..3)).prop_map(|(mut boxes, walls)| {
        boxes.extend(walls);
        boxes
    });
    let left = [-3.8..-1.0_f64, -3.8..3.8_f64, 0.8..2.2_f64];
    let right = [1.0..3.8_f64, -3.8..3.8_f64, 0.8..2.2_f64];
    (
        boxes,
        robot(),
        left,
        right,
        any::<bool>(),
        prop_oneof![Just(Connectivity::Six), Just(Connectivity::TwentySix)],
    )
        .prop_map(|(boxes, robot, from, mut to, planar, connectivity)| {
            if planar {
                to[2] = from[2];
            }
            Scene {
                boxes,
                robot,
                from,
                to,
                planar,
                connectivity,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn every_detour_is_collision_free_and_in_bounds(scene in scene()) {
        let mut map = map(RESOLUTION_M, 4.0, [0.0, 0.0, 1.5]);
        for (lo, hi) in &scene.boxes {
            prop_assert!(map.insert_box(*lo, *hi).is_ok());
        }
        let bounds = if scene.planar {
            Bounds { min_m: [-4.0, -4.0, scene.from[2]], max_m: [4.0, 4.0, scene.from[2]] }
        } else {
            Bounds { min_m: [-4.0, -4.0, 0.5], max_m: [4.0, 4.0, 2.5] }
        };
        let options = SearchOptions {
            connectivity: scene.connectivity,
            max_expansions: 20_000,
            bounds_m: Some(bounds),
        };
        let outcome = map.find_detour(&scene.robot, scene.from, scene.to, &options);
        prop_assert!(outcome.is_ok(), "{:?}", outcome);
        let Ok(outcome) = outcome else { return Ok(()) };
        match outcome {
            DetourOutcome::Found(detour) => {
                prop_assert_eq!(detour.waypoints_m.first(), Some(&scene.from));
                prop_assert_eq!(detour.waypoints_m.last(), Some(&scene.to));
                let check = map.check_route(&scene.robot, &detour.waypoints_m);
                prop_assert!(check.as_ref().is_ok_and(|c| c.is_free()), "{:?}", check);
                let raw = map.check_route(&scene.robot, &detour.lattice_path_m);
                prop_assert!(raw.as_ref().is_ok_and(|c| c.is_free()), "{:?}", raw);
                prop_assert!(inside(&bounds, &detour.waypoints_m));
                prop_assert!(inside(&bounds, &detour.lattice_path_m));
            }
            DetourOutcome::NotFound(none) => {
                prop_assert!(
                    !matches!(
                        none.reason,
                        NoDetourReason::Unverified { .. }
                            | NoDetourReason::StartOutsideBounds
                            | NoDetourReason::GoalOutsideBounds
                    ),
                    "{:?}",
                    none
                );
            }
        }
    }
}
