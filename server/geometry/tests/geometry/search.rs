//! Detours: around a wall through its gap, sealed walls, bounds, budgets, smoothing.

use spade_geometry::{
    Bounds, Connectivity, DetourOutcome, GeometryError, NoDetourReason, Robot, SearchOptions,
};

use crate::support::{inside, map, planar, wall};

type TestResult = Result<(), Box<dyn std::error::Error>>;

const FROM: [f64; 3] = [-4.0, 0.0, 1.0];
const TO: [f64; 3] = [4.0, 0.0, 1.0];

fn capsule() -> Robot {
    match Robot::capsule(0.3, 1.2) {
        Ok(robot) => robot,
        Err(error) => panic!("{error}"),
    }
}

#[test]
fn a_free_segment_is_its_own_detour() -> TestResult {
    let map = map(0.2, 10.0, [0.0; 3]);
    let outcome = map.find_detour(&capsule(), FROM, TO, &SearchOptions::default())?;
    let detour = outcome.found().ok_or("free")?;
    assert_eq!(detour.waypoints_m, vec![FROM, TO]);
    assert_eq!(detour.stats.expansions, 0);
    assert_eq!(detour.stats.lattice_waypoints, 0);
    Ok(())
}

#[test]
fn the_detour_goes_through_the_gap_in_a_wall_and_passes_the_check() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    wall(&mut map, 0.0, Some((3.0, 4.2)));
    let robot = capsule();
    assert!(!map.check_route(&robot, &[FROM, TO])?.is_free());
    for connectivity in [Connectivity::TwentySix, Connectivity::Six] {
        let options = SearchOptions {
            connectivity,
            ..planar(&map, 1.0)
        };
        let outcome = map.find_detour(&robot, FROM, TO, &options)?;
        let detour = outcome.found().ok_or("a way through the gap")?;
        assert_eq!(detour.waypoints_m.first(), Some(&FROM));
        assert_eq!(detour.waypoints_m.last(), Some(&TO));
        assert!(map.check_route(&robot, &detour.waypoints_m)?.is_free());
        assert!(map.check_route(&robot, &detour.lattice_path_m)?.is_free());
        // It crosses the wall's plane inside the gap, with the robot's radius to spare.
        let crossing = detour
            .waypoints_m
            .windows(2)
            .find_map(|w| {
                let (a, b) = (w[0], w[1]);
                let t = (0.2 - a[0]) / (b[0] - a[0]);
                ((0.0..=1.0).contains(&t)).then(|| a[1] + t * (b[1] - a[1]))
            })
            .ok_or("crosses x = 0.2 m")?;
        assert!(
            (3.3..=3.9).contains(&crossing),
            "{connectivity:?}: {crossing}"
        );
        assert!(detour.waypoints_m.iter().all(|p| p[2] == 1.0));
        assert!(
            detour.length_m > 8.0 && detour.length_m < 8.0 + 2.0 * 4.0,
            "{detour:?}"
        );
    }
    Ok(())
}

