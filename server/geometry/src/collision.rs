//! Collision checks of a route polyline with the robot's shape against the occupied voxels.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::chunk::{CHUNK_SHIFT, ChunkBits, VoxelRange, chunk_masks, chunk_voxels};
use crate::error::{AXES, GeometryError, Result, finite_point};
use crate::key::VoxelKey;
use crate::map::OccupancyMap;
use crate::robot::{ParryShape, Robot};
use crate::sweep::{self, Contact};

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
    /// Chunks (8 x 8 x 8 voxels) with occupied voxels under a segment's swept box that the
    /// broad phase read.
    pub chunks_visited: u64,
    /// Occupied voxels of those chunks whose voxels were listed (a chunk's are listed only
    /// when the robot could meet it before a contact already found).
    pub voxels_considered: u64,
    /// Voxels tested against the robot's shape (in closed form where it decides, else with
    /// parry): candidates the robot's swept box meets, until one is bounded later than a
    /// contact already found.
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
    /// The voxel ranges of the segment's pieces so far: a voxel in one was a candidate there.
    earlier: Vec<VoxelRange>,
    /// The current piece's occupied chunks, with their voxels in no earlier piece's range.
    chunks: Vec<(VoxelKey, ChunkBits)>,
    /// The current piece's candidates, lowest first.
    queue: BinaryHeap<Candidate>,
}

/// A candidate of a piece's narrow phase: a voxel, or a chunk whose voxels are not listed yet,
/// with a lower bound of the fraction of the motion at which the robot's bounding box meets it
/// and the lowest voxel key it stands for.
#[derive(Copy, Clone, Debug)]
struct Candidate {
    entry: f64,
    key: VoxelKey,
    /// The chunk's index in [`Scratch::chunks`]; `None` for a voxel.
    chunk: Option<usize>,
}

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    /// The heap pops the lowest entry, then the lowest key, chunks before voxels.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .entry
            .total_cmp(&self.entry)
            .then(other.key.cmp(&self.key))
            .then(self.chunk.is_some().cmp(&other.chunk.is_some()))
    }
}

/// How much a chunk's bounding box is grown beyond its voxels', metres, so that rounding never
/// makes it a tighter bound than theirs.
const CHUNK_BOUND_SLACK_M: f64 = 1e-6;

/// One segment clipped to the window and cut into pieces: what both the first-contact check and
/// the free-or-not check walk.
struct Sweep {
    from: [f64; 3],
    motion: [f64; 3],
    /// The clipped stretch, as fractions of the motion.
    t0: f64,
    t1: f64,
    /// The clipped start: the narrow phase runs relative to it, near the window, so a segment
    /// from far away keeps its precision.
    origin: [f64; 3],
    clipped_motion: [f64; 3],
    pieces: u64,
    reach: [f64; 3],
    resolution_m: f64,
}

impl Sweep {
    /// The voxels piece `piece`'s swept bounding box covers.
    fn piece_range(&self, piece: u64) -> VoxelRange {
        let (t0, t1, pieces) = (self.t0, self.t1, self.pieces as f64);
        let ta = t0 + (t1 - t0) * piece as f64 / pieces;
        let tb = t0 + (t1 - t0) * (piece + 1) as f64 / pieces;
        let (pa, pb) = (
            along(self.from, self.motion, ta),
            along(self.from, self.motion, tb),
        );
        let r = self.resolution_m;
        let mut range = VoxelRange {
            lo: [0; 3],
            hi: [0; 3],
        };
        for axis in 0..3 {
            // Clipped to the grown window, so these indices are bounded.
            range.lo[axis] = ((pa[axis].min(pb[axis]) - self.reach[axis]) / r).floor() as i32;
            range.hi[axis] = ((pa[axis].max(pb[axis]) + self.reach[axis]) / r).floor() as i32;
        }
        range
    }

    /// The fraction of the clipped motion at which a box of half size `half` around
    /// `centre_m`, grown by the robot's reach, first meets the robot's centre.
    fn entry(&self, centre_m: [f64; 3], half: [f64; 3]) -> Option<f64> {
        let grown = [0, 1, 2].map(|a| self.reach[a] + half[a]);
        box_entry(sub(centre_m, self.origin), self.clipped_motion, grown)
    }

    /// A lower bound of the clipped-motion fraction at which the robot first comes within its
    /// margin of the box of half sizes `half` around `centre_m`: its bounding box's entry, or
    /// the shape's own bound where that is tighter (a big robot's box meets a wall's face all
    /// at once, its shape one line of it); `None` if it never does.
    fn bound(&self, robot: &Robot, centre_m: [f64; 3], half: [f64; 3]) -> Option<f64> {
        let entry = self.entry(centre_m, half)?;
        let relative = sub(centre_m, self.origin);
        let margin = robot.margin_m();
        let shape = sweep::first_contact_bound(robot, self.clipped_motion, relative, half, margin)?;
        Some(entry.max(shape))
    }

    /// A clipped-motion fraction as a fraction of the whole segment.
    fn fraction(&self, entry: f64) -> f64 {
        self.t0 + entry * (self.t1 - self.t0)
    }
}

