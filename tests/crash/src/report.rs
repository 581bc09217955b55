//! What a run found: its counts, the restarts' times, and every broken promise.

use std::fmt;
use std::time::Duration;

use crate::model::{Violation, ViolationKind};
use crate::writer::WriteCounts;

/// The outcome of a run.
#[derive(Clone, Debug, Default)]
pub struct Report {
    pub seed: u64,
    pub cycles: u32,
    /// Kills while the store was opening, while writers wrote, and while a bulk batch was in
    /// flight.
    pub kills_during_open: u32,
    pub kills_during_writes: u32,
    pub kills_during_bulk: u32,
    /// Every writer's calls.
    pub writes: WriteCounts,
    /// Bulk batches acknowledged, and the last one's time to its acknowledgement.
    pub bulk_batches: u64,
    pub bulk_took: Option<Duration>,
    /// Writes in doubt at a kill found committed whole, and found not committed at all.
    pub in_doubt_committed: u64,
    pub in_doubt_absent: u64,
    /// `spade check` runs on what a kill left.
    pub checks: u32,
    /// From the start of `spade serve` to its first answer, per restart.
    pub restarts: Vec<Duration>,
    pub violations: Vec<Violation>,
}

impl Report {
    /// No promise broken.
    pub fn is_clean(&self) -> bool {
        self.violations.is_empty()
    }

    /// Violations of one kind.
    pub fn count(&self, kind: ViolationKind) -> usize {
        self.violations
            .iter()
            .filter(|violation| violation.kind == kind)
            .count()
    }

    /// The restarts' median and slowest.
    pub fn restart_p50_max(&self) -> (Duration, Duration) {
        let mut sorted = self.restarts.clone();
        sorted.sort_unstable();
        let p50 = sorted.get(sorted.len() / 2).copied().unwrap_or_default();
        let max = sorted.last().copied().unwrap_or_default();
        (p50, max)
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (p50, max) = self.restart_p50_max();
        let writes = &self.writes;
        writeln!(
            f,
            "crash harness, seed {} (replay: SPADE_CRASH_SEED={})",
            self.seed, self.seed
        )?;
        writeln!(
            f,
            "  cycles {}: killed during open {}, during writes {}, during a bulk load {}",
            self.cycles, self.kills_during_open, self.kills_during_writes, self.kills_during_bulk
        )?;
        writeln!(
            f,
            "  acknowledged: {} batches ({} bulk), {} status writes, {} records; refused {}",
            writes.acknowledged_batches,
            self.bulk_batches,
            writes.acknowledged_status_writes,
            writes.acknowledged_records,
            writes.refused
        )?;
        if let Some(took) = self.bulk_took {
            writeln!(f, "  a bulk batch took {:.0} ms", took.as_secs_f64() * 1e3)?;
        }
        writeln!(
            f,
            "  unacknowledged {}: found committed whole {}, not at all {}",
            writes.unacknowledged, self.in_doubt_committed, self.in_doubt_absent
        )?;
        writeln!(
            f,
            "  lost {}, partial batches {}, spade check failed {} of {}, unreadable {}, wrong answers {}",
            self.count(ViolationKind::Lost),
            self.count(ViolationKind::Partial),
            self.count(ViolationKind::CheckFailed),
            self.checks,
            self.count(ViolationKind::Unreadable),
            self.count(ViolationKind::WrongAnswer)
        )?;
        write!(
            f,
            "  restart to serving: p50 {:.0} ms, max {:.0} ms over {} restarts",
            p50.as_secs_f64() * 1e3,
            max.as_secs_f64() * 1e3,
            self.restarts.len()
        )?;
        for violation in self.violations.iter().take(20) {
            write!(f, "\n  {violation}")?;
        }
        Ok(())
    }
}