#[test]
fn smoothing_leaves_fewer_waypoints_and_a_shorter_free_path() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    wall(&mut map, 0.0, Some((3.0, 4.2)));
    let robot = capsule();
    let outcome = map.find_detour(&robot, FROM, TO, &planar(&map, 1.0))?;
    let detour = outcome.found().ok_or("found")?;
    let lattice_length: f64 = detour
        .lattice_path_m
        .windows(2)
        .map(|w| {
            (0..3)
                .map(|a| (w[1][a] - w[0][a]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum();
    assert!(
        detour.lattice_path_m.len() >= 20,
        "{}",
        detour.lattice_path_m.len()
    );
    assert!(detour.waypoints_m.len() <= 5, "{:?}", detour.waypoints_m);
    assert!(detour.length_m <= lattice_length + 1e-9);
    assert!(map.check_route(&robot, &detour.waypoints_m)?.is_free());
    Ok(())
}

#[test]
fn a_box_robot_needs_a_wide_enough_gap() -> TestResult {
    let robot = Robot::cuboid([0.4, 0.4, 0.5])?;
    let mut map = map(0.2, 10.0, [0.0; 3]);
    // 0.8 m: the box's width exactly, so it cannot pass.
    wall(&mut map, 0.0, Some((3.0, 3.8)));
    let sealed = map.find_detour(&robot, FROM, TO, &planar(&map, 1.0))?;
    assert_eq!(sealed.reason(), Some(NoDetourReason::Sealed));
    map.clear_all();
    // Nodes sit every 0.2 m, so a gap passes if it is the box's width plus up to 0.2 m.
    wall(&mut map, 0.0, Some((3.0, 4.2)));
    let outcome = map.find_detour(&robot, FROM, TO, &planar(&map, 1.0))?;
    let detour = outcome.found().ok_or("1.2 m gap")?;
    assert!(map.check_route(&robot, &detour.waypoints_m)?.is_free());
    Ok(())
}

#[test]
fn a_sealed_wall_has_no_detour() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    wall(&mut map, 0.0, None);
    let outcome = map.find_detour(&capsule(), FROM, TO, &planar(&map, 1.0))?;
    let DetourOutcome::NotFound(none) = outcome else {
        return Err("sealed".into());
    };
    assert_eq!(none.reason, NoDetourReason::Sealed);
    // Every node of the layer on the start's side was tried: about 100 x 49 of them.
    assert!(none.stats.expansions > 3000, "{:?}", none.stats);
    Ok(())
}

#[test]
fn the_search_keeps_to_its_bounds() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    wall(&mut map, 0.0, Some((3.0, 4.2)));
    let robot = capsule();
    // The gap is outside y in [-3, 3]: no way round within.
    let narrow = Bounds {
        min_m: [-10.0, -3.0, 1.0],
        max_m: [10.0, 3.0, 1.0],
    };
    let options = SearchOptions {
        bounds_m: Some(narrow),
        ..SearchOptions::default()
    };
    let outcome = map.find_detour(&robot, FROM, TO, &options)?;
    assert_eq!(outcome.reason(), Some(NoDetourReason::Sealed));

    // The wall is 3 m high: a search free to climb goes over it, within the window.
    let free_3d = map.find_detour(&robot, FROM, TO, &SearchOptions::default())?;
    let over = free_3d.found().ok_or("over or round")?;
    assert!(inside(&map.window(), &over.waypoints_m));
    assert!(map.check_route(&robot, &over.waypoints_m)?.is_free());

    // Just wide enough to take in the gap: the detour stays within.
    let wide = Bounds {
        min_m: [-6.0, -1.0, 1.0],
        max_m: [6.0, 4.0, 1.0],
    };
    let options = SearchOptions {
        bounds_m: Some(wide),
        ..SearchOptions::default()
    };
    let outcome = map.find_detour(&robot, FROM, TO, &options)?;
    let detour = outcome.found().ok_or("through the gap")?;
    assert!(inside(&wide, &detour.waypoints_m));
    assert!(inside(&wide, &detour.lattice_path_m));
    Ok(())
}

#[test]
fn the_budget_bounds_the_search() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    wall(&mut map, 0.0, Some((3.0, 4.2)));
    let options = SearchOptions {
        max_expansions: 50,
        ..planar(&map, 1.0)
    };
    let outcome = map.find_detour(&capsule(), FROM, TO, &options)?;
    assert_eq!(
        outcome.reason(),
        Some(NoDetourReason::BudgetExhausted { max_expansions: 50 })
    );
    assert_eq!(outcome.stats().expansions, 50);
    Ok(())
}

#[test]
fn blocked_or_outside_ends_say_which() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    wall(&mut map, 0.0, Some((3.0, 4.2)));
    map.insert_box([3.5, -0.5, 0.0], [4.5, 0.5, 3.0])?;
    let robot = capsule();
    let options = planar(&map, 1.0);
    let reason = |from, to| -> Result<_, GeometryError> {
        Ok(map.find_detour(&robot, from, to, &options)?.reason())
    };
    assert_eq!(reason(FROM, TO)?, Some(NoDetourReason::GoalBlocked));
    assert_eq!(reason(TO, FROM)?, Some(NoDetourReason::StartBlocked));
    assert_eq!(
        reason([-20.0, 0.0, 1.0], FROM)?,
        Some(NoDetourReason::StartOutsideBounds)
    );
    assert_eq!(
        reason(FROM, [-4.0, 0.0, 2.0])?,
        Some(NoDetourReason::GoalOutsideBounds)
    );
    Ok(())
}

#[test]
fn bad_search_input_is_a_typed_error() -> TestResult {
    let map = map(0.2, 10.0, [0.0; 3]);
    let robot = capsule();
    assert_eq!(
        map.find_detour(&robot, [f64::NAN, 0.0, 0.0], TO, &SearchOptions::default()),
        Err(GeometryError::NotFinite {
            field: "from_m.x".to_owned()
        })
    );
    let inverted = SearchOptions {
        bounds_m: Some(Bounds {
            min_m: [0.0, 0.0, 2.0],
            max_m: [1.0, 1.0, 1.0],
        }),
        ..SearchOptions::default()
    };
    assert!(matches!(
        map.find_detour(&robot, FROM, TO, &inverted),
        Err(GeometryError::InvertedBox { field, .. }) if field == "options.bounds_m.max_m.z"
    ));
    // A 4 m robot on a 1 cm grid would read millions of voxels per node.
    let fine = crate::support::map(0.01, 10.0, [0.0; 3]);
    let big = Robot::capsule(2.0, 4.0)?;
    assert!(matches!(
        fine.find_detour(&big, FROM, TO, &SearchOptions::default()),
        Err(GeometryError::TooManyVoxels { field, .. }) if field == "robot"
    ));
    Ok(())
}

