//! What the store must hold after a restart: per batch, the state its acknowledged writes left,
//! and the state its one unacknowledged write (if any) would leave had it committed.

use std::fmt;

use crate::workload::{BatchKey, Snapshot, Universe};

/// One batch as the harness knows it.
#[derive(Clone, Debug)]
pub struct Tracked {
    pub key: BatchKey,
    pub universe: Universe,
    /// What the acknowledged writes left (empty before the first one, and after a delete).
    pub acknowledged: Snapshot,
    /// What a write sent but not acknowledged would leave: the batch must be found as
    /// `acknowledged` or as this, whole.
    pub pending: Option<Snapshot>,
    /// Checked after a restart since its last write: a batch absent and checked is dropped.
    pub checked: bool,
}

impl Tracked {
    /// A batch about to be written for the first time.
    pub fn new(key: BatchKey, universe: Universe) -> Tracked {
        Tracked {
            key,
            universe,
            acknowledged: Snapshot::default(),
            pending: None,
            checked: false,
        }
    }

    /// Present as far as the writer knows, with no write in doubt: a status write, update or
    /// delete may follow.
    pub fn is_live(&self) -> bool {
        self.pending.is_none() && !self.acknowledged.is_absent()
    }
}

/// Why a batch does not match.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViolationKind {
    /// An acknowledged write is missing or changed.
    Lost,
    /// Part of a write is stored and part is not.
    Partial,
    /// `spade check` found the store inconsistent.
    CheckFailed,
    /// A read of the store failed after a restart.
    Unreadable,
    /// A write the store should have taken was refused, or one it should have refused was
    /// taken.
    WrongAnswer,
}

/// A broken promise, with where it was seen.
#[derive(Clone, Debug)]
pub struct Violation {
    pub cycle: u32,
    pub kind: ViolationKind,
    pub detail: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "cycle {}: {:?}: {}", self.cycle, self.kind, self.detail)
    }
}

/// How one batch's stored state compares with what the harness expects.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// As acknowledged; the write in doubt, if any, did not commit.
    AsAcknowledged { had_pending: bool },
    /// The write in doubt committed, whole.
    PendingCommitted,
    /// Neither.
    Broken(ViolationKind, String),
}

/// Compares `stored` with `tracked`, and moves `tracked` on to what is stored: the write in
/// doubt is decided either way, and a broken batch is reported once.
pub fn resolve(tracked: &mut Tracked, stored: Snapshot) -> Outcome {
    let pending = tracked.pending.take();
    tracked.checked = true;
    if stored == tracked.acknowledged {
        return Outcome::AsAcknowledged {
            had_pending: pending.is_some(),
        };
    }
    if pending.as_ref() == Some(&stored) {
        tracked.acknowledged = stored;
        return Outcome::PendingCommitted;
    }
    let kind = match &pending {
        Some(pending) if each_id_is_one_of(&stored, &tracked.acknowledged, pending) => {
            ViolationKind::Partial
        }
        Some(_) | None => ViolationKind::Lost,
    };
    let detail = format!(
        "{}: {} (stored: {} nodes, {} edges; acknowledged: {} nodes, {} edges; in doubt: {})",
        tracked.key,
        differences(&stored, &tracked.acknowledged),
        stored.nodes.len(),
        stored.edges.len(),
        tracked.acknowledged.nodes.len(),
        tracked.acknowledged.edges.len(),
        pending
            .as_ref()
            .map_or("none".to_owned(), |pending| format!(
                "{} nodes, {} edges",
                pending.nodes.len(),
                pending.edges.len()
            )),
    );
    tracked.acknowledged = stored;
    Outcome::Broken(kind, detail)
}

/// Every id of `stored` holds what `before` or `after` holds for it (absent included): the
/// batch is a mix of the two.
fn each_id_is_one_of(stored: &Snapshot, before: &Snapshot, after: &Snapshot) -> bool {
    let mut node_ids = stored
        .nodes
        .keys()
        .chain(before.nodes.keys())
        .chain(after.nodes.keys());
    let mut edge_ids = stored
        .edges
        .keys()
        .chain(before.edges.keys())
        .chain(after.edges.keys());
    node_ids.all(|id| {
        let node = stored.nodes.get(id);
        node == before.nodes.get(id) || node == after.nodes.get(id)
    }) && edge_ids.all(|id| {
        let edge = stored.edges.get(id);
        edge == before.edges.get(id) || edge == after.edges.get(id)
    })
}

/// The first few ids whose stored value is not the expected one.
fn differences(stored: &Snapshot, expected: &Snapshot) -> String {
    let mut found = Vec::new();
    let node_ids = stored.nodes.keys().chain(expected.nodes.keys());
    for &id in node_ids {
        if stored.nodes.get(&id) != expected.nodes.get(&id) {
            found.push(format!("node {id}"));
        }
    }
    let edge_ids = stored.edges.keys().chain(expected.edges.keys());
    for &id in edge_ids {
        if stored.edges.get(&id) != expected.edges.get(&id) {
            found.push(format!("edge {id}"));
        }
    }
    found.sort();
    found.dedup();
    let total = found.len();
    found.truncate(5);
    format!("{total} ids differ, first {}", found.join(", "))
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    fn batch() -> (Tracked, Snapshot) {
        let key = BatchKey::new(0, 1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let content = Snapshot::generate(key, 6, &mut rng);
        (Tracked::new(key, Universe::of(key, 6)), content)
    }

    #[test]
    fn a_write_in_doubt_may_be_found_whole_or_not_at_all() {
        let (mut tracked, content) = batch();
        tracked.pending = Some(content.clone());
        assert_eq!(
            resolve(&mut tracked, Snapshot::default()),
            Outcome::AsAcknowledged { had_pending: true }
        );
        tracked.pending = Some(content.clone());
        assert_eq!(
            resolve(&mut tracked, content.clone()),
            Outcome::PendingCommitted
        );
        assert_eq!(tracked.acknowledged, content);
    }

    #[test]
    fn half_a_write_in_doubt_is_partial_and_a_missing_acknowledged_write_is_lost() {
        let (mut tracked, content) = batch();
        let mut half = content.clone();
        half.edges.clear();
        tracked.pending = Some(content.clone());
        assert!(matches!(
            resolve(&mut tracked, half),
            Outcome::Broken(ViolationKind::Partial, _)
        ));
        let (mut tracked, content) = batch();
        tracked.acknowledged = content;
        assert!(matches!(
            resolve(&mut tracked, Snapshot::default()),
            Outcome::Broken(ViolationKind::Lost, _)
        ));
    }
}
