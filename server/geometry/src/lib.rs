//! SPADE's local geometric layer (DESIGN.md, planner step 7): the occupancy map around the
//! robot, the collision check of a route with the robot's shape, and the local detour search.
//!
//! Pure: no I/O, no async. parry (its f64 build, `parry3d-f64`, over nalgebra) does the shape
//! queries: its f32 build misjudges near-tangent contacts by millimetres.
//!
//! * [`OccupancyMap`]: sparse voxels (8 x 8 x 8 chunks of bits in a hash map) at a configurable
//!   resolution, inside a window that follows the robot ([`OccupancyMap::recentre`] drops what
//!   leaves it). Updated from point clouds, boxes and clears.
//! * [`OccupancyMap::check_route`]: the robot ([`Robot`]: an upright capsule or an axis-aligned
//!   box, plus a margin) swept along a polyline; the first blocked segment and where. The broad
//!   phase reads only the chunks under each segment's swept box, and lists a chunk's voxels
//!   only when the robot could meet it before a contact already found, so the cost follows the
//!   chunks near the route ([`CheckStats`]); closed-form distances decide most voxels, parry
//!   the rest.
//! * [`OccupancyMap::find_detour`]: A* in the window (6- or 26-connected, Euclidean heuristic,
//!   bounded expansions) with exact clearance for the robot's shape, then line-of-sight
//!   smoothing verified by the check. No way around is a [`NoDetourReason`], not an error.
//!   Timings of both: `cargo bench -p spade-geometry --bench detour`.
//!
//! Coordinates are metres in the map frame, z up; a waypoint is the robot shape's centre.
//!
//! ```
//! use spade_geometry::{MapConfig, OccupancyMap, Robot, SearchOptions};
//!
//! let config = MapConfig { resolution_m: 0.2, ..MapConfig::default() };
//! let mut map = OccupancyMap::new(config, [0.0, 0.0, 1.0])?;
//! // A wall across x = 2 m, from y = -6 m to 6 m, but for a 2 m gap at y in [2, 4].
//! map.insert_box([2.0, -6.0, 0.0], [2.4, 2.0, 3.0])?;
//! map.insert_box([2.0, 4.0, 0.0], [2.4, 6.0, 3.0])?;
//!
//! let robot = Robot::capsule(0.3, 1.2)?;
//! let route = [[0.0, 0.0, 1.0], [4.0, 0.0, 1.0]];
//! let check = map.check_route(&robot, &route)?;
//! let blocked = check.blocked.ok_or("the wall should block the route")?;
//! assert_eq!(blocked.segment_index, 0);
//!
//! // Around through the gap, keeping to the start's height.
//! let mut options = SearchOptions::default();
//! let mut bounds = map.window();
//! bounds.min_m[2] = 1.0;
//! bounds.max_m[2] = 1.0;
//! options.bounds_m = Some(bounds);
//! let outcome = map.find_detour(&robot, route[0], route[1], &options)?;
//! let detour = outcome.found().ok_or("the gap should let the robot through")?;
//! assert!(map.check_route(&robot, &detour.waypoints_m)?.is_free());
//! assert!(detour.waypoints_m.iter().any(|p| p[1] > 2.0));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod chunk;
mod collision;
mod error;
mod key;
mod map;
mod robot;
mod search;
mod sweep;

pub use collision::{Blocked, CheckStats, RouteCheck};
pub use error::{GeometryError, Result};
pub use key::VoxelKey;
pub use map::{Bounds, MAX_WINDOW_VOXELS_PER_AXIS, MapConfig, OccupancyMap, UpdateStats};
pub use robot::{MAX_ROBOT_EXTENT_M, Robot, RobotShape};
pub use search::{
    Connectivity, Detour, DetourOutcome, MAX_STENCIL_VOXELS, NoDetour, NoDetourReason,
    SearchOptions, SearchStats,
};