#[test]
fn the_lattice_starts_at_the_start_voxels_centre_after_a_checked_first_link() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    wall(&mut map, 0.0, Some((3.0, 4.2)));
    let robot = capsule();
    // Starts at different offsets within their voxels: each detour begins at its own start,
    // then runs on the lattice of voxel centres (x and y), at the start's height (z).
    for from in [FROM, [-4.03, 0.07, 1.0], [-3.91, -0.19, 1.0]] {
        let outcome = map.find_detour(&robot, from, TO, &planar(&map, 1.0))?;
        let detour = outcome.found().ok_or("a way through the gap")?;
        assert_eq!(detour.waypoints_m.first(), Some(&from));
        assert_eq!(detour.lattice_path_m.first(), Some(&from));
        let anchor = detour.lattice_path_m.get(1).ok_or("a lattice node")?;
        let voxel = map.voxel_at(from)?;
        let centre = map.voxel_centre_m(voxel);
        assert!(
            (anchor[0] - centre[0]).abs() < 1e-9,
            "{anchor:?} {centre:?}"
        );
        assert!(
            (anchor[1] - centre[1]).abs() < 1e-9,
            "{anchor:?} {centre:?}"
        );
        assert_eq!(anchor[2], 1.0);
        assert!(map.check_route(&robot, &detour.waypoints_m)?.is_free());
        assert!(map.check_route(&robot, &detour.lattice_path_m)?.is_free());
    }
    Ok(())
}

#[test]
fn a_start_whose_voxel_centre_is_blocked_searches_from_the_start_itself() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    // A post in front of the start: the robot (0.35 m radius) at the start voxel's centre
    // (x = -4.1 m, y = 0.1 m) overlaps it, at the start (x = -4.19 m, y = 0) it does not.
    map.insert_box([-3.8, -0.2, 0.0], [-3.6, 0.2, 3.0])?;
    let robot = Robot::capsule(0.35, 1.2)?;
    let from = [-4.19, 0.0, 1.0];
    let to = [-2.0, 0.0, 1.0];
    let centre = map.voxel_centre_m(map.voxel_at(from)?);
    assert!((centre[0] + 4.1).abs() < 1e-9 && (centre[1] - 0.1).abs() < 1e-9);
    assert!(!map.check_route(&robot, &[centre, centre])?.is_free());
    assert!(!map.check_route(&robot, &[from, to])?.is_free());
    let outcome = map.find_detour(&robot, from, to, &planar(&map, 1.0))?;
    let detour = outcome.found().ok_or("round the post")?;
    assert_eq!(detour.waypoints_m.first(), Some(&from));
    assert_eq!(detour.waypoints_m.last(), Some(&to));
    assert!(map.check_route(&robot, &detour.waypoints_m)?.is_free());
    assert!(map.check_route(&robot, &detour.lattice_path_m)?.is_free());
    // The lattice is the start's own: its nodes sit a whole number of voxels from it.
    let nodes = &detour.lattice_path_m[..detour.lattice_path_m.len() - 1];
    for node in nodes {
        for axis in 0..2 {
            let steps = (node[axis] - from[axis]) / 0.2;
            assert!((steps - steps.round()).abs() < 1e-6, "{node:?}");
        }
    }
    Ok(())
}

#[test]
fn searches_on_several_threads_share_the_setup_and_agree() -> TestResult {
    let mut map = map(0.2, 10.0, [0.0; 3]);
    wall(&mut map, 0.0, Some((3.0, 4.2)));
    let robot = Robot::capsule(0.25, 1.0)?;
    let options = planar(&map, 1.0);
    let alone = map.find_detour(&robot, FROM, TO, &options)?;
    alone.found().ok_or("a way through the gap")?;
    let outcomes = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4)
            .map(|_| scope.spawn(|| map.find_detour(&robot, FROM, TO, &options)))
            .collect();
        handles
            .into_iter()
            .map(|handle| handle.join().map_err(|_| "a search thread panicked"))
            .collect::<Result<Vec<_>, _>>()
    })?;
    for outcome in outcomes {
        let outcome = outcome?;
        assert_eq!(
            outcome.found().map(|d| &d.waypoints_m),
            alone.found().map(|d| &d.waypoints_m)
        );
    }
    Ok(())
}