impl OccupancyMap {
    /// Checks the robot moving along `route_m` (waypoints in the map frame, metres; the robot's
    /// centre on each) against the occupied voxels, segment by segment, and returns the first
    /// blocked segment. A route of one waypoint is checked where it stands.
    ///
    /// The broad phase cuts each segment, clipped to the window, into pieces of one chunk's
    /// length and reads only the occupied chunks under each piece's swept box; the narrow phase
    /// takes chunks and then their voxels in the order the robot could first meet them (a
    /// bound from its bounding box, and for an upright capsule moving horizontally from its
    /// shape), sweeps the robot's parry shape against those voxel cubes, and stops once the
    /// next bound comes after the first contact found. A check so costs in proportion to the
    /// occupied chunks near the route and the voxels near its contact, whatever the map holds
    /// elsewhere and however large the robot or the obstacle ([`CheckStats`] shows it).
    /// Touching within the margin counts as blocked.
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
}

impl OccupancyMap {
    /// The segment from `from` to `to` clipped to where the robot's swept box can meet the
    /// window, and cut into pieces; `None` if it cannot.
    fn sweep(&self, robot: &Robot, from: [f64; 3], to: [f64; 3]) -> Option<Sweep> {
        let r = self.resolution_m();
        let reach = robot.reach_m();
        let motion = sub(to, from);
        let window = self.window();
        let grow = reach.map(|g| g + r);
        let lo = [0, 1, 2].map(|a| window.min_m[a] - grow[a]);
        let hi = [0, 1, 2].map(|a| window.max_m[a] + grow[a]);
        let (t0, t1) = clip(from, motion, lo, hi)?;
        // One chunk's length, or the robot's reach if longer: a piece's swept box is then at
        // most twice the robot's, and a segment across the window at most ~900 pieces.
        let piece_m = (r * 8.0).max(reach.iter().fold(0.0, |a: f64, b| a.max(*b)));
        let pieces = ((norm(motion) * (t1 - t0) / piece_m).ceil() as u64).max(1);
        Some(Sweep {
            from,
            motion,
            t0,
            t1,
            origin: along(from, motion, t0),
            clipped_motion: motion.map(|m| m * (t1 - t0)),
            pieces,
            reach,
            resolution_m: r,
        })
    }

    /// Lists in `scratch.chunks` the occupied chunks of `range` with their voxels that lie in
    /// no earlier piece's range, and records `range` as the latest piece's.
    fn collect_chunks(&self, range: VoxelRange, scratch: &mut Scratch, stats: &mut CheckStats) {
        let Scratch {
            earlier, chunks, ..
        } = scratch;
        chunks.clear();
        stats.chunks_visited += self.for_each_chunk_in(&range, |chunk, mut bits| {
            // Pieces follow the segment, so their ranges move one way along every axis: once an
            // earlier range misses this one, every range before it does too.
            for before in earlier.iter().rev() {
                if before.intersect(&range).is_none() {
                    break;
                }
                for (word, mask) in bits.iter_mut().zip(chunk_masks(chunk, before)) {
                    *word &= !mask;
                }
            }
            if bits.iter().any(|w| *w != 0) {
                chunks.push((chunk, bits));
            }
        });
        earlier.push(range);
    }

