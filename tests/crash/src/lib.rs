//! SPADE's crash harness: a real `spade serve` on a fresh store, killed with SIGKILL again and
//! again while writers send it batches and status writes, and the promises of the write path
//! checked after every restart.
//!
//! Each cycle starts `spade serve` on the store the last kill left, reads back every batch the
//! writers have written, lets three steady writers (inserts, updates, status writes, cascade
//! deletes, batches meant to be refused) and one bulk writer (a batch of several thousand
//! operations) run, and kills the server at a moment drawn from the seed: while it opens the
//! store, while the writers write, or while a bulk batch is in flight. Then `spade check` runs
//! on a copy of the store as the kill left it. The promises:
//!
//! * every acknowledged write is there, value for value ([`ViolationKind::Lost`] otherwise);
//! * a write refused or left without an answer by the kill is stored whole or not at all
//!   ([`ViolationKind::Partial`]);
//! * `spade check` finds the store consistent ([`ViolationKind::CheckFailed`]);
//! * the store reopens ([`HarnessError::NotServing`]).
//!
//! The seed decides the kill moments and every batch's content; the interleaving of writers and
//! kill is the machine's, so a replay with the same seed runs the same schedule, not
//! necessarily the same interleaving.
//!
//! ```no_run
//! # fn run() -> Result<(), spade_crash::HarnessError> {
//! let config = spade_crash::CrashConfig::from_env(std::path::Path::new("target/debug/spade"), 20)?;
//! let report = spade_crash::run(&config)?;
//! assert!(report.is_clean(), "{report}");
//! # Ok(())
//! # }
//! ```

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spade_client::Client;
use tokio::sync::oneshot;

mod model;
pub mod process;
mod report;
pub mod verify;
pub mod workload;
mod writer;

pub use model::{Violation, ViolationKind};
pub use process::copy_dir;
pub use report::Report;
pub use writer::WriteCounts;

use model::Outcome;
use process::Server;
use writer::{Role, Writer};

/// A long run says how far it is every this many cycles.
const PROGRESS_EVERY: u32 = 100;

/// Steady writers of a run, besides its bulk writer.
const STEADY_WRITERS: usize = 3;

/// How long to wait for a bulk batch to go out before the kill is placed anyway.
const BULK_SEND_WAIT: Duration = Duration::from_secs(10);

/// The most time writers get before the kill, in a cycle that kills during writes.
const WRITE_WINDOW: Duration = Duration::from_millis(600);

/// What can stop a run before it has a report.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// A file or process operation of the harness failed.
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    /// A restarted server did not come up: the store does not reopen.
    #[error("the server did not serve ({why}); its last lines:\n{stderr}")]
    NotServing { why: String, stderr: String },
    /// A call the harness needs failed (not a write: those are the experiment).
    #[error("{call}: {status}")]
    Rpc {
        call: &'static str,
        status: tonic::Status,
    },
    /// An environment variable does not parse.
    #[error("{name}={value:?} is not a number")]
    Env { name: &'static str, value: String },
}

impl HarnessError {
    fn io(what: impl Into<String>, source: std::io::Error) -> HarnessError {
        HarnessError::Io {
            what: what.into(),
            source,
        }
    }
}

/// What a run does.
#[derive(Clone, Debug)]
pub struct CrashConfig {
    /// The `spade` binary.
    pub spade: PathBuf,
    /// Kill-and-restart cycles.
    pub cycles: u32,
    /// The seed of the kill moments and the batches.
    pub seed: u64,
    /// `spade check` after every this many kills (1: after each).
    pub check_every: u32,
}

impl CrashConfig {
    /// A run of `spade` with `cycles` cycles, unless `SPADE_CRASH_CYCLES` gives another count;
    /// the seed from `SPADE_CRASH_SEED`, else from the clock; `spade check` after every kill,
    /// unless `SPADE_CRASH_CHECK_EVERY` says every how many.
    ///
    /// # Errors
    /// [`HarnessError::Env`] for a variable that is not a number.
    pub fn from_env(spade: &Path, cycles: u32) -> Result<CrashConfig, HarnessError> {
        let clock = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |since| since.as_nanos() as u64);
        Ok(CrashConfig {
            spade: spade.to_owned(),
            cycles: env_number("SPADE_CRASH_CYCLES")?.unwrap_or(cycles),
            seed: env_number("SPADE_CRASH_SEED")?.unwrap_or(clock),
            check_every: env_number("SPADE_CRASH_CHECK_EVERY")?.unwrap_or(1).max(1),
        })
    }
}

fn writer_failed(error: tokio::task::JoinError) -> HarnessError {
    HarnessError::io("a writer task failed", std::io::Error::other(error))
}

fn env_number<T: std::str::FromStr>(name: &'static str) -> Result<Option<T>, HarnessError> {
    match std::env::var(name) {
        Ok(value) => value
            .trim()
            .parse()
            .map(Some)
            .map_err(|_| HarnessError::Env { name, value }),
        Err(_) => Ok(None),
    }
}

