//! Integer voxel coordinates and the hasher of the maps keyed by them.

use std::collections::{HashMap, HashSet};

/// The integer coordinates of one voxel: voxel `(x, y, z)` spans
/// `[x * r, (x + 1) * r) x [y * r, (y + 1) * r) x [z * r, (z + 1) * r)` metres in the map frame
/// for a map of resolution `r`.
#[derive(Copy, Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct VoxelKey {
    /// Index along x.
    pub x: i32,
    /// Index along y.
    pub y: i32,
    /// Index along z.
    pub z: i32,
}

impl VoxelKey {
    /// The voxel `(x, y, z)`.
    pub const fn new(x: i32, y: i32, z: i32) -> Self {
        Self { x, y, z }
    }

    /// The coordinates as an array, x first.
    pub const fn to_array(self) -> [i32; 3] {
        [self.x, self.y, self.z]
    }

    /// The voxel of the array `[x, y, z]`.
    pub const fn from_array(index: [i32; 3]) -> Self {
        Self {
            x: index[0],
            y: index[1],
            z: index[2],
        }
    }

    /// This voxel moved by `offset` voxels (wrapping; indices are kept far from `i32`'s range).
    pub(crate) const fn offset(self, offset: [i32; 3]) -> Self {
        Self {
            x: self.x.wrapping_add(offset[0]),
            y: self.y.wrapping_add(offset[1]),
            z: self.z.wrapping_add(offset[2]),
        }
    }
}

/// The maps of this crate are keyed by voxel and chunk coordinates, for which SipHash's DoS
/// resistance buys nothing and costs a third of a search's time: they use FxHash.
pub(crate) type KeyBuild = rustc_hash::FxBuildHasher;
pub(crate) type KeyMap<K, V> = HashMap<K, V, KeyBuild>;
pub(crate) type KeySet<K> = HashSet<K, KeyBuild>;
