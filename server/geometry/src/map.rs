//! The local occupancy map: sparse voxels in a window that follows the robot.

use crate::chunk::{
    ChunkBits, VoxelRange, bit_of, chunk_masks, chunk_of, chunk_voxels, for_each_index,
    push_set_bits,
};
use crate::error::{AXES, GeometryError, Result, finite_box, finite_point, positive};
use crate::key::{KeyMap, VoxelKey};

/// The largest voxel index magnitude the window may reach: far from `i32::MAX`, so that
/// offsets by a robot stencil or a search lattice never overflow.
const MAX_INDEX: f64 = (1 << 28) as f64;
/// The most voxels along one axis of the window. Bounds every loop over the window (a route's
/// broad phase clipped to it, a clear of a huge box).
pub const MAX_WINDOW_VOXELS_PER_AXIS: u64 = 4096;

/// How near a voxel face, in voxels, a box corner counts as on it.
const FACE_TOLERANCE: f64 = 1e-9;

/// The last chunk a run of lookups read, and its bits (`None`: nothing occupied in it), for
/// [`OccupancyMap::is_occupied_cached`].
pub(crate) type ChunkCache = Option<(VoxelKey, Option<ChunkBits>)>;

/// How the map is laid out.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct MapConfig {
    /// Voxel edge, metres. Default 0.2 m: a street-level robot's obstacles (parked cars, doors,
    /// kerbs) are decimetres or larger, and a 40 m window is then 200 voxels across.
    pub resolution_m: f64,
    /// Half the window's size along x, y and z, metres, centred on the robot. Default 20 m on
    /// every axis (a 40 m cube).
    pub half_extents_m: [f64; 3],
    /// The most voxels one box update may fill. Default 2^24.
    pub max_voxels_per_update: u64,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            resolution_m: 0.2,
            half_extents_m: [20.0; 3],
            max_voxels_per_update: 1 << 24,
        }
    }
}

/// An axis-aligned box in the map frame, metres.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Bounds {
    /// Minimum corner, metres.
    pub min_m: [f64; 3],
    /// Maximum corner, metres.
    pub max_m: [f64; 3],
}

impl Bounds {
    /// Whether `point_m` lies inside (boundary included, within `tolerance_m`).
    pub fn contains(&self, point_m: [f64; 3], tolerance_m: f64) -> bool {
        (0..3).all(|axis| {
            point_m[axis] >= self.min_m[axis] - tolerance_m
                && point_m[axis] <= self.max_m[axis] + tolerance_m
        })
    }

    /// The overlap of two boxes, if they overlap.
    pub fn intersection(&self, other: &Bounds) -> Option<Bounds> {
        let mut out = *self;
        for axis in 0..3 {
            out.min_m[axis] = self.min_m[axis].max(other.min_m[axis]);
            out.max_m[axis] = self.max_m[axis].min(other.max_m[axis]);
            if out.min_m[axis] > out.max_m[axis] {
                return None;
            }
        }
        Some(out)
    }
}

/// What an update changed.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct UpdateStats {
    /// Voxels that changed state (became occupied, or became free).
    pub voxels_changed: u64,
    /// Points, or boxes, that lay wholly outside the window and were ignored.
    pub outside_window: u64,
}

/// The local occupancy map: the occupied voxels within a window around the robot.
///
/// Voxels are kept sparse, in 8 x 8 x 8 chunks of bits in a hash map, so memory and the cost of
/// every query follow the occupied space, not the window's volume. Updates outside the window
/// are ignored; [`recentre`](Self::recentre) moves the window and drops what falls out of it.
/// Unknown space (never reported, or outside the window) counts as free.
#[derive(Clone, Debug)]
pub struct OccupancyMap {
    config: MapConfig,
    centre_m: [f64; 3],
    window: VoxelRange,
    chunks: KeyMap<VoxelKey, ChunkBits>,
    occupied: u64,
}

