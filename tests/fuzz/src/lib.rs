//! SPADE's fuzz targets on stable Rust: structured random input from proptest for every
//! decoder and validator that reads what a client or a file hands it.
//!
//! Each target (in `tests/fuzz/`) draws mostly valid inputs with targeted corruptions (ids that
//! collide or dangle, non-finite coordinates, bit flips, truncations and splices of valid
//! encodings) and asserts that the code under test neither panics nor hangs, and that every
//! refusal is the crate's typed error. This crate holds what the targets share: how many cases
//! to run and from which seed ([`run`]), a watchdog that turns a hang into a failure, and the
//! byte corruptions ([`corrupted`]).
//!
//! ```text
//! cargo test -p spade-fuzz                                   # CI: 10,000 cases per target
//! SPADE_FUZZ_CASES=1000000 cargo test -p spade-fuzz --release -- --nocapture --test-threads 1
//! SPADE_FUZZ_SEED=7 cargo test -p spade-fuzz goal            # another fixed seed
//! ```

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestError, TestRunner};

/// Cases per target when `SPADE_FUZZ_CASES` is not set: the CI budget.
pub const DEFAULT_CASES: u32 = 10_000;

/// The seed of every target when `SPADE_FUZZ_SEED` is not set, so that CI runs the same inputs
/// each time and a failure replays.
pub const DEFAULT_SEED: u64 = 0x5EAD_F022;

/// A single case that runs longer than this is a hang: the watchdog aborts the process.
pub const HANG_AFTER: Duration = Duration::from_secs(30);

/// What one target's run did.
#[derive(Debug, Clone, Copy)]
pub struct RunSummary {
    /// Cases run (all passed).
    pub cases: u32,
    /// The seed they were drawn from.
    pub seed: u64,
    /// Wall time of the whole run.
    pub elapsed: Duration,
    /// The slowest single case.
    pub slowest: Duration,
}

fn env_number(name: &str) -> Option<u64> {
    let text = std::env::var(name).ok()?;
    let text = text.replace('_', "");
    match text.parse::<u64>() {
        Ok(value) => Some(value),
        Err(_) => {
            eprintln!("{name}={text} is not a number; using the default");
            None
        }
    }
}

/// Cases to run: `SPADE_FUZZ_CASES`, else `default`.
pub fn cases(default: u32) -> u32 {
    env_number("SPADE_FUZZ_CASES")
        .and_then(|cases| u32::try_from(cases).ok())
        .unwrap_or(default)
}

/// The seed: `SPADE_FUZZ_SEED`, else [`DEFAULT_SEED`].
pub fn seed() -> u64 {
    env_number("SPADE_FUZZ_SEED").unwrap_or(DEFAULT_SEED)
}

/// Runs `test` on `cases` inputs of `strategy` drawn from [`seed`], and fails the calling test
/// with proptest's shrunk input if one case fails or panics. Prints the target, count, seed and
/// times (run with `--nocapture` to see them; the soak's figures come from these lines).
///
/// # Panics
/// When a case fails: that is the fuzz test failing. A case that runs past [`HANG_AFTER`]
/// aborts the process after printing the target, seed and case number.
pub fn run<S: Strategy>(
    target: &str,
    cases: u32,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) -> RunSummary {
    let seed = seed();
    let config = Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        // Regressions live as named tests in the crates they belong to, not in persistence
        // files.
        failure_persistence: None,
        max_shrink_time: 120_000,
        ..Config::default()
    };
    let mut runner = TestRunner::new(config);

    let started = Instant::now();
    let case_started_ms = Arc::new(AtomicU64::new(0));
    let case_number = Arc::new(AtomicU64::new(0));
    let finished = Arc::new(AtomicBool::new(false));
    let watchdog = spawn_watchdog(
        target.to_owned(),
        seed,
        started,
        case_started_ms.clone(),
        case_number.clone(),
        finished.clone(),
    );
    let slowest_us = AtomicU64::new(0);
    let outcome = runner.run(&strategy, |input| {
        case_number.fetch_add(1, Ordering::Relaxed);
        let begun = Instant::now();
        case_started_ms.store(millis(started.elapsed()) + 1, Ordering::Relaxed);
        let result = test(input);
        case_started_ms.store(0, Ordering::Relaxed);
        slowest_us.fetch_max(
            u64::try_from(begun.elapsed().as_micros()).unwrap_or(u64::MAX),
            Ordering::Relaxed,
        );
        result
    });
    finished.store(true, Ordering::Relaxed);
    let _ = watchdog.join();
    let summary = RunSummary {
        cases,
        seed,
        elapsed: started.elapsed(),
        slowest: Duration::from_micros(slowest_us.load(Ordering::Relaxed)),
    };
    match outcome {
        Ok(()) => {
            println!(
                "fuzz {target}: {} cases, seed {seed:#x}, {:.1} s, slowest case {:.1} ms",
                summary.cases,
                summary.elapsed.as_secs_f64(),
                summary.slowest.as_secs_f64() * 1e3,
            );
            summary
        }
        Err(TestError::Fail(reason, input)) => {
            panic!("fuzz {target} (seed {seed:#x}) failed: {reason}\nminimal input: {input:#?}")
        }
        Err(TestError::Abort(reason)) => {
            panic!("fuzz {target} (seed {seed:#x}) aborted: {reason}")
        }
    }
}

