//! One writer: a task that sends batches and status writes over its own connection until a
//! call fails (the server was killed), keeping what each acknowledged write left and the write
//! in doubt when it stopped.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_client::{Client, v1};
use tokio::sync::oneshot;
use tonic::Code;

use crate::model::{Tracked, Violation, ViolationKind};
use crate::workload::{self, BatchKey, Snapshot, Universe};

/// The most batches a steady writer keeps: at this many it deletes one, so that the store (and
/// the reads that check it) stays small.
const MAX_LIVE: usize = 3;

/// Poses of a steady writer's batch: with its edges, a few hundred operations.
const STEADY_POSES: std::ops::Range<u64> = 60..140;

/// Poses of a bulk load: a batch of several thousand operations, under the server's limit.
const BULK_POSES: std::ops::Range<u64> = 1_500..2_500;

/// A call that takes longer has hung: it is counted as unacknowledged and the writer stops.
const CALL_TIMEOUT: Duration = Duration::from_secs(60);

/// What a writer does in a cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Inserts, updates, status writes, deletes and refused batches until a call fails.
    Steady,
    /// Deletes its bulk batch if it has one; then, with `load`, sends one bulk batch.
    Bulk { load: bool },
}

/// Counts of one writer's calls.
#[derive(Clone, Copy, Debug, Default)]
pub struct WriteCounts {
    /// Batches the server acknowledged (inserts, updates, deletes).
    pub acknowledged_batches: u64,
    /// Status writes the server acknowledged.
    pub acknowledged_status_writes: u64,
    /// Nodes and edges in the acknowledged upserts.
    pub acknowledged_records: u64,
    /// Batches refused as the harness meant them to be (INVALID_ARGUMENT).
    pub refused: u64,
    /// Calls without an answer: the server was killed under them.
    pub unacknowledged: u64,
}

impl WriteCounts {
    pub fn add(&mut self, other: &WriteCounts) {
        self.acknowledged_batches += other.acknowledged_batches;
        self.acknowledged_status_writes += other.acknowledged_status_writes;
        self.acknowledged_records += other.acknowledged_records;
        self.refused += other.refused;
        self.unacknowledged += other.unacknowledged;
    }
}

/// One write, and what it leaves behind if it commits.
struct Write {
    key: BatchKey,
    kind: WriteKind,
    call: Call,
    /// The batch after the write; for a batch meant to be refused, as before it.
    after: Snapshot,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum WriteKind {
    Insert,
    Update,
    Delete,
    Status,
    /// A batch meant to be refused with INVALID_ARGUMENT.
    Refused,
}

enum Call {
    Batch(v1::ApplyBatchRequest),
    Status(v1::SetEdgeStatusRequest),
}

/// A writer and the batches it has written.
pub struct Writer {
    pub index: usize,
    rng: ChaCha8Rng,
    next_sequence: u64,
    pub batches: BTreeMap<BatchKey, Tracked>,
    pub counts: WriteCounts,
    pub violations: Vec<Violation>,
    /// How long the last acknowledged bulk batch took, for placing the next kill inside one.
    pub last_bulk: Option<Duration>,
}

impl Writer {
    /// Writer `index` of a run of `seed`.
    pub fn new(index: usize, seed: u64) -> Writer {
        Writer {
            index,
            rng: ChaCha8Rng::seed_from_u64(seed ^ (index as u64 + 1).wrapping_mul(0x9E37_79B9)),
            next_sequence: 0,
            batches: BTreeMap::new(),
            counts: WriteCounts::default(),
            violations: Vec::new(),
            last_bulk: None,
        }
    }

    /// Writes as `role` says until a call fails or the role is done; `bulk_sent` hears when
    /// a bulk batch goes out.
    pub async fn run(
        mut self,
        mut client: Client,
        role: Role,
        cycle: u32,
        mut bulk_sent: Option<oneshot::Sender<Instant>>,
    ) -> Writer {
        let mut loaded = false;
        loop {
            let Some(write) = self.next_write(role, loaded) else {
                return self;
            };
            let bulk = matches!(role, Role::Bulk { .. }) && write.kind == WriteKind::Insert;
            loaded |= bulk;
            let started = Instant::now();
            if bulk && let Some(sent) = bulk_sent.take() {
                let _ = sent.send(started);
            }
            let (key, kind) = (write.key, write.kind);
            if let Some(tracked) = self.batches.get_mut(&key) {
                // A write meant to be refused leaves the batch as it was, if the store is right.
                tracked.pending = Some(match kind {
                    WriteKind::Refused => tracked.acknowledged.clone(),
                    WriteKind::Insert
                    | WriteKind::Update
                    | WriteKind::Delete
                    | WriteKind::Status => write.after.clone(),
                });
            }
            let answer = tokio::time::timeout(CALL_TIMEOUT, send(&mut client, write.call)).await;
            let answer = answer
                .unwrap_or_else(|_elapsed| Err(tonic::Status::deadline_exceeded("the call hung")));
            match answer {
                Ok(()) => {
                    self.on_acknowledged(key, kind, write.after, cycle);
                    if bulk {
                        self.last_bulk = Some(started.elapsed());
                    }
                }
                Err(status) if status.code() == Code::InvalidArgument => {
                    self.on_refused(key, kind, cycle, &status);
                }
                Err(status) => {
                    // The kill: the connection breaks, or the call never ends. Any other answer
                    // to a write the store should take is wrong; the write stays in doubt.
                    let killed = matches!(
                        status.code(),
                        Code::Unavailable
                            | Code::Unknown
                            | Code::Cancelled
                            | Code::DeadlineExceeded
                    );
                    if !killed {
                        self.violations.push(Violation {
                            cycle,
                            kind: ViolationKind::WrongAnswer,
                            detail: format!("{key}: {kind:?} answered {status}"),
                        });
                    }
                    self.counts.unacknowledged += 1;
                    return self;
                }
            }
        }
    }

