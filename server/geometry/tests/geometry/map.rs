//! Occupancy map updates: boxes, clouds, clears, recentring, and refused input.

use spade_geometry::{GeometryError, MapConfig, OccupancyMap, VoxelKey};

use crate::support::map;

type TestResult = Result<(), Box<dyn std::error::Error>>;

#[test]
fn a_box_fills_the_voxels_it_overlaps_and_not_those_it_only_touches() -> TestResult {
    let mut map = map(0.2, 5.0, [0.0; 3]);
    // [0, 1] m on each axis is exactly 5 voxels of 0.2 m: the face at 1.0 m fills nothing more.
    let stats = map.insert_box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])?;
    assert_eq!(stats.voxels_changed, 125);
    assert_eq!(map.len(), 125);
    assert!(map.is_occupied(VoxelKey::new(0, 0, 0)));
    assert!(map.is_occupied(VoxelKey::new(4, 4, 4)));
    assert!(!map.is_occupied(VoxelKey::new(5, 4, 4)));
    assert!(!map.is_occupied(VoxelKey::new(-1, 0, 0)));
    // Filling it again changes nothing.
    assert_eq!(map.insert_box([0.0; 3], [1.0; 3])?.voxels_changed, 0);
    // A flat box fills the one layer holding it.
    let flat = map.insert_box([2.0, 0.0, 0.05], [2.1, 0.1, 0.05])?;
    assert_eq!(flat.voxels_changed, 1);
    assert!(map.is_occupied(VoxelKey::new(10, 0, 0)));
    Ok(())
}

#[test]
fn a_box_is_clipped_to_the_window() -> TestResult {
    let mut map = map(0.5, 2.0, [0.0; 3]);
    // The window is [-2, 2) m: 8 voxels per axis.
    let stats = map.insert_box([-100.0, -0.1, -0.1], [100.0, 0.1, 0.1])?;
    assert_eq!(stats.voxels_changed, 8 * 2 * 2);
    let outside = map.insert_box([10.0, 10.0, 10.0], [11.0, 11.0, 11.0])?;
    assert_eq!(outside.voxels_changed, 0);
    assert_eq!(outside.outside_window, 1);
    // A box only touching the window's face fills nothing.
    assert_eq!(
        map.insert_box([2.0, 0.0, 0.0], [3.0, 1.0, 1.0])?
            .voxels_changed,
        0
    );
    assert_eq!(
        map.insert_box([-3.0, 0.0, 0.0], [-2.0, 1.0, 1.0])?
            .voxels_changed,
        0
    );
    Ok(())
}

#[test]
fn a_point_cloud_marks_one_voxel_per_point_and_ignores_points_outside() -> TestResult {
    let mut map = map(0.2, 5.0, [0.0; 3]);
    let cloud = [
        [0.05, 0.05, 0.05],
        [0.15, 0.1, 0.19], // the same voxel
        [-0.05, 0.0, 0.0],
        [9.0, 0.0, 0.0], // outside
    ];
    let stats = map.insert_points(&cloud)?;
    assert_eq!(stats.voxels_changed, 2);
    assert_eq!(stats.outside_window, 1);
    assert_eq!(
        map.voxels(),
        vec![VoxelKey::new(-1, 0, 0), VoxelKey::new(0, 0, 0)]
    );
    Ok(())
}

#[test]
fn clear_box_frees_exactly_its_voxels_and_clear_all_frees_everything() -> TestResult {
    let mut map = map(0.2, 5.0, [0.0; 3]);
    map.insert_box([0.0; 3], [2.0, 2.0, 2.0])?;
    assert_eq!(map.len(), 1000);
    let cleared = map.clear_box([0.0; 3], [1.0, 2.0, 2.0])?;
    assert_eq!(cleared.voxels_changed, 500);
    assert_eq!(map.len(), 500);
    assert!(!map.is_occupied(VoxelKey::new(4, 0, 0)));
    assert!(map.is_occupied(VoxelKey::new(5, 0, 0)));
    // A huge clear costs in proportion to the chunks, and clears the rest.
    let rest = map.clear_box([-1e300; 3], [1e300; 3])?;
    assert_eq!(rest.voxels_changed, 500);
    assert!(map.is_empty());
    map.insert_points(&[[1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]])?;
    assert_eq!(map.clear_all().voxels_changed, 2);
    assert!(map.is_empty());
    assert!(map.voxels().is_empty());
    Ok(())
}