fn millis(duration: Duration) -> u64 {
    u64::try_from(duration.as_millis()).unwrap_or(u64::MAX)
}

fn spawn_watchdog(
    target: String,
    seed: u64,
    started: Instant,
    case_started_ms: Arc<AtomicU64>,
    case_number: Arc<AtomicU64>,
    finished: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        while !finished.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(200));
            let begun = case_started_ms.load(Ordering::Relaxed);
            if begun == 0 {
                continue;
            }
            let running = millis(started.elapsed()).saturating_sub(begun - 1);
            if running > millis(HANG_AFTER) {
                eprintln!(
                    "fuzz {target} (seed {seed:#x}): case {} has run {running} ms: a hang",
                    case_number.load(Ordering::Relaxed)
                );
                std::process::abort();
            }
        }
    })
}

/// How a valid encoding is damaged.
#[derive(Debug, Clone)]
pub enum Corruption {
    /// Left as it is.
    None,
    /// These bits flipped (bit index modulo the length in bits).
    FlipBits(Vec<usize>),
    /// Cut to this many bytes (modulo the length + 1).
    Truncate(usize),
    /// These bytes set at these offsets (modulo the length).
    Overwrite(Vec<(usize, u8)>),
    /// A stretch moved: bytes `from..from + len` copied over `to..` (offsets modulo the length).
    Splice {
        /// Start of the stretch copied.
        from: usize,
        /// Where it lands.
        to: usize,
        /// How many bytes.
        len: usize,
    },
    /// Bytes appended.
    Extend(Vec<u8>),
}

/// A corruption, mostly small ones (one or a few bits or bytes), which are the ones that get
/// past a first-byte check and reach the decoder's inner paths.
pub fn corruption() -> impl Strategy<Value = Corruption> {
    prop_oneof![
        1 => Just(Corruption::None),
        4 => proptest::collection::vec(any::<usize>(), 1..4).prop_map(Corruption::FlipBits),
        2 => any::<usize>().prop_map(Corruption::Truncate),
        2 => proptest::collection::vec((any::<usize>(), any::<u8>()), 1..4)
            .prop_map(Corruption::Overwrite),
        1 => (any::<usize>(), any::<usize>(), 1usize..64)
            .prop_map(|(from, to, len)| Corruption::Splice { from, to, len }),
        1 => proptest::collection::vec(any::<u8>(), 1..32).prop_map(Corruption::Extend),
    ]
}

/// `bytes` with `corruption` applied.
pub fn corrupted(bytes: &[u8], corruption: &Corruption) -> Vec<u8> {
    let mut out = bytes.to_vec();
    let len = out.len();
    match corruption {
        Corruption::None => {}
        Corruption::FlipBits(bits) => {
            if len > 0 {
                for bit in bits {
                    let bit = bit % (len * 8);
                    if let Some(byte) = out.get_mut(bit / 8) {
                        *byte ^= 1 << (bit % 8);
                    }
                }
            }
        }
        Corruption::Truncate(at) => out.truncate(at % (len + 1)),
        Corruption::Overwrite(writes) => {
            if len > 0 {
                for (at, value) in writes {
                    if let Some(byte) = out.get_mut(at % len) {
                        *byte = *value;
                    }
                }
            }
        }
        Corruption::Splice { from, to, len: run } => {
            if len > 0 {
                let from = from % len;
                let to = to % len;
                let run = (*run).min(len - from).min(len - to);
                let stretch = bytes.get(from..from + run).unwrap_or_default().to_vec();
                if let Some(place) = out.get_mut(to..to + run) {
                    place.copy_from_slice(&stretch);
                }
            }
        }
        Corruption::Extend(tail) => out.extend_from_slice(tail),
    }
    out
}

/// A coordinate: mostly ordinary metres, sometimes an edge case (NaN, infinities, huge,
/// negative zero, subnormal).
pub fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -1_000.0..1_000.0f64,
        1 => prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(f64::MAX),
            Just(f64::MIN),
            Just(-0.0),
            Just(f64::MIN_POSITIVE / 2.0),
            Just(1e300),
        ],
        1 => any::<f64>(),
    ]
}

/// A short text, mostly plain names, sometimes empty, blank, non-ASCII or long.
pub fn text() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => "[a-z][a-z0-9-]{0,12}",
        1 => Just(String::new()),
        1 => "[ \t\n]{1,3}",
        1 => "\\PC{1,16}",
        1 => (4090usize..4100).prop_map(|len| "x".repeat(len)),
    ]
}