    fn on_acknowledged(&mut self, key: BatchKey, kind: WriteKind, after: Snapshot, cycle: u32) {
        let Some(tracked) = self.batches.get_mut(&key) else {
            return;
        };
        let records = match kind {
            WriteKind::Refused => {
                self.violations.push(Violation {
                    cycle,
                    kind: ViolationKind::WrongAnswer,
                    detail: format!("{key}: a batch with a dangling edge was acknowledged"),
                });
                return;
            }
            WriteKind::Status => {
                self.counts.acknowledged_status_writes += 1;
                1
            }
            WriteKind::Delete => {
                self.counts.acknowledged_batches += 1;
                1
            }
            WriteKind::Insert | WriteKind::Update => {
                self.counts.acknowledged_batches += 1;
                (after.nodes.len() + after.edges.len()) as u64
            }
        };
        self.counts.acknowledged_records += records;
        tracked.pending = None;
        tracked.acknowledged = after;
        tracked.checked = false;
    }

    fn on_refused(&mut self, key: BatchKey, kind: WriteKind, cycle: u32, status: &tonic::Status) {
        if let Some(tracked) = self.batches.get_mut(&key) {
            tracked.pending = None;
        }
        if kind == WriteKind::Refused {
            self.counts.refused += 1;
        } else {
            self.violations.push(Violation {
                cycle,
                kind: ViolationKind::WrongAnswer,
                detail: format!("{key}: refused: {}", status.message()),
            });
        }
    }

    /// The next write of `role`, with the batch it writes tracked; `None` when the role is done.
    fn next_write(&mut self, role: Role, loaded: bool) -> Option<Write> {
        let live: Vec<BatchKey> = self
            .batches
            .values()
            .filter(|tracked| tracked.is_live())
            .map(|tracked| tracked.key)
            .collect();
        match role {
            Role::Bulk { .. } if loaded => None,
            Role::Bulk { load } => match live.first() {
                Some(&key) => Some(self.delete(key)),
                None if load => Some(self.insert(BULK_POSES, false)),
                None => None,
            },
            Role::Steady => {
                if live.len() >= MAX_LIVE {
                    return Some(self.delete(live[0]));
                }
                let roll = self.rng.random_range(0..100);
                let chosen = (!live.is_empty()).then(|| live[self.rng.random_range(0..live.len())]);
                Some(match (roll, chosen) {
                    (0..10, _) => self.insert(STEADY_POSES, true),
                    (10..20, Some(key)) => self.update(key),
                    (20..30, Some(key)) => self.delete(key),
                    (30..65, Some(key)) => self.status(key),
                    _ => self.insert(STEADY_POSES, false),
                })
            }
        }
    }

    fn insert(&mut self, poses: std::ops::Range<u64>, refused: bool) -> Write {
        let key = BatchKey::new(self.index, self.next_sequence);
        self.next_sequence += 1;
        let poses = self.rng.random_range(poses);
        let content = Snapshot::generate(key, poses, &mut self.rng);
        self.batches
            .insert(key, Tracked::new(key, Universe::of(key, poses)));
        let (ops, after, kind) = if refused {
            let ops = workload::refused_ops(key, &content);
            (ops, Snapshot::default(), WriteKind::Refused)
        } else {
            (content.upserts(), content, WriteKind::Insert)
        };
        Write {
            key,
            kind,
            call: Call::Batch(workload::batch_request(ops, &format!("{kind:?}"))),
            after,
        }
    }

    fn update(&mut self, key: BatchKey) -> Write {
        let after = self.acknowledged(key).moved(&mut self.rng);
        Write {
            key,
            kind: WriteKind::Update,
            call: Call::Batch(workload::batch_request(after.upserts(), "update")),
            after,
        }
    }

    fn delete(&mut self, key: BatchKey) -> Write {
        Write {
            key,
            kind: WriteKind::Delete,
            call: Call::Batch(workload::batch_request(workload::delete_ops(key), "delete")),
            after: Snapshot::default(),
        }
    }

    fn status(&mut self, key: BatchKey) -> Write {
        let before = self.acknowledged(key);
        let edges = before.traversable_edge_ids();
        let edge_id = edges[self.rng.random_range(0..edges.len())];
        let blocked = v1::TraversalStatus::Blocked;
        let status = match before
            .edges
            .get(&edge_id)
            .and_then(|edge| edge.relation.as_ref())
        {
            Some(v1::edge::Relation::Traversable(traversable))
                if traversable.status() == blocked =>
            {
                v1::TraversalStatus::Traversable
            }
            _ => blocked,
        };
        Write {
            key,
            kind: WriteKind::Status,
            call: Call::Status(v1::SetEdgeStatusRequest {
                edge_id,
                status: status.into(),
                reason: "crash harness".to_owned(),
            }),
            after: before.with_status(edge_id, status),
        }
    }

    fn acknowledged(&self, key: BatchKey) -> Snapshot {
        self.batches
            .get(&key)
            .map(|tracked| tracked.acknowledged.clone())
            .unwrap_or_default()
    }
}

async fn send(client: &mut Client, call: Call) -> Result<(), tonic::Status> {
    match call {
        Call::Batch(request) => client.scene_graph.apply_batch(request).await.map(drop),
        Call::Status(request) => client.obstructions.set_edge_status(request).await.map(drop),
    }
}
