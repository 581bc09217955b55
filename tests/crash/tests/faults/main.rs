//! Faults below the store, and what a writer and a reopened store see of each: a log write that
//! fails (sled's `buffer write` failpoint), a sync that fails after the write (`buffer write
//! post`), a torn last write of the log (the records' file as a power cut mid-write leaves it),
//! and a snapshot write interrupted at open. The full disk runs against the `spade` binary
//! (spade-cli's tests/crash.rs): sled may leave a write on a full disk waiting forever, which
//! only a kill ends.
//!
//! The promise each test holds: an acknowledged write survives, a write the fault broke is
//! answered UNAVAILABLE or DATA_LOSS (never acknowledged) and is then found whole or not at all,
//! and the store reopens consistent. Each test prints its row of the outcome table.

mod failpoints;
mod support;
mod torn;