    /// The first contact of the robot moving from `from` to `to`, with `segment_index` 0.
    /// Coordinates must be finite.
    ///
    /// Per piece, candidates are taken lowest (entry, key) first from a heap that holds each
    /// occupied chunk until the robot's bounding box could meet it: a chunk's voxels are
    /// listed only when no contact already found comes before the chunk's own bound, so the
    /// cost follows the chunks near the route and the voxels near the contact, not the volume
    /// the robot's box sweeps (a big robot inside a big obstacle reads one chunk's voxels).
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
        let sweep = self.sweep(robot, from, to)?;
        scratch.earlier.clear();
        for piece in 0..sweep.pieces {
            let range = sweep.piece_range(piece);
            self.collect_chunks(range, scratch, stats);
            let best = self.first_contact_in_piece(robot, shape, &sweep, &range, scratch, stats);
            // A voxel first met in a later piece lies outside this piece's swept box, so the
            // robot can only reach it later than the contact found here.
            if best.is_some() {
                return best;
            }
        }
        None
    }

    /// The first contact among the collected chunks of the piece `range`: the lowest
    /// (fraction, voxel) that parry finds, candidates tested in (entry, key) order until one's
    /// bound comes after the contact found.
    fn first_contact_in_piece(
        &self,
        robot: &Robot,
        shape: &ParryShape,
        sweep: &Sweep,
        range: &VoxelRange,
        scratch: &mut Scratch,
        stats: &mut CheckStats,
    ) -> Option<Blocked> {
        let r = self.resolution_m();
        let half_voxel = r / 2.0;
        let margin = robot.margin_m();
        let Scratch { chunks, queue, .. } = scratch;
        queue.clear();
        for (index, (chunk, _)) in chunks.iter().enumerate() {
            let Some(inside) = chunk_voxels(*chunk).intersect(range) else {
                continue;
            };
            let lo = inside.lo.map(|v| f64::from(v) * r);
            let hi = inside.hi.map(|v| (f64::from(v) + 1.0) * r);
            let centre = [0, 1, 2].map(|a| (lo[a] + hi[a]) / 2.0);
            let half = [0, 1, 2].map(|a| (hi[a] - lo[a]) / 2.0 + CHUNK_BOUND_SLACK_M);
            if let Some(entry) = sweep.bound(robot, centre, half) {
                queue.push(Candidate {
                    entry,
                    key: VoxelKey::from_array(inside.lo),
                    chunk: Some(index),
                });
            }
        }
        let mut best: Option<Blocked> = None;
        while let Some(candidate) = queue.pop() {
            if let Some(b) = &best {
                let fraction = sweep.fraction(candidate.entry);
                if fraction > b.fraction || (fraction == b.fraction && candidate.key > b.voxel) {
                    break;
                }
            }
            if let Some(index) = candidate.chunk {
                let Some((chunk, bits)) = chunks.get(index) else {
                    continue;
                };
                for_each_set_bit(*chunk, bits, |voxel| {
                    stats.voxels_considered += 1;
                    let centre = self.voxel_centre_m(voxel);
                    if let Some(entry) = sweep.bound(robot, centre, [half_voxel; 3]) {
                        queue.push(Candidate {
                            entry,
                            key: voxel,
                            chunk: None,
                        });
                    }
                });
                continue;
            }
            let voxel = candidate.key;
            stats.voxels_tested += 1;
            let centre = sub(self.voxel_centre_m(voxel), sweep.origin);
            if sweep::contact(robot, sweep.clipped_motion, centre, half_voxel, margin)
                == Contact::Miss
            {
                continue;
            }
            let Some(hit) = shape.sweep(sweep.clipped_motion, centre, half_voxel, margin) else {
                continue;
            };
            let fraction = sweep.fraction(hit.fraction);
            let earlier = best.as_ref().is_none_or(|b| {
                fraction < b.fraction || (fraction == b.fraction && voxel < b.voxel)
            });
            if earlier {
                let centre = self.voxel_centre_m(voxel);
                best = Some(Blocked {
                    segment_index: 0,
                    fraction,
                    robot_centre_m: along(sweep.from, sweep.motion, fraction),
                    contact_m: [0, 1, 2].map(|a| centre[a] + hit.on_voxel_m[a]),
                    voxel,
                });
            }
        }
        best
    }

    /// Whether the robot moving from `from` to `to` keeps clear: the same answer as
    /// [`check_segment`](Self::check_segment) being `None`, without finding where it is first
    /// blocked, so any contact ends it and most are decided without parry
    /// ([`sweep::contact`]). The detour search asks only this.
    pub(crate) fn segment_is_free(
        &self,
        robot: &Robot,
        shape: &ParryShape,
        from: [f64; 3],
        to: [f64; 3],
        scratch: &mut Scratch,
        stats: &mut CheckStats,
    ) -> bool {
        stats.segments += 1;
        let Some(sweep) = self.sweep(robot, from, to) else {
            return true;
        };
        let r = self.resolution_m();
        let half_voxel = r / 2.0;
        let margin = robot.margin_m();
        scratch.earlier.clear();
        for piece in 0..sweep.pieces {
            let range = sweep.piece_range(piece);
            self.collect_chunks(range, scratch, stats);
            let mut blocked = false;
            for (chunk, bits) in &scratch.chunks {
                for_each_set_bit(*chunk, bits, |voxel| {
                    if blocked {
                        return;
                    }
                    stats.voxels_considered += 1;
                    let centre = self.voxel_centre_m(voxel);
                    if sweep.entry(centre, [half_voxel; 3]).is_none() {
                        return;
                    }
                    stats.voxels_tested += 1;
                    let centre = sub(centre, sweep.origin);
                    blocked = match sweep::contact(
                        robot,
                        sweep.clipped_motion,
                        centre,
                        half_voxel,
                        margin,
                    ) {
                        Contact::Hit => true,
                        Contact::Miss => false,
                        Contact::Unsure => shape
                            .sweep(sweep.clipped_motion, centre, half_voxel, margin)
                            .is_some(),
                    };
                });
                if blocked {
                    return false;
                }
            }
        }
        true
    }
}

/// Calls `visit` with every voxel whose bit is set in `bits` of `chunk`.
fn for_each_set_bit(chunk: VoxelKey, bits: &ChunkBits, mut visit: impl FnMut(VoxelKey)) {
    let base = chunk.to_array().map(|c| c << CHUNK_SHIFT);
    for (z, word) in (0_i32..).zip(bits) {
        let mut set = *word;
        while set != 0 {
            let bit = set.trailing_zeros() as i32;
            set &= set - 1;
            visit(VoxelKey::new(
                base[0] + (bit & 7),
                base[1] + (bit >> 3),
                base[2] + z,
            ));
        }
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
pub(crate) fn box_entry(target: [f64; 3], motion: [f64; 3], half: [f64; 3]) -> Option<f64> {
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