impl OccupancyMap {
    /// An empty map whose window is centred on `centre_m` (map frame, metres).
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotFinite`] or [`GeometryError::NotPositive`] for a bad resolution,
    /// half extent or centre; [`GeometryError::OutOfRange`] if the window would be more than
    /// [`MAX_WINDOW_VOXELS_PER_AXIS`] voxels across or so far out that its indices overflow.
    pub fn new(config: MapConfig, centre_m: [f64; 3]) -> Result<Self> {
        positive(config.resolution_m, || "config.resolution_m".to_owned())?;
        for (axis, half) in AXES.iter().zip(config.half_extents_m) {
            positive(half, || format!("config.half_extents_m.{axis}"))?;
            let across = 2.0 * half / config.resolution_m;
            if across > MAX_WINDOW_VOXELS_PER_AXIS as f64 {
                return Err(GeometryError::OutOfRange {
                    field: format!("config.half_extents_m.{axis}"),
                    value: half,
                    reason: "the window may be at most 4096 voxels across",
                });
            }
        }
        let window = window_range(&config, centre_m)?;
        Ok(Self {
            config,
            centre_m,
            window,
            chunks: KeyMap::default(),
            occupied: 0,
        })
    }

    /// The map's configuration.
    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// Voxel edge, metres.
    pub fn resolution_m(&self) -> f64 {
        self.config.resolution_m
    }

    /// Where the window is centred, metres.
    pub fn centre_m(&self) -> [f64; 3] {
        self.centre_m
    }

    /// The window, metres: the voxels whose index lies in
    /// [`window_voxels`](Self::window_voxels), edge to edge.
    pub fn window(&self) -> Bounds {
        let r = self.config.resolution_m;
        Bounds {
            min_m: self.window.lo.map(|v| f64::from(v) * r),
            max_m: self.window.hi.map(|v| (f64::from(v) + 1.0) * r),
        }
    }

    /// The window's lowest and highest voxel, inclusive.
    pub fn window_voxels(&self) -> (VoxelKey, VoxelKey) {
        (
            VoxelKey::from_array(self.window.lo),
            VoxelKey::from_array(self.window.hi),
        )
    }

    /// How many voxels are occupied.
    pub fn len(&self) -> u64 {
        self.occupied
    }

    /// Whether no voxel is occupied.
    pub fn is_empty(&self) -> bool {
        self.occupied == 0
    }

    /// The voxel holding `point_m`, whether or not it is in the window.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotFinite`] for a NaN or infinite coordinate,
    /// [`GeometryError::OutOfRange`] for one too far out to index.
    pub fn voxel_at(&self, point_m: [f64; 3]) -> Result<VoxelKey> {
        finite_point(point_m, || "point_m".to_owned())?;
        let mut index = [0_i32; 3];
        for axis in 0..3 {
            index[axis] = index_of(point_m[axis], self.config.resolution_m, || {
                format!("point_m.{}", AXES[axis])
            })?;
        }
        Ok(VoxelKey::from_array(index))
    }

    /// The centre of `voxel`, metres.
    pub fn voxel_centre_m(&self, voxel: VoxelKey) -> [f64; 3] {
        let r = self.config.resolution_m;
        voxel.to_array().map(|v| (f64::from(v) + 0.5) * r)
    }

    /// Whether `voxel` is occupied (false outside the window).
    pub fn is_occupied(&self, voxel: VoxelKey) -> bool {
        let chunk = chunk_of(voxel);
        let Some(bits) = self.chunks.get(&chunk) else {
            return false;
        };
        let (word, bit) = bit_of(voxel);
        bits.get(word).is_some_and(|w| w & (1 << bit) != 0)
    }

    /// Every occupied voxel, sorted.
    pub fn voxels(&self) -> Vec<VoxelKey> {
        let mut out = Vec::with_capacity(usize::try_from(self.occupied).unwrap_or(0));
        for (chunk, bits) in &self.chunks {
            push_set_bits(*chunk, bits, &mut out);
        }
        out.sort_unstable();
        out
    }

    /// Marks the voxel of every point occupied. Points outside the window are ignored and
    /// counted. Either every point is applied or, on an error, none.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotFinite`] naming the first bad coordinate (`points_m[3].y`).
    pub fn insert_points(&mut self, points_m: &[[f64; 3]]) -> Result<UpdateStats> {
        for (index, point) in points_m.iter().enumerate() {
            finite_point(*point, || format!("points_m[{index}]"))?;
        }
        let window = self.window();
        let mut stats = UpdateStats::default();
        for point in points_m {
            // Inside the metric window the index is bounded; the range check catches the
            // rounding at its far edge.
            if !window.contains(*point, 0.0) {
                stats.outside_window += 1;
                continue;
            }
            let r = self.config.resolution_m;
            let voxel = VoxelKey::from_array(point.map(|p| (p / r).floor() as i32));
            if !self.window.contains(voxel) {
                stats.outside_window += 1;
                continue;
            }
            if self.set(voxel) {
                stats.voxels_changed += 1;
            }
        }
        Ok(stats)
    }

    /// Marks every voxel that overlaps the box `[min_m, max_m]` occupied (a box that only
    /// touches a voxel's face does not fill it), within the window.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotFinite`] or [`GeometryError::InvertedBox`] for a bad corner;
    /// [`GeometryError::TooManyVoxels`] if the box covers more than
    /// [`MapConfig::max_voxels_per_update`] voxels of the window.
    pub fn insert_box(&mut self, min_m: [f64; 3], max_m: [f64; 3]) -> Result<UpdateStats> {
        let Some(range) = self.box_range(min_m, max_m)? else {
            return Ok(UpdateStats {
                voxels_changed: 0,
                outside_window: 1,
            });
        };
        let voxels = range.count();
        if voxels > self.config.max_voxels_per_update {
            return Err(GeometryError::TooManyVoxels {
                field: "box".to_owned(),
                voxels,
                limit: self.config.max_voxels_per_update,
            });
        }
        let chunks = range.chunks();
        let mut changed = 0_u64;
        for_each_index(chunks, |chunk| {
            let masks = chunk_masks(chunk, &range);
            let bits = self.chunks.entry(chunk).or_insert([0; 8]);
            for (word, mask) in bits.iter_mut().zip(masks) {
                changed += u64::from((mask & !*word).count_ones());
                *word |= mask;
            }
        });
        self.occupied += changed;
        Ok(UpdateStats {
            voxels_changed: changed,
            outside_window: 0,
        })
    }

    /// Frees every voxel that overlaps the box `[min_m, max_m]`. Costs in proportion to the
    /// occupied chunks it meets, however large the box.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotFinite`] or [`GeometryError::InvertedBox`] for a bad corner.
    pub fn clear_box(&mut self, min_m: [f64; 3], max_m: [f64; 3]) -> Result<UpdateStats> {
        let Some(range) = self.box_range(min_m, max_m)? else {
            return Ok(UpdateStats {
                voxels_changed: 0,
                outside_window: 1,
            });
        };
        let cleared = self.retain_outside(&range);
        Ok(UpdateStats {
            voxels_changed: cleared,
            outside_window: 0,
        })
    }

    /// Frees every voxel.
    pub fn clear_all(&mut self) -> UpdateStats {
        let cleared = self.occupied;
        self.chunks.clear();
        self.occupied = 0;
        UpdateStats {
            voxels_changed: cleared,
            outside_window: 0,
        }
    }

    /// Moves the window to be centred on `centre_m`, dropping the voxels that leave it.
    /// Returns how many were dropped.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotFinite`] for a bad centre, [`GeometryError::OutOfRange`] for one so
    /// far out that the window's indices would overflow. The map is unchanged on an error.
    pub fn recentre(&mut self, centre_m: [f64; 3]) -> Result<u64> {
        let window = window_range(&self.config, centre_m)?;
        self.centre_m = centre_m;
        self.window = window;
        let mut dropped = 0_u64;
        self.chunks.retain(|chunk, bits| {
            let chunk_range = chunk_voxels(*chunk);
            let before: u64 = bits.iter().map(|w| u64::from(w.count_ones())).sum();
            let Some(inside) = chunk_range.intersect(&window) else {
                dropped += before;
                return false;
            };
            if inside != chunk_range {
                for (word, mask) in bits.iter_mut().zip(chunk_masks(*chunk, &inside)) {
                    *word &= mask;
                }
            }
            let after: u64 = bits.iter().map(|w| u64::from(w.count_ones())).sum();
            dropped += before - after;
            after > 0
        });
        self.occupied -= dropped;
        Ok(dropped)
    }

    /// Calls `visit` with every chunk that holds occupied voxels in `range` (clipped to the
    /// window) and those voxels' bits, in no particular order. Returns how many chunks it
    /// called `visit` with. Costs one lookup per chunk of the range, or one step per chunk of
    /// the map if the map has fewer.
    pub(crate) fn for_each_chunk_in(
        &self,
        range: &VoxelRange,
        mut visit: impl FnMut(VoxelKey, ChunkBits),
    ) -> u64 {
        let Some(range) = range.intersect(&self.window) else {
            return 0;
        };
        let mut visited = 0_u64;
        let mut visit_chunk = |chunk: VoxelKey, bits: &ChunkBits| {
            let masks = chunk_masks(chunk, &range);
            let mut inside = [0_u64; 8];
            for ((out, word), mask) in inside.iter_mut().zip(bits).zip(masks) {
                *out = word & mask;
            }
            if inside.iter().any(|w| *w != 0) {
                visited += 1;
                visit(chunk, inside);
            }
        };
        let chunk_range = range.chunks();
        if chunk_range.count() <= self.chunks.len() as u64 {
            for_each_index(chunk_range, |chunk| {
                if let Some(bits) = self.chunks.get(&chunk) {
                    visit_chunk(chunk, bits);
                }
            });
        } else {
            for (chunk, bits) in &self.chunks {
                if chunk_range.contains(*chunk) {
                    visit_chunk(*chunk, bits);
                }
            }
        }
        visited
    }

    /// Whether any voxel from `lo` to `hi` (inclusive, per axis) is occupied: chunk by chunk,
    /// each chunk's bits masked to the range, so a search can tell a node far from every
    /// obstacle with a few lookups instead of one per voxel of its stencil.
    pub(crate) fn any_occupied_between(&self, lo: VoxelKey, hi: VoxelKey) -> bool {
        let range = VoxelRange {
            lo: lo.to_array(),
            hi: hi.to_array(),
        };
        let chunks = range.chunks();
        for z in chunks.lo[2]..=chunks.hi[2] {
            for y in chunks.lo[1]..=chunks.hi[1] {
                for x in chunks.lo[0]..=chunks.hi[0] {
                    let chunk = VoxelKey::new(x, y, z);
                    let Some(bits) = self.chunks.get(&chunk) else {
                        continue;
                    };
                    let masks = chunk_masks(chunk, &range);
                    if bits.iter().zip(masks).any(|(word, mask)| word & mask != 0) {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// The bits of `chunk`, if any of its voxels is occupied.
    pub(crate) fn chunk_bits(&self, chunk: VoxelKey) -> Option<&ChunkBits> {
        self.chunks.get(&chunk)
    }

    /// Whether `voxel` is occupied, with `cache` remembering the last chunk looked up: a
    /// search's stencil reads neighbouring voxels, mostly of one chunk.
    pub(crate) fn is_occupied_cached(&self, voxel: VoxelKey, cache: &mut ChunkCache) -> bool {
        let chunk = chunk_of(voxel);
        let bits = match cache {
            Some((cached, bits)) if *cached == chunk => *bits,
            Some(_) | None => {
                let bits = self.chunks.get(&chunk).copied();
                *cache = Some((chunk, bits));
                bits
            }
        };
        let Some(bits) = bits else {
            return false;
        };
        let (word, bit) = bit_of(voxel);
        bits.get(word).is_some_and(|w| w & (1 << bit) != 0)
    }

    /// The voxels of the window that overlap the box (along an axis where the box is flat, the
    /// voxel holding it), or `None` if none do.
    fn box_range(&self, min_m: [f64; 3], max_m: [f64; 3]) -> Result<Option<VoxelRange>> {
        let (min_m, max_m) = finite_box(min_m, max_m, "")?;
        let r = self.config.resolution_m;
        let mut range = VoxelRange {
            lo: [0; 3],
            hi: [0; 3],
        };
        for axis in 0..3 {
            // Clamped to just beyond the window, so the indices stay bounded; a box reaching
            // past the window gets the same voxels of it as before clamping.
            let (below, above) = (
                f64::from(self.window.lo[axis]) - 2.0,
                f64::from(self.window.hi[axis]) + 2.0,
            );
            // A corner a rounding error off a voxel face (3.8 / 0.2 = 18.999999999999996) is
            // taken as on it, as the caller meant.
            let lo = (min_m[axis] / r + FACE_TOLERANCE)
                .clamp(below, above)
                .floor();
            let hi = if max_m[axis] > min_m[axis] {
                ((max_m[axis] / r - FACE_TOLERANCE)
                    .clamp(below, above)
                    .ceil()
                    - 1.0)
                    .max(lo)
            } else {
                lo
            };
            range.lo[axis] = lo as i32;
            range.hi[axis] = hi as i32;
        }
        Ok(range.intersect(&self.window))
    }

    fn set(&mut self, voxel: VoxelKey) -> bool {
        let (word, bit) = bit_of(voxel);
        let bits = self.chunks.entry(chunk_of(voxel)).or_insert([0; 8]);
        let Some(w) = bits.get_mut(word) else {
            return false;
        };
        let fresh = *w & (1 << bit) == 0;
        *w |= 1 << bit;
        if fresh {
            self.occupied += 1;
        }
        fresh
    }

    /// Frees the voxels in `range`; returns how many were occupied.
    fn retain_outside(&mut self, range: &VoxelRange) -> u64 {
        let chunk_range = range.chunks();
        let mut cleared = 0_u64;
        let mut clear_chunk = |chunk: VoxelKey, bits: &mut ChunkBits| {
            for (word, mask) in bits.iter_mut().zip(chunk_masks(chunk, range)) {
                cleared += u64::from((*word & mask).count_ones());
                *word &= !mask;
            }
        };
        if chunk_range.count() <= self.chunks.len() as u64 {
            for_each_index(chunk_range, |chunk| {
                if let Some(bits) = self.chunks.get_mut(&chunk) {
                    clear_chunk(chunk, bits);
                    if bits.iter().all(|w| *w == 0) {
                        self.chunks.remove(&chunk);
                    }
                }
            });
        } else {
            self.chunks.retain(|chunk, bits| {
                if chunk_range.contains(*chunk) {
                    clear_chunk(*chunk, bits);
                }
                bits.iter().any(|w| *w != 0)
            });
        }
        self.occupied -= cleared;
        cleared
    }
}

/// The voxel index of coordinate `value`, checked to stay within [`MAX_INDEX`].
pub(crate) fn index_of(value: f64, resolution_m: f64, field: impl Fn() -> String) -> Result<i32> {
    let index = (value / resolution_m).floor();
    // Also refuses NaN, which a tiny resolution and a huge value can make.
    if index.is_nan() || index.abs() > MAX_INDEX {
        return Err(GeometryError::OutOfRange {
            field: field(),
            value,
            reason: "farther from the origin than 2^28 voxels",
        });
    }
    Ok(index as i32)
}

/// The window's voxel range for a centre.
fn window_range(config: &MapConfig, centre_m: [f64; 3]) -> Result<VoxelRange> {
    finite_point(centre_m, || "centre_m".to_owned())?;
    let mut range = VoxelRange {
        lo: [0; 3],
        hi: [0; 3],
    };
    for axis in 0..3 {
        let half = config.half_extents_m[axis];
        let field = || format!("centre_m.{}", AXES[axis]);
        range.lo[axis] = index_of(centre_m[axis] - half, config.resolution_m, field)?;
        let hi = index_of(centre_m[axis] + half, config.resolution_m, field)?;
        // A window edge on a voxel boundary does not take in the voxel beyond it.
        let on_edge = ((centre_m[axis] + half) / config.resolution_m).fract() == 0.0;
        range.hi[axis] = if on_edge { hi - 1 } else { hi }.max(range.lo[axis]);
    }
    Ok(range)
}
