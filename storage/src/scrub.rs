//! The scrub: every record of every tree read back and checked, so that damage is found by a
//! routine pass rather than by the call that next needs the record.
//!
//! What it checks, per tree: that the engine reads every entry (sled checks each page's CRC as
//! it reads it from disk), that every node, edge, projection entry and change record decodes
//! (rkyv's validation), that every lineage digest is 32 bytes and equals the digest of the
//! revision before it chained with that revision's stored change record (so a bit flip in a
//! change record or a digest is found even when the record still decodes), and that every cache
//! value carries a whole lineage stamp. The index trees (children, names, classes, incidence)
//! are read but not compared with the primary data here: that is
//! [`Store::check_consistency`], which `spade check` runs beside the scrub.
//!
//! What it cannot see: a flipped bit in a node or edge that still decodes to a valid value (no
//! per-record checksum is stored; storage v2's local graphs carry one), and, in a server that
//! has the store open, damage on disk under pages the engine already holds in memory (the
//! scrub of a closed store, `spade check --scrub`, reads every page from disk).

use std::time::{Duration, Instant};

use spade_model::{Edge, Node};

use crate::batch::ChangeRecord;
use crate::codec::decode;
use crate::keys::{self, tree};
use crate::lineage::Digest;
use crate::{Lineage, Result, Store};

/// Damaged records listed in a report; the count is always complete.
const LISTED: usize = 50;

/// How often a paced scrub checks its pace, bytes.
const PACE_STEP_BYTES: u64 = 1024 * 1024;

/// The longest a paced scrub sleeps before it asks whether to stop.
const SLEEP_SLICE: Duration = Duration::from_millis(100);

/// One damaged record, or a tree the engine could not read to its end.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The tree.
    pub tree: &'static str,
    /// The record's key (for a tree that could not be read on, the last key read, if any).
    pub key: Vec<u8>,
    /// What is wrong.
    pub problem: String,
}

/// What [`Store::scrub`] read and found.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ScrubReport {
    /// Records read, per tree, in the order scrubbed.
    pub records: Vec<(&'static str, u64)>,
    /// Bytes of keys and values read.
    pub bytes: u64,
    /// Damaged records found (all of them).
    pub damaged: u64,
    /// The first damaged records.
    pub damage: Vec<Damage>,
    /// Lineage digests checked against their change records.
    pub digests_checked: u64,
    /// The scrub was asked to stop before it read everything.
    pub stopped: bool,
}

impl ScrubReport {
    /// Whether nothing damaged was found.
    pub fn is_clean(&self) -> bool {
        self.damaged == 0
    }

    fn damaged(&mut self, tree: &'static str, key: &[u8], problem: String) {
        self.damaged += 1;
        if self.damage.len() < LISTED {
            self.damage.push(Damage {
                tree,
                key: key.to_vec(),
                problem,
            });
        }
    }
}

/// How fast a scrub reads, and when it stops.
pub struct ScrubPace<'a> {
    /// Bytes per second at most; `None` reads as fast as the disk goes.
    pub bytes_per_s: Option<u64>,
    /// Asked between records: true stops the scrub (its report says so).
    pub stop: &'a dyn Fn() -> bool,
}

impl ScrubPace<'_> {
    /// As fast as the disk goes, to the end.
    pub fn full() -> ScrubPace<'static> {
        ScrubPace {
            bytes_per_s: None,
            stop: &|| false,
        }
    }
}

/// The checks of one tree's values.
#[derive(Clone, Copy)]
enum Check {
    /// Read only.
    Read,
    Node,
    Edge,
    /// Change records under 8-byte keys (the tree also holds migration markers).
    Change,
    /// A 32-byte digest.
    Digest,
    /// A cache value: a whole lineage stamp first.
    Stamped,
}

