//! Route collision checks: capsule and box robots, thin walls, margins, the broad phase.

use spade_geometry::{GeometryError, Robot};

use crate::support::map;

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn capsule() -> Robot {
    // 0.3 m radius, 1.2 m tall: centred at z = 1 m it spans z 0.4 to 1.6 m.
    match Robot::capsule(0.3, 1.2) {
        Ok(robot) => robot,
        Err(error) => panic!("{error}"),
    }
}

#[test]
fn an_empty_map_blocks_nothing() -> TestResult {
    let map = map(0.2, 20.0, [0.0; 3]);
    let check = map.check_route(&capsule(), &[[0.0, 0.0, 1.0], [10.0, 3.0, 1.0]])?;
    assert!(check.is_free());
    assert_eq!(check.stats.segments, 1);
    assert_eq!(check.stats.voxels_tested, 0);
    Ok(())
}

#[test]
fn the_first_blocked_segment_and_where_the_capsule_meets_the_box() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    // Across segment 1 (x = 5 m, y from 0 to 5 m), and another across segment 2.
    map.insert_box([4.8, 2.0, 0.0], [5.2, 2.4, 3.0])?;
    map.insert_box([7.0, 4.0, 0.0], [7.4, 6.0, 3.0])?;
    let route = [
        [0.0, 0.0, 1.0],
        [5.0, 0.0, 1.0],
        [5.0, 5.0, 1.0],
        [10.0, 5.0, 1.0],
    ];
    let check = map.check_route(&capsule(), &route)?;
    let blocked = check.blocked.ok_or("blocked")?;
    assert_eq!(blocked.segment_index, 1);
    // The capsule's side (0.3 m) reaches the box's face at y = 2 m when its centre is at 1.7 m.
    assert!((blocked.fraction - 1.7 / 5.0).abs() < 0.01, "{blocked:?}");
    assert!(
        (blocked.robot_centre_m[1] - 1.7).abs() < 0.05,
        "{blocked:?}"
    );
    assert!((blocked.contact_m[1] - 2.0).abs() < 0.01, "{blocked:?}");
    assert!((4.8..=5.2).contains(&blocked.contact_m[0]), "{blocked:?}");
    assert!(map.is_occupied(blocked.voxel));
    assert_eq!(map.voxel_centre_m(blocked.voxel)[1], 2.1);
    // It stopped at the first blocked segment.
    assert_eq!(check.stats.segments, 2);
    Ok(())
}

#[test]
fn passing_beside_a_box_is_free_unless_the_margin_reaches_it() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    map.insert_box([2.0, 0.4, 0.0], [4.0, 1.0, 3.0])?;
    let route = [[0.0, 0.0, 1.0], [6.0, 0.0, 1.0]];
    // 0.1 m between the capsule's side and the box.
    assert!(map.check_route(&capsule(), &route)?.is_free());
    assert!(
        map.check_route(&capsule().with_margin_m(0.05)?, &route)?
            .is_free()
    );
    let blocked = map.check_route(&capsule().with_margin_m(0.15)?, &route)?;
    assert_eq!(blocked.blocked.map(|b| b.segment_index), Some(0));
    Ok(())
}

#[test]
fn a_capsule_passes_over_a_low_box_but_not_a_higher_one() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    let route = [[0.0, 0.0, 1.0], [6.0, 0.0, 1.0]];
    map.insert_box([2.0, -1.0, 0.0], [2.4, 1.0, 0.2])?;
    assert!(map.check_route(&capsule(), &route)?.is_free());
    map.insert_box([4.0, -1.0, 0.0], [4.4, 1.0, 0.6])?;
    let check = map.check_route(&capsule(), &route)?;
    let blocked = check.blocked.ok_or("blocked")?;
    assert!(
        (3.5..4.1).contains(&blocked.robot_centre_m[0]),
        "{blocked:?}"
    );
    Ok(())
}

#[test]
fn a_narrow_corridor_admits_a_slim_box_but_not_a_wide_box_or_a_fat_capsule() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    // Walls leave y in (-0.4, 0.4) free from x = 2 to 4 m.
    map.insert_box([2.0, -1.0, 0.0], [4.0, -0.4, 3.0])?;
    map.insert_box([2.0, 0.4, 0.0], [4.0, 1.0, 3.0])?;
    let route = [[0.0, 0.0, 1.0], [6.0, 0.0, 1.0]];
    let slim = Robot::cuboid([0.5, 0.3, 0.5])?;
    assert!(map.check_route(&slim, &route)?.is_free());
    let wide = Robot::cuboid([0.5, 0.45, 0.5])?;
    let blocked = map.check_route(&wide, &route)?.blocked.ok_or("wide box")?;
    // The box's front face (0.5 m ahead of its centre) meets the walls' ends at x = 2 m.
    assert!(
        (blocked.robot_centre_m[0] - 1.5).abs() < 0.02,
        "{blocked:?}"
    );
    let fat = Robot::capsule(0.45, 1.2)?;
    assert!(!map.check_route(&fat, &route)?.is_free());
    Ok(())
}

