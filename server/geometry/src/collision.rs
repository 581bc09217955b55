//! Collision checks of a route polyline with the robot's shape against the occupied voxels.

use crate::error::{AXES, GeometryError, Result, finite_point};
use crate::key::{KeySet, VoxelKey};
use crate::map::{OccupancyMap, VoxelRange};
use crate::robot::{ParryShape, Robot};

/// The farthest a waypoint may be from the origin, metres: f64 keeps sub-micrometre precision
/// there.
const MAX_COORDINATE_M: f64 = 1e9;

/// Where a route is first blocked.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Blocked {
    /// The first blocked segment: from `route_m[segment_index]` to
    /// `route_m[segment_index + 1]` (0 for a route of one waypoint, checked where it stands).
    pub segment_index: usize,
    /// How far along that segment the robot first touches an occupied voxel (comes within the
    /// margin), from 0 (at its start) to 1 (at its end).
    pub fraction: f64,
    /// The robot's centre at that moment, metres.
    pub robot_centre_m: [f64; 3],
    /// The point of the blocking voxel the robot touches, metres.
    pub contact_m: [f64; 3],
    /// The blocking voxel (the lowest key among those touched first).
    pub voxel: VoxelKey,
}

/// What a check touched: the evidence that its cost follows the voxels near the route.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct CheckStats {
    /// Segments checked (up to and including the blocked one).
    pub segments: u64,
    /// Occupied chunks (8 x 8 x 8 voxels) the broad phase read.
    pub chunks_visited: u64,
    /// Occupied voxels inside a segment's swept box (the broad phase's candidates).
    pub voxels_considered: u64,
    /// Voxels tested with parry: candidates that the robot's swept bounding box meets, in the
    /// order it meets them, until one is met later than a contact already found.
    pub voxels_tested: u64,
}

/// The result of [`OccupancyMap::check_route`].
#[derive(Clone, Debug, PartialEq)]
pub struct RouteCheck {
    /// Where the route is first blocked; `None` if it is free.
    pub blocked: Option<Blocked>,
    /// What the check touched.
    pub stats: CheckStats,
}

impl RouteCheck {
    /// Whether the route is free.
    pub fn is_free(&self) -> bool {
        self.blocked.is_none()
    }
}

/// Reusable buffers of segment checks.
#[derive(Default)]
pub(crate) struct Scratch {
    seen: KeySet<VoxelKey>,
    candidates: Vec<(f64, VoxelKey)>,
}

impl OccupancyMap {
    /// Checks the robot moving along `route_m` (waypoints in the map frame, metres; the robot's
    /// centre on each) against the occupied voxels, segment by segment, and returns the first
    /// blocked segment. A route of one waypoint is checked where it stands.
    ///
    /// The broad phase cuts each segment, clipped to the window, into pieces of one chunk's
    /// length and reads only the occupied chunks under each piece's swept box; the narrow phase
    /// sweeps the robot's parry shape against the voxel cubes its swept bounding box meets, in
    /// the order it meets them, and stops at the first contact. A check so costs in proportion
    /// to the occupied voxels near the route, whatever the map holds elsewhere ([`CheckStats`]
    /// shows it). Touching within the margin counts as blocked.
    ///
    /// # Errors
    ///
    /// [`GeometryError::EmptyRoute`] for no waypoints, [`GeometryError::NotFinite`] naming the
    /// first bad coordinate (`route_m[2].z`), [`GeometryError::OutOfRange`] for one farther than
    /// 1e9 m from the origin.
    pub fn check_route(&self, robot: &Robot, route_m: &[[f64; 3]]) -> Result<RouteCheck> {
        if route_m.is_empty() {
            return Err(GeometryError::EmptyRoute {
                field: "route_m".to_owned(),
            });
        }
        for (index, point) in route_m.iter().enumerate() {
            finite_point(*point, || format!("route_m[{index}]"))?;
            for (axis, value) in AXES.iter().zip(point) {
                if value.abs() > MAX_COORDINATE_M {
                    return Err(GeometryError::OutOfRange {
                        field: format!("route_m[{index}].{axis}"),
                        value: *value,
                        reason: "farther than 1e9 m from the origin",
                    });
                }
            }
        }
        let shape = robot.parry();
        let mut scratch = Scratch::default();
        let mut stats = CheckStats::default();
        let segments: Vec<([f64; 3], [f64; 3])> = match route_m {
            [only] => vec![(*only, *only)],
            _ => route_m
                .windows(2)
                .filter_map(|w| Some((*w.first()?, *w.get(1)?)))
                .collect(),
        };
        for (segment_index, (from, to)) in segments.into_iter().enumerate() {
            let hit = self.check_segment(robot, &shape, from, to, &mut scratch, &mut stats);
            if let Some(hit) = hit {
                return Ok(RouteCheck {
                    blocked: Some(Blocked {
                        segment_index,
                        ..hit
                    }),
                    stats,
                });
            }
        }
        Ok(RouteCheck {
            blocked: None,
            stats,
        })
    }

