//! What the store records through the `metrics` facade: commit and flush times, and its stored
//! caches' hits, rebuilds and values of another lineage. Without a recorder installed (a
//! program that exports no metrics) every record is a no-op.

/// Cache lookups, by `cache` and `outcome` (`hit`, `built`, `damaged`; the server counts its
/// own caches under the same name).
pub const CACHE: &str = "spade_cache_total";
/// Cache values found stamped with another store's or another history's lineage, each rebuilt
/// rather than served.
pub const CACHE_FOREIGN: &str = "spade_cache_foreign_total";
/// Seconds a batch took to validate and stage, under the writer lock.
pub const VALIDATE_SECONDS: &str = "spade_store_validate_seconds";
/// Seconds a batch's commit (sled's transaction) took.
pub const COMMIT_SECONDS: &str = "spade_store_commit_seconds";
/// Seconds a flush of the records took, by `on`: `writer` (the batch's own flush) or
/// `background` (the flusher's group commit).
pub const FLUSH_SECONDS: &str = "spade_store_flush_seconds";

/// Counts a lookup of `cache` with `outcome`.
pub(crate) fn cache(cache: &'static str, outcome: &'static str) {
    metrics::counter!(CACHE, "cache" => cache, "outcome" => outcome).increment(1);
}

/// Records a flush of `seconds` on `on`.
pub(crate) fn flush(on: &'static str, seconds: f64) {
    metrics::histogram!(FLUSH_SECONDS, "on" => on).record(seconds);
}
