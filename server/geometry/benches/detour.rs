//! Micro timings of the geometric layer on the cases the navigation cascade and the obstacle
//! report meet: `cargo bench -p spade-geometry --bench detour`.
//!
//! * `detour/*`: one [`OccupancyMap::find_detour`] per iteration, on a map built once. The
//!   corridor cases are a box across a 12 m corridor between two poses 8 m or 15 m apart, with
//!   a 3 m gap at one side or none; `street_*` are the simulated missions' obstructions (a box
//!   1 m along a street edge and 3 m or 13 m across it, no walls); `scenario_*` are the
//!   navigation scenarios' parked car and sealed wall; `corridor_15m_gap_first` is the 15 m
//!   corridor searched by a robot whose stencil is not cached yet. Every case asserts the
//!   outcome it measures, so a faster search that finds another answer fails here first.
//! * `obstacle/*`: a `ReportObstacle` of a 30 m box as the server runs it: a map sized to the
//!   box and the robot, the box voxelised, then every pose edge of a 10 m street grid over it
//!   checked with a capsule of radius 0.3 m, 2 m, 5 m, 10 m and 49.9 m (the largest robot the
//!   geometric layer takes; the server's default `max_obstacle_voxels` refuses it with a 30 m
//!   box, and takes it up to about 11.5 m).

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use spade_geometry::{MapConfig, NoDetourReason, OccupancyMap, Robot, SearchOptions};

/// The simulated missions' pose height, metres.
const POSE_Z_M: f64 = 1.5;

struct Case {
    name: &'static str,
    map: OccupancyMap,
    from_m: [f64; 3],
    to_m: [f64; 3],
    options: SearchOptions,
    /// `None`: a detour is found; else why none is.
    expect: Option<NoDetourReason>,
}

fn robot() -> Robot {
    match Robot::capsule(0.3, 1.2) {
        Ok(robot) => robot,
        Err(error) => panic!("bench robot: {error}"),
    }
}

fn map(resolution_m: f64, half_extents_m: [f64; 3], centre_m: [f64; 3]) -> OccupancyMap {
    let config = MapConfig {
        resolution_m,
        half_extents_m,
        ..MapConfig::default()
    };
    match OccupancyMap::new(config, centre_m) {
        Ok(map) => map,
        Err(error) => panic!("bench map: {error}"),
    }
}

fn insert(map: &mut OccupancyMap, min_m: [f64; 3], max_m: [f64; 3]) {
    if let Err(error) = map.insert_box(min_m, max_m) {
        panic!("bench box: {error}");
    }
}

/// The cascade's options: the window, at the stretch's height, with `max_expansions`.
fn planar(map: &OccupancyMap, z_m: f64, max_expansions: u64) -> SearchOptions {
    let mut bounds = map.window();
    bounds.min_m[2] = z_m;
    bounds.max_m[2] = z_m;
    SearchOptions {
        bounds_m: Some(bounds),
        max_expansions,
        ..SearchOptions::default()
    }
}

/// A 12 m corridor along x (walls at y = +-6 m, 3 m high, across the window), poses at
/// x = 0 and `length_m`, and a box 1 m deep across it halfway, leaving a 3 m gap at +y if
/// `gap`. The missions' map (0.2 m, 60 m x 60 m x 40 m) and budget (2,000 expansions).
fn corridor(name: &'static str, length_m: f64, gap: bool) -> Case {
    let from_m = [0.0, 0.0, POSE_Z_M];
    let to_m = [length_m, 0.0, POSE_Z_M];
    let mut map = map(0.2, [30.0, 30.0, 20.0], from_m);
    insert(&mut map, [-40.0, 6.0, 0.0], [40.0, 6.4, 3.0]);
    insert(&mut map, [-40.0, -6.4, 0.0], [40.0, -6.0, 3.0]);
    let mid = length_m / 2.0;
    let reach_y = if gap { 3.0 } else { 6.0 };
    insert(&mut map, [mid - 0.5, -6.0, 0.0], [mid + 0.5, reach_y, 3.0]);
    let options = planar(&map, POSE_Z_M, 2_000);
    Case {
        name,
        map,
        from_m,
        to_m,
        options,
        expect: (!gap).then_some(NoDetourReason::BudgetExhausted {
            max_expansions: 2_000,
        }),
    }
}

/// A mission's obstruction on an open 12 m street edge: 1 m along it, `half_width_m` either
/// side of it, from the ground to 1.5 m above the poses, 40% of the way.
fn street(name: &'static str, half_width_m: f64, expect: Option<NoDetourReason>) -> Case {
    let from_m = [0.0, 0.0, POSE_Z_M];
    let to_m = [12.0, 0.0, POSE_Z_M];
    let mut map = map(0.2, [30.0, 30.0, 20.0], from_m);
    insert(
        &mut map,
        [4.3, -half_width_m, 0.0],
        [5.3, half_width_m, POSE_Z_M + 1.5],
    );
    let options = planar(&map, POSE_Z_M, 2_000);
    Case {
        name,
        map,
        from_m,
        to_m,
        options,
        expect,
    }
}

/// The navigation scenarios' map (0.25 m, 80 m x 80 m x 12 m) and default budget.
fn scenario(
    name: &'static str,
    robot_at_m: [f64; 3],
    obstacle: ([f64; 3], [f64; 3]),
    stretch: ([f64; 3], [f64; 3]),
    expect: Option<NoDetourReason>,
) -> Case {
    let mut map = map(0.25, [40.0, 40.0, 6.0], robot_at_m);
    insert(&mut map, obstacle.0, obstacle.1);
    let options = planar(&map, stretch.0[2], SearchOptions::default().max_expansions);
    Case {
        name,
        map,
        from_m: stretch.0,
        to_m: stretch.1,
        options,
        expect,
    }
}