    /// The first contact of the robot moving from `from` to `to`, with `segment_index` 0.
    /// Coordinates must be finite.
    pub(crate) fn check_segment(
        &self,
        robot: &Robot,
        shape: &ParryShape,
        from: [f64; 3],
        to: [f64; 3],
        scratch: &mut Scratch,
        stats: &mut CheckStats,
    ) -> Option<Blocked> {
        stats.segments += 1;
        let r = self.resolution_m();
        let reach = robot.reach_m();
        let margin = robot.margin_m();
        let half_voxel = r / 2.0;
        let motion = sub(to, from);
        let length = norm(motion);
        // The segment's points whose swept box can meet the window.
        let window = self.window();
        let grow = reach.map(|g| g + r);
        let lo = [0, 1, 2].map(|a| window.min_m[a] - grow[a]);
        let hi = [0, 1, 2].map(|a| window.max_m[a] + grow[a]);
        let (t0, t1) = clip(from, motion, lo, hi)?;
        // The narrow phase runs relative to the clipped start, which is near the window, so a
        // segment from far away keeps its precision.
        let origin = along(from, motion, t0);
        let clipped_motion = motion.map(|m| m * (t1 - t0));

        // One chunk's length, or the robot's reach if longer: a piece's swept box is then at
        // most twice the robot's, and a segment across the window at most ~900 pieces.
        let piece_m = (r * 8.0).max(reach.iter().fold(0.0, |a: f64, b| a.max(*b)));
        let pieces = ((length * (t1 - t0) / piece_m).ceil() as u64).max(1);
        scratch.seen.clear();
        let mut best: Option<Blocked> = None;
        for piece in 0..pieces {
            let ta = t0 + (t1 - t0) * piece as f64 / pieces as f64;
            let tb = t0 + (t1 - t0) * (piece + 1) as f64 / pieces as f64;
            let (pa, pb) = (along(from, motion, ta), along(from, motion, tb));
            let mut range = VoxelRange {
                lo: [0; 3],
                hi: [0; 3],
            };
            for axis in 0..3 {
                // Clipped to the grown window above, so these indices are bounded.
                range.lo[axis] = ((pa[axis].min(pb[axis]) - reach[axis]) / r).floor() as i32;
                range.hi[axis] = ((pa[axis].max(pb[axis]) + reach[axis]) / r).floor() as i32;
            }
            // Candidates with the time the robot's bounding box first meets them: a lower bound
            // of the time the shape does.
            scratch.candidates.clear();
            let chunks = self.for_each_occupied_in(&range, |voxel| {
                if !scratch.seen.insert(voxel) {
                    return;
                }
                stats.voxels_considered += 1;
                let centre = self.voxel_centre_m(voxel);
                let grown = reach.map(|g| g + half_voxel);
                if let Some(entry) = box_entry(sub(centre, origin), clipped_motion, grown) {
                    scratch.candidates.push((entry, voxel));
                }
            });
            stats.chunks_visited += chunks;
            scratch
                .candidates
                .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for &(entry, voxel) in &scratch.candidates {
                if best
                    .as_ref()
                    .is_some_and(|b| t0 + entry * (t1 - t0) > b.fraction)
                {
                    break;
                }
                stats.voxels_tested += 1;
                let centre = self.voxel_centre_m(voxel);
                let Some(hit) =
                    shape.sweep(clipped_motion, sub(centre, origin), half_voxel, margin)
                else {
                    continue;
                };
                let fraction = t0 + hit.fraction * (t1 - t0);
                let earlier = best.as_ref().is_none_or(|b| {
                    fraction < b.fraction || (fraction == b.fraction && voxel < b.voxel)
                });
                if earlier {
                    best = Some(Blocked {
                        segment_index: 0,
                        fraction,
                        robot_centre_m: along(from, motion, fraction),
                        contact_m: [0, 1, 2].map(|a| centre[a] + hit.on_voxel_m[a]),
                        voxel,
                    });
                }
            }
            // A voxel first met in a later piece lies outside this piece's swept box, so the
            // robot can only reach it later than the contact found here.
            if best.is_some() {
                break;
            }
        }
        best
    }
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

pub(crate) fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm(sub(a, b))
}

fn along(from: [f64; 3], motion: [f64; 3], t: f64) -> [f64; 3] {
    [0, 1, 2].map(|a| from[a] + motion[a] * t)
}

/// The first fraction of `motion` (from the origin) at which a box of half size `half`,
/// moving, overlaps the point `target` (a box of half size `half` around the moving centre
/// meets it), if it does within `[0, 1]`; touching counts.
fn box_entry(target: [f64; 3], motion: [f64; 3], half: [f64; 3]) -> Option<f64> {
    let (mut enter, mut leave) = (0.0_f64, 1.0_f64);
    for axis in 0..3 {
        let (d, m, h) = (target[axis], motion[axis], half[axis] + 1e-9);
        if m == 0.0 {
            if d.abs() > h {
                return None;
            }
            continue;
        }
        let (mut a, mut b) = ((d - h) / m, (d + h) / m);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        enter = enter.max(a);
        leave = leave.min(b);
        if enter > leave {
            return None;
        }
    }
    Some(enter)
}

/// The parameter interval of `from + t * motion`, `t` in `[0, 1]`, inside the box `[lo, hi]`
/// (Liang-Barsky), if any.
fn clip(from: [f64; 3], motion: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for axis in 0..3 {
        let (p, d) = (from[axis], motion[axis]);
        if d == 0.0 {
            if p < lo[axis] || p > hi[axis] {
                return None;
            }
            continue;
        }
        let (mut ta, mut tb) = ((lo[axis] - p) / d, (hi[axis] - p) / d);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1))
}
