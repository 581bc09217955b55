//! Scenes shared by the tests.

use spade_geometry::{Bounds, MapConfig, OccupancyMap, SearchOptions};

/// A map of `resolution_m` whose window reaches `half_m` from `centre_m` on every axis.
pub fn map(resolution_m: f64, half_m: f64, centre_m: [f64; 3]) -> OccupancyMap {
    let config = MapConfig {
        resolution_m,
        half_extents_m: [half_m; 3],
        ..MapConfig::default()
    };
    match OccupancyMap::new(config, centre_m) {
        Ok(map) => map,
        Err(error) => panic!("test map: {error}"),
    }
}

/// Search options that keep the robot's centre at height `z_m` (one lattice layer).
pub fn planar(map: &OccupancyMap, z_m: f64) -> SearchOptions {
    let mut bounds = map.window();
    bounds.min_m[2] = z_m;
    bounds.max_m[2] = z_m;
    SearchOptions {
        bounds_m: Some(bounds),
        ..SearchOptions::default()
    }
}

/// A wall 0.4 m thick at `x_m` from z 0 to 3 m across the whole window in y, except for the
/// gap `[gap.0, gap.1]` in y if given.
pub fn wall(map: &mut OccupancyMap, x_m: f64, gap: Option<(f64, f64)>) {
    let window = map.window();
    let (y_lo, y_hi) = (window.min_m[1] - 1.0, window.max_m[1] + 1.0);
    let mut spans = Vec::new();
    match gap {
        Some((a, b)) => {
            spans.push((y_lo, a));
            spans.push((b, y_hi));
        }
        None => spans.push((y_lo, y_hi)),
    }
    for (a, b) in spans {
        if let Err(error) = map.insert_box([x_m, a, 0.0], [x_m + 0.4, b, 3.0]) {
            panic!("wall: {error}");
        }
    }
}

/// Whether every point lies in `bounds` (within a micrometre).
pub fn inside(bounds: &Bounds, points: &[[f64; 3]]) -> bool {
    points.iter().all(|p| bounds.contains(*p, 1e-6))
}