/// Runs the harness on a fresh store in a temporary folder. The seed is printed first, so that
/// a run that fails can be replayed.
///
/// # Errors
/// [`HarnessError`] if the run cannot go on: a store that does not reopen, a process that does
/// not start. Broken promises are not errors: they are the report's violations.
pub fn run(config: &CrashConfig) -> Result<Report, HarnessError> {
    eprintln!(
        "crash harness: seed {}, {} cycles (replay: SPADE_CRASH_SEED={} SPADE_CRASH_CYCLES={})",
        config.seed, config.cycles, config.seed, config.cycles
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|source| HarnessError::io("start the async runtime", source))?;
    let folder =
        tempfile::tempdir().map_err(|source| HarnessError::io("temporary folder", source))?;
    let mut run = Run::new(config, folder.path().join("store"));
    runtime.block_on(run.all_cycles())?;
    Ok(run.report)
}

/// When a cycle kills the server.
#[derive(Clone, Copy, Debug)]
enum KillDuring {
    /// This long after its start: while it opens the store, or just after.
    Open(Duration),
    /// This long after the writers start.
    Writes(Duration),
    /// This fraction of a bulk batch's time after it goes out; the first bulk batch of a run
    /// is let finish, to time it, and the kill falls during the writes after it.
    Bulk(f64),
}

struct Run<'a> {
    config: &'a CrashConfig,
    db: PathBuf,
    rng: ChaCha8Rng,
    writers: Vec<Writer>,
    report: Report,
    /// How long a bulk batch takes to its acknowledgement, once one has been timed.
    bulk_estimate: Option<Duration>,
    /// The last cycle's kill, named in the violations the next read-back finds.
    last_kill: Option<(u32, KillDuring)>,
}