#[test]
fn recentring_drops_the_voxels_that_leave_the_window() -> TestResult {
    let mut map = map(0.2, 20.0, [0.0; 3]);
    map.insert_points(&[[1.0, 0.0, 0.0], [15.0, 0.0, 0.0], [-19.0, 5.0, 0.0]])?;
    // A box across x = 10 m, the new window's lower edge.
    map.insert_box([9.0, 0.0, 0.0], [11.0, 0.2, 0.2])?;
    assert_eq!(map.len(), 3 + 10);
    let dropped = map.recentre([30.0, 0.0, 0.0])?;
    assert_eq!(map.window().min_m[0], 10.0);
    // The two near the origin, and the box's half below x = 10 m.
    assert_eq!(dropped, 2 + 5);
    assert_eq!(map.len(), 1 + 5);
    assert!(map.is_occupied(map.voxel_at([15.0, 0.0, 0.0])?));
    assert!(!map.is_occupied(map.voxel_at([1.0, 0.0, 0.0])?));
    assert!(map.is_occupied(map.voxel_at([10.1, 0.1, 0.1])?));
    assert!(!map.is_occupied(map.voxel_at([9.9, 0.1, 0.1])?));
    // Far away drops the rest, and coming back does not bring anything back.
    assert_eq!(map.recentre([60.0, 0.0, 0.0])?, 6);
    assert_eq!(map.recentre([30.0, 0.0, 0.0])?, 0);
    assert!(map.is_empty());
    Ok(())
}

#[test]
fn bad_input_is_a_typed_error_naming_the_field() -> TestResult {
    let mut map = map(0.2, 5.0, [0.0; 3]);
    let nan = f64::NAN;
    assert_eq!(
        map.insert_points(&[[0.0; 3], [0.0, nan, 0.0]]),
        Err(GeometryError::NotFinite {
            field: "points_m[1].y".to_owned()
        })
    );
    // All or nothing: the good point before the bad one was not applied.
    assert!(map.is_empty());
    assert_eq!(
        map.insert_box([0.0, 1.0, 0.0], [1.0, 0.5, 1.0]),
        Err(GeometryError::InvertedBox {
            field: "max_m.y".to_owned(),
            min_m: 1.0,
            max_m: 0.5
        })
    );
    assert_eq!(
        map.clear_box([0.0, 0.0, f64::INFINITY], [1.0; 3]),
        Err(GeometryError::NotFinite {
            field: "min_m.z".to_owned()
        })
    );
    assert_eq!(
        map.recentre([nan, 0.0, 0.0]),
        Err(GeometryError::NotFinite {
            field: "centre_m.x".to_owned()
        })
    );
    assert_eq!(map.centre_m(), [0.0; 3]);

    let with = |resolution_m: f64, half_m: f64| MapConfig {
        resolution_m,
        half_extents_m: [half_m; 3],
        ..MapConfig::default()
    };
    assert!(matches!(
        OccupancyMap::new(with(0.0, 5.0), [0.0; 3]),
        Err(GeometryError::NotPositive { field, .. }) if field == "config.resolution_m"
    ));
    assert!(matches!(
        OccupancyMap::new(with(-0.2, 5.0), [0.0; 3]),
        Err(GeometryError::NotPositive { field, .. }) if field == "config.resolution_m"
    ));
    assert!(matches!(
        OccupancyMap::new(with(nan, 5.0), [0.0; 3]),
        Err(GeometryError::NotFinite { field }) if field == "config.resolution_m"
    ));
    assert!(matches!(
        OccupancyMap::new(with(0.2, 1e6), [0.0; 3]),
        Err(GeometryError::OutOfRange { field, .. }) if field == "config.half_extents_m.x"
    ));
    assert!(matches!(
        OccupancyMap::new(with(0.2, 5.0), [0.0, 1e12, 0.0]),
        Err(GeometryError::OutOfRange { field, .. }) if field == "centre_m.y"
    ));
    Ok(())
}

#[test]
fn a_box_of_absurdly_many_voxels_is_refused_before_anything_is_allocated() -> TestResult {
    let config = MapConfig {
        resolution_m: 0.05,
        half_extents_m: [100.0; 3],
        max_voxels_per_update: 1_000_000,
    };
    let mut map = OccupancyMap::new(config, [0.0; 3])?;
    // The whole window: 4000^3 voxels.
    let refused = map.insert_box([-1e300; 3], [1e300; 3]);
    assert!(matches!(
        refused,
        Err(GeometryError::TooManyVoxels { ref field, voxels, limit: 1_000_000 })
            if field == "box" && voxels == 4000_u64.pow(3)
    ));
    assert!(map.is_empty());
    // Within the limit it goes in.
    assert_eq!(
        map.insert_box([0.0; 3], [5.0, 5.0, 5.0])?.voxels_changed,
        1_000_000
    );
    Ok(())
}

#[test]
fn the_map_can_be_shared_between_threads() {
    // The detour search's setup cache is process-wide, not in the map: the map stays plain
    // data, `Send` and `Sync`, and searches on one map from several threads share the cache.
    fn send_sync<T: Send + Sync>() {}
    send_sync::<OccupancyMap>();
    send_sync::<spade_geometry::DetourOutcome>();
}
