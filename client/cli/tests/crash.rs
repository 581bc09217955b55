//! The crash harness (`spade-crash`) against this crate's `spade` binary: cargo builds it for
//! these tests and names it in `CARGO_BIN_EXE_spade`, so the harness never kills a stale build.
//!
//! `SPADE_CRASH_SEED` replays a run's kill schedule and batches; `SPADE_CRASH_CYCLES` sets the
//! cycle count of either test.

use std::path::Path;
use std::process::Command;

fn spade() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_spade"))
}

fn run_harness(default_cycles: u32) {
    let config = spade_crash::CrashConfig::from_env(spade(), default_cycles).expect("config");
    let report = spade_crash::run(&config).expect("the harness ran");
    eprintln!("{report}");
    assert!(report.is_clean(), "broken promises: see the report above");
    assert_eq!(report.cycles, config.cycles);
}

#[test]
fn acknowledged_writes_survive_sigkill_at_random_moments() {
    run_harness(20);
}

#[test]
#[ignore = "long: 1,000 kill cycles (SPADE_CRASH_CYCLES sets the count)"]
fn acknowledged_writes_survive_a_thousand_sigkills() {
    run_harness(1_000);
}

/// A store that cannot be opened: `spade serve` fails without announcing that it serves it.
#[test]
fn serve_announces_only_a_store_it_has_opened() {
    let folder = tempfile::tempdir().expect("tempdir");
    let not_a_folder = folder.path().join("file");
    std::fs::write(&not_a_folder, b"not a store").expect("write a file");
    let output = Command::new(spade())
        .arg("serve")
        .arg("--db")
        .arg(&not_a_folder)
        .args(["--addr", "127.0.0.1:0"])
        .env_remove("SPADE_LOG")
        .output()
        .expect("run spade serve");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(!stderr.contains("serving"), "{stderr}");
    assert!(
        stderr.contains("cannot") || stderr.contains("error"),
        "{stderr}"
    );
}