impl Store {
    /// Reads every record of every tree and checks it (see the module docs), at `pace`.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] only for a failure outside the records read (a damaged record
    /// or a tree that cannot be read on is reported, and the scrub goes on with the next tree).
    pub fn scrub(&self, pace: &ScrubPace<'_>) -> Result<ScrubReport> {
        let trees = self.trees();
        let plan: [(&'static str, &sled::Tree, Check); 14] = [
            (tree::META, &trees.meta, Check::Read),
            (tree::NODES, &trees.nodes, Check::Node),
            (tree::EDGES, &trees.edges, Check::Edge),
            (tree::CHILDREN, &trees.children, Check::Read),
            (tree::NAMES, &trees.names, Check::Read),
            (tree::CLASSES, &trees.classes, Check::Read),
            (tree::INCIDENCE, &trees.incidence, Check::Read),
            (tree::PROJECTION, &trees.projection, Check::Edge),
            (tree::SCOPE_REV, &trees.scope_rev, Check::Read),
            (tree::CHANGES, &trees.changes, Check::Change),
            (tree::LARGE_CHANGES, &trees.large_changes, Check::Change),
            (tree::LINEAGE, &trees.lineage, Check::Digest),
            (tree::SNAPSHOTS, &trees.snapshots, Check::Stamped),
            (tree::DERIVED, &trees.derived, Check::Stamped),
        ];
        let mut report = ScrubReport::default();
        let mut pacer = Pacer::new(pace.bytes_per_s);
        for (name, tree, check) in plan {
            let mut records = 0;
            let mut last_key = Vec::new();
            for entry in tree.iter() {
                if (pace.stop)() {
                    report.stopped = true;
                    report.records.push((name, records));
                    return Ok(report);
                }
                let (key, value) = match entry {
                    Ok(entry) => entry,
                    Err(error) => {
                        // sled's iterator does not step past a page it cannot read.
                        report.damaged(name, &last_key, format!("cannot read on: {error}"));
                        break;
                    }
                };
                records += 1;
                let read = (key.len() + value.len()) as u64;
                report.bytes += read;
                pacer.read(read, pace.stop);
                if let Some(problem) = problem_of(check, &key, &value) {
                    report.damaged(name, &key, problem);
                }
                last_key = key.to_vec();
            }
            report.records.push((name, records));
        }
        self.scrub_lineage(&mut report, pace, &mut pacer)?;
        Ok(report)
    }

    /// Checks each lineage digest against the one before it and its revision's change record,
    /// at `pace` (the change records are read again).
    fn scrub_lineage(
        &self,
        report: &mut ScrubReport,
        pace: &ScrubPace<'_>,
        pacer: &mut Pacer,
    ) -> Result<()> {
        let mut previous: Option<(u64, Digest)> = None;
        for entry in self.trees().lineage.iter() {
            if (pace.stop)() {
                report.stopped = true;
                return Ok(());
            }
            let Ok((key, value)) = entry else {
                // Reported by the tree's own pass.
                return Ok(());
            };
            let (Some(revision), Some(digest)) = (
                (key.len() == 8).then(|| keys::read_u64(&key)).flatten(),
                Digest::from_bytes(&value),
            ) else {
                previous = None;
                continue;
            };
            if let Some((before, before_digest)) = previous
                && before + 1 == revision
                && let Some(record) = self.stored_change(revision)?
            {
                pacer.read(record.len() as u64, pace.stop);
                report.digests_checked += 1;
                if before_digest.next(revision, &record) != digest {
                    report.damaged(
                        tree::LINEAGE,
                        &key,
                        format!(
                            "the digest of revision {revision} is not that of revision {before} \
                             chained with change record {revision}: the record or the digest \
                             changed after it was written"
                        ),
                    );
                }
            }
            previous = Some((revision, digest));
        }
        Ok(())
    }

    /// The stored bytes of `revision`'s change record, as its digest hashed them.
    fn stored_change(&self, revision: u64) -> Result<Option<sled::IVec>> {
        let key = keys::id(revision);
        match self.trees().changes.get(key) {
            Ok(Some(bytes)) => return Ok(Some(bytes)),
            Ok(None) => {}
            // Reported by the tree's own pass.
            Err(_) => return Ok(None),
        }
        Ok(self.trees().large_changes.get(key).ok().flatten())
    }
}

/// What is wrong with one entry, if anything.
fn problem_of(check: Check, key: &[u8], value: &[u8]) -> Option<String> {
    let what = || format!("key {key:?}");
    let decoded = match check {
        Check::Read => Ok(()),
        Check::Node => decode::<Node>(value, &what).map(drop),
        Check::Edge => decode::<Edge>(value, &what).map(drop),
        Check::Change if key.len() == 8 => decode::<ChangeRecord>(value, &what).map(drop),
        Check::Change => Ok(()),
        Check::Digest => {
            return (value.len() != 32)
                .then(|| format!("a digest of {} bytes, not 32", value.len()));
        }
        Check::Stamped => {
            return Lineage::split(value)
                .is_none()
                .then(|| "shorter than its lineage stamp".to_owned());
        }
    };
    decoded.err().map(|error| error.to_string())
}

/// Keeps a scrub at or under its pace by sleeping between records.
struct Pacer {
    bytes_per_s: Option<u64>,
    started: Instant,
    read: u64,
    checked: u64,
}

impl Pacer {
    fn new(bytes_per_s: Option<u64>) -> Pacer {
        Pacer {
            bytes_per_s,
            started: Instant::now(),
            read: 0,
            checked: 0,
        }
    }

    /// Counts `bytes` read, and sleeps (in slices, asking `stop` between them) while the scrub
    /// is ahead of its pace.
    fn read(&mut self, bytes: u64, stop: &dyn Fn() -> bool) {
        self.read += bytes;
        let Some(pace) = self.bytes_per_s.filter(|&pace| pace > 0) else {
            return;
        };
        if self.read - self.checked < PACE_STEP_BYTES {
            return;
        }
        self.checked = self.read;
        let due = Duration::from_secs_f64(self.read as f64 / pace as f64);
        while let Some(early) = due.checked_sub(self.started.elapsed()) {
            if stop() {
                return;
            }
            std::thread::sleep(early.min(SLEEP_SLICE));
        }
    }
}
