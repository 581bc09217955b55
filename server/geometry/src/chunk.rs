//! Chunks of 8 x 8 x 8 voxels, one bit each, and inclusive ranges of voxel indices.

use crate::key::VoxelKey;

/// Voxels per chunk edge, as a shift: chunks are 8 x 8 x 8 voxels.
pub(crate) const CHUNK_SHIFT: i32 = 3;
/// Voxels per chunk edge.
pub(crate) const CHUNK_EDGE: i32 = 1 << CHUNK_SHIFT;

/// One chunk's occupancy: word `z` holds the 8 x 8 slice at local height `z`, bit `8 * y + x`.
pub(crate) type ChunkBits = [u64; 8];

/// An inclusive range of voxel indices.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub(crate) struct VoxelRange {
    pub(crate) lo: [i32; 3],
    pub(crate) hi: [i32; 3],
}

impl VoxelRange {
    pub(crate) fn intersect(&self, other: &VoxelRange) -> Option<VoxelRange> {
        let mut out = *self;
        for axis in 0..3 {
            out.lo[axis] = self.lo[axis].max(other.lo[axis]);
            out.hi[axis] = self.hi[axis].min(other.hi[axis]);
            if out.lo[axis] > out.hi[axis] {
                return None;
            }
        }
        Some(out)
    }

    pub(crate) fn contains(&self, voxel: VoxelKey) -> bool {
        let v = voxel.to_array();
        (0..3).all(|axis| v[axis] >= self.lo[axis] && v[axis] <= self.hi[axis])
    }

    pub(crate) fn count(&self) -> u64 {
        (0..3)
            .map(|axis| (i64::from(self.hi[axis]) - i64::from(self.lo[axis]) + 1) as u64)
            .product()
    }

    /// The range of chunks holding these voxels.
    pub(crate) fn chunks(&self) -> VoxelRange {
        VoxelRange {
            lo: self.lo.map(|v| v >> CHUNK_SHIFT),
            hi: self.hi.map(|v| v >> CHUNK_SHIFT),
        }
    }
}

pub(crate) fn chunk_of(voxel: VoxelKey) -> VoxelKey {
    VoxelKey::from_array(voxel.to_array().map(|v| v >> CHUNK_SHIFT))
}

pub(crate) fn chunk_voxels(chunk: VoxelKey) -> VoxelRange {
    let lo = chunk.to_array().map(|c| c << CHUNK_SHIFT);
    VoxelRange {
        lo,
        hi: lo.map(|v| v + CHUNK_EDGE - 1),
    }
}

/// The word and bit of `voxel` within its chunk.
pub(crate) fn bit_of(voxel: VoxelKey) -> (usize, u32) {
    let local = voxel.to_array().map(|v| v & (CHUNK_EDGE - 1));
    (local[2] as usize, (local[1] * CHUNK_EDGE + local[0]) as u32)
}

/// Per word (local z), the bits of `chunk` that lie in `range`.
pub(crate) fn chunk_masks(chunk: VoxelKey, range: &VoxelRange) -> ChunkBits {
    let mut masks = [0_u64; 8];
    let Some(inside) = chunk_voxels(chunk).intersect(range) else {
        return masks;
    };
    let base = chunk.to_array().map(|c| c << CHUNK_SHIFT);
    let lo = [0, 1, 2].map(|axis| inside.lo[axis] - base[axis]);
    let hi = [0, 1, 2].map(|axis| inside.hi[axis] - base[axis]);
    let row: u64 = ((1_u64 << (hi[0] + 1)) - 1) & !((1_u64 << lo[0]) - 1);
    let mut slice = 0_u64;
    for y in lo[1]..=hi[1] {
        slice |= row << (y * CHUNK_EDGE);
    }
    for z in lo[2]..=hi[2] {
        if let Some(mask) = masks.get_mut(z as usize) {
            *mask = slice;
        }
    }
    masks
}

pub(crate) fn push_set_bits(chunk: VoxelKey, bits: &ChunkBits, out: &mut Vec<VoxelKey>) {
    let base = chunk.to_array().map(|c| c << CHUNK_SHIFT);
    for (z, word) in (0_i32..).zip(bits) {
        let mut set = *word;
        while set != 0 {
            let bit = set.trailing_zeros() as i32;
            set &= set - 1;
            out.push(VoxelKey::new(
                base[0] + (bit & 7),
                base[1] + (bit >> 3),
                base[2] + z,
            ));
        }
    }
}

/// Calls `visit` with every index in `range`, x fastest.
pub(crate) fn for_each_index(range: VoxelRange, mut visit: impl FnMut(VoxelKey)) {
    for z in range.lo[2]..=range.hi[2] {
        for y in range.lo[1]..=range.hi[1] {
            for x in range.lo[0]..=range.hi[0] {
                visit(VoxelKey::new(x, y, z));
            }
        }
    }
}