fn cases() -> Vec<Case> {
    vec![
        corridor("corridor_8m_gap", 8.0, true),
        corridor("corridor_15m_gap", 15.0, true),
        corridor("corridor_8m_sealed", 8.0, false),
        corridor("corridor_15m_sealed", 15.0, false),
        street("street_3m_box", 1.5, None),
        street(
            "street_13m_box",
            6.5,
            Some(NoDetourReason::BudgetExhausted {
                max_expansions: 2_000,
            }),
        ),
        // The parked car in the crossing, gone around.
        scenario(
            "scenario_car",
            [-5.0, 0.0, 1.0],
            ([19.0, -1.0, 0.0], [21.0, 1.0, 1.8]),
            ([5.0, 0.0, 1.0], [35.0, 0.0, 1.0]),
            None,
        ),
        // The wall across the whole window: every node on the robot's side is expanded.
        scenario(
            "scenario_wall_sealed",
            [35.0, 0.0, 1.0],
            ([39.8, -50.0, 0.0], [40.2, 50.0, 3.0]),
            ([35.0, 0.0, 1.0], [45.0, 0.0, 1.0]),
            Some(NoDetourReason::Sealed),
        ),
    ]
}

fn detours(c: &mut Criterion) {
    let robot = robot();
    let mut group = c.benchmark_group("detour");
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for case in cases() {
        let search = || match case
            .map
            .find_detour(&robot, case.from_m, case.to_m, &case.options)
        {
            Ok(outcome) => outcome,
            Err(error) => panic!("{}: {error}", case.name),
        };
        let outcome = search();
        if std::env::var_os("DETOUR_STATS").is_some() {
            eprintln!("{}: {:?}", case.name, outcome.stats());
        }
        assert_eq!(outcome.reason(), case.expect, "{}", case.name);
        if let Some(detour) = outcome.found() {
            let check = case.map.check_route(&robot, &detour.waypoints_m);
            assert!(check.is_ok_and(|c| c.is_free()), "{}", case.name);
        }
        group.bench_function(case.name, |b| b.iter(|| black_box(search())));
    }
    first_search(&mut group);
    group.finish();
}

/// The 15 m corridor with its gap, searched by a robot not seen before at each iteration: the
/// search computes the robot's stencil and lattice steps (a navigation's first detour at a
/// height pays this; later ones find them cached).
fn first_search(group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>) {
    let case = corridor("corridor_15m_gap_first", 15.0, true);
    let mut fresh = 0_u32;
    group.bench_function(case.name, |b| {
        b.iter(|| {
            fresh = fresh.wrapping_add(1);
            let radius_m = 0.3 + 1e-9 * f64::from(fresh);
            let robot = match Robot::capsule(radius_m, 1.2) {
                Ok(robot) => robot,
                Err(error) => panic!("bench robot: {error}"),
            };
            match case
                .map
                .find_detour(&robot, case.from_m, case.to_m, &case.options)
            {
                Ok(outcome) => black_box(outcome),
                Err(error) => panic!("{}: {error}", case.name),
            }
        })
    });
}

/// The pose edges of a street grid every 10 m, 1.5 m up, over `[lo, hi]` in x and y.
fn street_grid(lo: f64, hi: f64) -> Vec<[[f64; 3]; 2]> {
    let mut edges = Vec::new();
    let mut a = lo;
    while a < hi {
        let mut b = lo;
        while b <= hi {
            edges.push([[a, b, POSE_Z_M], [a + 10.0, b, POSE_Z_M]]);
            edges.push([[b, a, POSE_Z_M], [b, a + 10.0, POSE_Z_M]]);
            b += 10.0;
        }
        a += 10.0;
    }
    edges
}

/// The server's obstacle report: a map reaching the robot and a metre beyond the box, the box
/// voxelised, every edge checked; how many edges it blocks.
fn report_obstacle(
    min_m: [f64; 3],
    max_m: [f64; 3],
    radius_m: f64,
    edges: &[[[f64; 3]; 2]],
) -> usize {
    let robot = match Robot::capsule(radius_m, (2.0 * radius_m).max(1.2)) {
        Ok(robot) => robot,
        Err(error) => panic!("bench robot: {error}"),
    };
    let reach = robot
        .half_extents_m()
        .iter()
        .fold(0.0_f64, |a, b| a.max(*b))
        + 0.2;
    let centre = [0, 1, 2].map(|a| 0.5 * (min_m[a] + max_m[a]));
    let half = [0, 1, 2].map(|a| 0.5 * (max_m[a] - min_m[a]) + reach + 1.0);
    let mut map = map(0.2, half, centre);
    insert(&mut map, min_m, max_m);
    edges
        .iter()
        .filter(|edge| match map.check_route(&robot, &edge[..]) {
            Ok(check) => !check.is_free(),
            Err(error) => panic!("bench check: {error}"),
        })
        .count()
}

fn obstacles(c: &mut Criterion) {
    let (min_m, max_m) = ([0.0, 0.0, 0.0], [30.0, 30.0, 30.0]);
    let edges = street_grid(-10.0, 40.0);
    let mut group = c.benchmark_group("obstacle");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(200))
        .measurement_time(Duration::from_secs(2));
    let radii = [
        ("box_30m_r0.3", 0.3),
        ("box_30m_r2", 2.0),
        ("box_30m_r5", 5.0),
        ("box_30m_r10", 10.0),
        ("box_30m_r49.9", 49.9),
    ];
    for (name, radius_m) in radii {
        group.bench_function(name, |b| {
            b.iter(|| black_box(report_obstacle(min_m, max_m, radius_m, &edges)))
        });
    }
    group.finish();
}

criterion_group!(benches, detours, obstacles);
criterion_main!(benches);