#[test]
fn a_thin_wall_between_two_free_waypoints_blocks_the_segment() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    // One voxel thick (x in [5.0, 5.2) m), from a cloud.
    let mut cloud = Vec::new();
    for iy in -15..15 {
        for iz in 0..15 {
            cloud.push([5.05, f64::from(iy) * 0.2 + 0.1, f64::from(iz) * 0.2 + 0.1]);
        }
    }
    map.insert_points(&cloud)?;
    let (a, b) = ([0.0, 0.0, 1.0], [10.0, 0.0, 1.0]);
    for robot in [capsule(), Robot::cuboid([0.4, 0.4, 0.4])?] {
        assert!(map.check_route(&robot, &[a])?.is_free());
        assert!(map.check_route(&robot, &[b])?.is_free());
        let blocked = map
            .check_route(&robot, &[a, b])?
            .blocked
            .ok_or("thin wall")?;
        assert_eq!(blocked.segment_index, 0);
        let reach = robot.half_extents_m()[0];
        assert!(
            (blocked.robot_centre_m[0] - (5.0 - reach)).abs() < 0.02,
            "{blocked:?}"
        );
    }
    Ok(())
}

#[test]
fn a_waypoint_inside_an_obstacle_is_blocked_where_it_stands() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    map.insert_box([-0.5, -0.5, 0.0], [0.5, 0.5, 2.0])?;
    let here = map.check_route(&capsule(), &[[0.0, 0.0, 1.0]])?;
    assert_eq!(
        here.blocked.map(|b| (b.segment_index, b.fraction)),
        Some((0, 0.0))
    );
    let leaving = map.check_route(&capsule(), &[[0.0, 0.0, 1.0], [5.0, 0.0, 1.0]])?;
    assert_eq!(leaving.blocked.map(|b| b.fraction), Some(0.0));
    assert!(map.check_route(&capsule(), &[[3.0, 0.0, 1.0]])?.is_free());
    Ok(())
}

#[test]
fn the_broad_phase_reads_only_the_voxels_near_the_route() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    // 100,000 voxels far from the route.
    map.insert_box([10.0, 10.0, 0.0], [20.0, 20.0, 8.0])?;
    assert_eq!(map.len(), 100_000);
    let route = [
        [-18.0, -10.0, 1.0],
        [15.0, -10.0, 1.0],
        [15.0, 5.0, 1.0],
        [-15.0, 5.0, 1.0],
    ];
    let check = map.check_route(&capsule(), &route)?;
    assert!(check.is_free());
    assert_eq!(check.stats.segments, 3);
    assert_eq!(check.stats.chunks_visited, 0);
    assert_eq!(check.stats.voxels_considered, 0);
    assert_eq!(check.stats.voxels_tested, 0);

    // A small obstacle on the route: only it is tested.
    map.insert_box([0.0, -10.2, 0.8], [0.4, -9.8, 1.2])?;
    let check = map.check_route(&capsule(), &route)?;
    assert_eq!(check.blocked.map(|b| b.segment_index), Some(0));
    assert!(check.stats.voxels_tested <= 8, "{:?}", check.stats);
    assert!(check.stats.voxels_considered <= 8, "{:?}", check.stats);
    Ok(())
}

#[test]
fn a_segment_from_far_outside_the_window_is_checked_precisely_inside_it() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    map.insert_box([5.0, -1.0, 0.0], [5.4, 1.0, 3.0])?;
    let blocked = map
        .check_route(&capsule(), &[[-1e7, 0.0, 1.0], [10.0, 0.0, 1.0]])?
        .blocked
        .ok_or("the box blocks it")?;
    assert!(
        (blocked.robot_centre_m[0] - 4.7).abs() < 0.01,
        "{blocked:?}"
    );
    assert!((blocked.contact_m[0] - 5.0).abs() < 0.01, "{blocked:?}");
    // Only the window's stretch is cut into pieces.
    let far = map.check_route(&capsule(), &[[-1e7, 50.0, 1.0], [1e7, 50.0, 1.0]])?;
    assert!(far.is_free());
    assert_eq!(far.stats.chunks_visited, 0);
    Ok(())
}

#[test]
fn bad_routes_and_shapes_are_typed_errors() {
    let map = map(0.2, 20.0, [0.0; 3]);
    assert_eq!(
        map.check_route(&capsule(), &[]),
        Err(GeometryError::EmptyRoute {
            field: "route_m".to_owned()
        })
    );
    assert_eq!(
        map.check_route(&capsule(), &[[0.0; 3], [1.0, 0.0, f64::NAN]]),
        Err(GeometryError::NotFinite {
            field: "route_m[1].z".to_owned()
        })
    );
    assert!(matches!(
        map.check_route(&capsule(), &[[0.0, -1e10, 0.0]]),
        Err(GeometryError::OutOfRange { field, .. }) if field == "route_m[0].y"
    ));
    assert!(matches!(
        Robot::capsule(1e30, 1e31),
        Err(GeometryError::OutOfRange { field, .. }) if field == "radius_m"
    ));
    assert!(matches!(
        Robot::capsule(0.0, 1.0),
        Err(GeometryError::NotPositive { field, .. }) if field == "radius_m"
    ));
    assert!(matches!(
        Robot::capsule(0.5, 0.8),
        Err(GeometryError::OutOfRange { field, .. }) if field == "height_m"
    ));
    assert!(matches!(
        Robot::cuboid([0.5, f64::NAN, 0.5]),
        Err(GeometryError::NotFinite { field }) if field == "half_extents_m.y"
    ));
    assert!(matches!(
        capsule().with_margin_m(-0.1),
        Err(GeometryError::OutOfRange { field, .. }) if field == "margin_m"
    ));
}