impl<'a> Run<'a> {
    fn new(config: &'a CrashConfig, db: PathBuf) -> Run<'a> {
        Run {
            config,
            db,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            writers: (0..=STEADY_WRITERS)
                .map(|index| Writer::new(index, config.seed))
                .collect(),
            report: Report {
                seed: config.seed,
                ..Report::default()
            },
            bulk_estimate: None,
            last_kill: None,
        }
    }

    async fn all_cycles(&mut self) -> Result<(), HarnessError> {
        for cycle in 0..self.config.cycles {
            self.cycle(cycle).await?;
            self.report.cycles = cycle + 1;
            if self.config.cycles > PROGRESS_EVERY
                && self.report.cycles.is_multiple_of(PROGRESS_EVERY)
            {
                let (p50, max) = self.report.restart_p50_max();
                eprintln!(
                    "crash harness: {} cycles, {} batches and {} status writes acknowledged, {} violations, restart p50 {} ms max {} ms",
                    self.report.cycles,
                    self.report.writes.acknowledged_batches,
                    self.report.writes.acknowledged_status_writes,
                    self.report.violations.len(),
                    p50.as_millis(),
                    max.as_millis()
                );
            }
        }
        // The last kill's store, read back once more.
        let mut server = Server::start(&self.config.spade, &self.db)?;
        let client = self.serving(&mut server).await?;
        self.verify(self.config.cycles, &client).await?;
        server.kill()?;
        self.check(self.config.cycles, true)
    }

    /// One restart, read-back, write and kill.
    async fn cycle(&mut self, cycle: u32) -> Result<(), HarnessError> {
        let kill = self.draw_kill();
        let mut server = Server::start(&self.config.spade, &self.db)?;
        if let KillDuring::Open(after) = kill {
            self.report.kills_during_open += 1;
            tokio::time::sleep(after).await;
            server.kill()?;
            self.last_kill = Some((cycle, kill));
            return self.check(cycle, false);
        }
        let client = self.serving(&mut server).await?;
        self.verify(cycle, &client).await?;
        let (bulk_sent, bulk_went) = oneshot::channel();
        let mut bulk_sent = Some(bulk_sent);
        let mut running = Vec::new();
        let mut finished = Vec::new();
        for writer in std::mem::take(&mut self.writers) {
            let role = if writer.index == STEADY_WRITERS {
                Role::Bulk {
                    load: matches!(kill, KillDuring::Bulk(_)),
                }
            } else {
                Role::Steady
            };
            let sent = if role == Role::Steady {
                None
            } else {
                bulk_sent.take()
            };
            running.push(tokio::spawn(writer.run(client.clone(), role, cycle, sent)));
        }
        match kill {
            KillDuring::Open(_) => {}
            KillDuring::Writes(after) => {
                self.report.kills_during_writes += 1;
                tokio::time::sleep(after).await;
            }
            KillDuring::Bulk(fraction) => {
                let sent = tokio::time::timeout(BULK_SEND_WAIT, bulk_went).await;
                match (self.bulk_estimate, sent) {
                    (Some(took), Ok(Ok(sent))) => {
                        self.report.kills_during_bulk += 1;
                        let at = sent + took.mul_f64(fraction);
                        tokio::time::sleep_until(tokio::time::Instant::from_std(at)).await;
                    }
                    (None, _) | (_, Ok(Err(_)) | Err(_)) => {
                        // Time the bulk batch: let it finish, kill the writes after it.
                        self.report.kills_during_writes += 1;
                        if let Some(bulk) = running.pop() {
                            finished.push(bulk.await.map_err(writer_failed)?);
                        }
                        tokio::time::sleep(WRITE_WINDOW.mul_f64(fraction / 2.0)).await;
                    }
                }
            }
        }
        server.kill()?;
        self.last_kill = Some((cycle, kill));
        for writer in running {
            self.writers.push(writer.await.map_err(writer_failed)?);
        }
        self.writers.append(&mut finished);
        self.writers.sort_by_key(|writer| writer.index);
        self.check(cycle, false)
    }

    fn draw_kill(&mut self) -> KillDuring {
        let roll = self.rng.random_range(0..100);
        let open = self
            .report
            .restart_p50_max()
            .0
            .max(Duration::from_millis(50));
        match roll {
            0..15 => KillDuring::Open(open.mul_f64(self.rng.random_range(0.0..1.2))),
            15..35 => KillDuring::Bulk(self.rng.random_range(0.0..1.1)),
            _ => KillDuring::Writes(WRITE_WINDOW.mul_f64(self.rng.random_range(0.0..1.0))),
        }
    }

    /// Waits for `server` to answer, counts the restart, and connects.
    async fn serving(&mut self, server: &mut Server) -> Result<Client, HarnessError> {
        let (addr, took) = server.wait_serving().await?;
        self.report.restarts.push(took);
        Client::connect(&format!("http://{addr}"))
            .await
            .map_err(|error| HarnessError::Rpc {
                call: "connect",
                status: tonic::Status::unavailable(error.to_string()),
            })
    }

    /// Reads back every batch the writers know of and settles each: as acknowledged, the write
    /// in doubt committed whole, or a violation.
    async fn verify(&mut self, cycle: u32, client: &Client) -> Result<(), HarnessError> {
        let universes: Vec<_> = self
            .writers
            .iter()
            .flat_map(|writer| writer.batches.values())
            .map(|tracked| (tracked.key, tracked.universe.clone()))
            .collect();
        let mut stored = match verify::read(client, &universes).await {
            Ok(stored) => stored,
            Err(status) => {
                self.report.violations.push(Violation {
                    cycle,
                    kind: ViolationKind::Unreadable,
                    detail: format!("a read after the restart failed: {status}"),
                });
                return Ok(());
            }
        };
        let bulk_killed = matches!(self.last_kill, Some((_, KillDuring::Bulk(_))));
        for writer in &mut self.writers {
            self.report.violations.append(&mut writer.violations);
            match writer.last_bulk.take() {
                Some(took) => {
                    self.bulk_estimate = Some(took);
                    self.report.bulk_took = Some(took);
                    self.report.bulk_batches += 1;
                }
                // Killed before its answer: it may take longer than thought, and the kills
                // should reach its end too.
                None if bulk_killed && writer.index == STEADY_WRITERS => {
                    self.bulk_estimate = self.bulk_estimate.map(|took| took.mul_f64(1.25));
                }
                None => {}
            }
            for tracked in writer.batches.values_mut() {
                let found = stored.remove(&tracked.key).unwrap_or_default();
                match model::resolve(tracked, found) {
                    Outcome::AsAcknowledged { had_pending: true } => {
                        self.report.in_doubt_absent += 1;
                    }
                    Outcome::AsAcknowledged { had_pending: false } => {}
                    Outcome::PendingCommitted => self.report.in_doubt_committed += 1,
                    Outcome::Broken(kind, detail) => {
                        let detail = match self.last_kill {
                            Some((killed, kill)) => {
                                format!("{detail}; after the kill of cycle {killed}: {kill:?}")
                            }
                            None => detail,
                        };
                        self.report.violations.push(Violation {
                            cycle,
                            kind,
                            detail,
                        });
                    }
                }
            }
            // A batch checked absent has nothing left to prove.
            writer
                .batches
                .retain(|_, tracked| !(tracked.checked && tracked.acknowledged.is_absent()));
        }
        Ok(())
    }

    /// `spade check` on what the kill of `cycle` left, every `check_every` cycles (and when
    /// `always`); then the run's counts are brought up to date.
    fn check(&mut self, cycle: u32, always: bool) -> Result<(), HarnessError> {
        self.report.writes = WriteCounts::default();
        for writer in &self.writers {
            self.report.writes.add(&writer.counts);
        }
        if !always && !(cycle + 1).is_multiple_of(self.config.check_every) {
            return Ok(());
        }
        if !self.db.join("conf").is_file() && self.report.writes.acknowledged_batches == 0 {
            // Killed before the first open made the store: there is nothing to check yet.
            return Ok(());
        }
        self.report.checks += 1;
        let outcome = process::check_copy(&self.config.spade, &self.db)?;
        if !outcome.clean {
            self.report.violations.push(Violation {
                cycle,
                kind: ViolationKind::CheckFailed,
                detail: outcome.output,
            });
        }
        Ok(())
    }
}
