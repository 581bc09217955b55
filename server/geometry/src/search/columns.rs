//! The occupancy of a one-layer lattice's voxel slab, column by column, for the clearance box
//! test: every node of such a lattice tests the same heights, so per chunk column one word
//! says which of its 8 x 8 columns hold an occupied voxel at those heights, and a node's box
//! test is a few masked words instead of a chunk lookup and mask per chunk of its box
//! (`benches/detour.rs`).

use crate::chunk::{CHUNK_EDGE, CHUNK_SHIFT};
use crate::key::VoxelKey;
use crate::map::OccupancyMap;

/// The most chunk columns a table covers (a slab 1,024 voxels across): larger lattices test
/// their boxes chunk by chunk.
const MAX_COLUMNS: u64 = 1 << 14;

/// Which columns of each chunk column hold an occupied voxel between two heights, filled as
/// the search reads them.
pub(super) struct Columns {
    /// The voxel heights, inclusive.
    z: (i32, i32),
    /// The lowest chunk column covered, and how many along x and y.
    first: [i32; 2],
    count: [i32; 2],
    /// Per chunk column (x major), its word once read: bit `8 * y + x`.
    words: Vec<Option<u64>>,
}

impl Columns {
    /// A table for the voxels `lo..=hi` (x and y) at heights `z.0..=z.1`, or `None` if it would
    /// cover more than [`MAX_COLUMNS`] chunk columns.
    pub(super) fn covering(lo: [i32; 2], hi: [i32; 2], z: (i32, i32)) -> Option<Columns> {
        let first = lo.map(|v| v >> CHUNK_SHIFT);
        let last = hi.map(|v| v >> CHUNK_SHIFT);
        let count = [0, 1].map(|a| last[a] - first[a] + 1);
        let cells = u64::try_from(count[0]).ok()? * u64::try_from(count[1]).ok()?;
        if cells > MAX_COLUMNS {
            return None;
        }
        Some(Columns {
            z,
            first,
            count,
            words: vec![None; usize::try_from(cells).ok()?],
        })
    }

    /// Whether any voxel with x in `lo[0]..=hi[0]` and y in `lo[1]..=hi[1]` (inside the
    /// table) at the table's heights is occupied. `None` if the range leaves the table.
    pub(super) fn any_occupied(
        &mut self,
        map: &OccupancyMap,
        lo: [i32; 2],
        hi: [i32; 2],
    ) -> Option<bool> {
        let (c_lo, c_hi) = (lo.map(|v| v >> CHUNK_SHIFT), hi.map(|v| v >> CHUNK_SHIFT));
        for cx in c_lo[0]..=c_hi[0] {
            for cy in c_lo[1]..=c_hi[1] {
                let word = self.word(map, [cx, cy])?;
                if word == 0 {
                    continue;
                }
                // The range's part of this chunk column, in local coordinates.
                let base = [cx << CHUNK_SHIFT, cy << CHUNK_SHIFT];
                let local_lo = [0, 1].map(|a| (lo[a] - base[a]).max(0));
                let local_hi = [0, 1].map(|a| (hi[a] - base[a]).min(CHUNK_EDGE - 1));
                let row = (u64::MAX >> (63 - local_hi[0])) & (u64::MAX << local_lo[0]) & 0xff;
                let mut mask = 0_u64;
                for y in local_lo[1]..=local_hi[1] {
                    mask |= row << (y * CHUNK_EDGE);
                }
                if word & mask != 0 {
                    return Some(true);
                }
            }
        }
        Some(false)
    }

    /// The word of chunk column `column`, read from the map on first use.
    fn word(&mut self, map: &OccupancyMap, column: [i32; 2]) -> Option<u64> {
        let at = [0, 1].map(|a| column[a] - self.first[a]);
        if (0..2).any(|a| at[a] < 0 || at[a] >= self.count[a]) {
            return None;
        }
        let slot = usize::try_from(at[0] * self.count[1] + at[1]).ok()?;
        let z = self.z;
        let known = self.words.get_mut(slot)?;
        Some(*known.get_or_insert_with(|| column_word(map, column, z)))
    }
}

/// Which of the 8 x 8 columns of chunk column `column` hold an occupied voxel at heights
/// `z.0..=z.1`.
fn column_word(map: &OccupancyMap, column: [i32; 2], z: (i32, i32)) -> u64 {
    let mut word = 0_u64;
    for cz in (z.0 >> CHUNK_SHIFT)..=(z.1 >> CHUNK_SHIFT) {
        let Some(bits) = map.chunk_bits(VoxelKey::new(column[0], column[1], cz)) else {
            continue;
        };
        let base = cz << CHUNK_SHIFT;
        let (from, to) = ((z.0 - base).max(0), (z.1 - base).min(CHUNK_EDGE - 1));
        for local in from..=to {
            if let Some(slice) = bits.get(local as usize) {
                word |= slice;
            }
        }
    }
    word
}
