//! rkyv encoding of stored values, and reading them back from sled's unaligned bytes.
//!
//! sled returns values at whatever alignment its pages give (8 mod 16 for most, 2 mod 16 for
//! values stored inline), while rkyv's checked access needs the archive's own alignment. Every
//! read therefore copies the value into an [`AlignedVec`] first (one small memcpy) and then
//! validates it: a value that does not check is reported as corrupt, never trusted.

use rkyv::api::high::{HighSerializer, HighValidator};
use rkyv::bytecheck::CheckBytes;
use rkyv::de::Pool;
use rkyv::rancor::{self, Strategy};
use rkyv::ser::allocator::ArenaHandle;
use rkyv::util::AlignedVec;
use rkyv::{Archive, Deserialize, Serialize};

use crate::{Error, Result};

/// The rkyv format of every value in a store, recorded in its `meta` tree. It must agree with
/// the format features pinned in the workspace manifest.
pub const FORMAT: &str = "rkyv-0.8 little_endian aligned pointer_width_32";

/// Encodes a value.
///
/// # Errors
/// [`Error::Encode`] if rkyv fails, which for the store's types means a value too large for
/// 32-bit relative pointers (over 2 GiB).
pub fn encode<T>(value: &T) -> Result<AlignedVec>
where
    T: for<'a> Serialize<HighSerializer<AlignedVec, ArenaHandle<'a>, rancor::Error>>,
{
    rkyv::to_bytes::<rancor::Error>(value).map_err(|error| Error::Encode {
        reason: error.to_string(),
    })
}

/// Copies possibly unaligned bytes into an aligned buffer.
pub fn aligned(bytes: &[u8]) -> AlignedVec {
    let mut buffer = AlignedVec::with_capacity(bytes.len());
    buffer.extend_from_slice(bytes);
    buffer
}

/// Decodes a value stored as `what` (for the error message) from possibly unaligned bytes.
///
/// # Errors
/// [`Error::Corrupt`] if the bytes are not a valid archive of `T`.
pub fn decode<T>(bytes: &[u8], what: &dyn Fn() -> String) -> Result<T>
where
    T: Archive,
    T::Archived: for<'a> CheckBytes<HighValidator<'a, rancor::Error>>
        + Deserialize<T, Strategy<Pool, rancor::Error>>,
{
    let buffer = aligned(bytes);
    rkyv::from_bytes::<T, rancor::Error>(&buffer).map_err(|error| Error::Corrupt {
        what: what(),
        reason: error.to_string(),
    })
}
