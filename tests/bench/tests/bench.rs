//! The `spade-bench` binary as a user runs it: its help and its errors.

use std::process::{Command, Output};

fn spade_bench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spade-bench"))
        .args(args)
        .env_remove("SPADE_LOG")
        .output()
        .expect("run spade-bench")
}

#[test]
fn the_help_lists_every_suite_and_no_internal_mode() {
    let output = spade_bench(&["--help"]);
    assert!(output.status.success(), "{output:?}");
    let help = String::from_utf8_lossy(&output.stdout);
    for suite in [
        "storage",
        "planner",
        "mission",
        "peers",
        "cold",
        "replanning",
        "grpc",
        "all",
    ] {
        assert!(
            help.contains(&format!("- {suite}:")),
            "{suite} missing: {help}"
        );
    }
    assert!(!help.contains("cold-child"), "{help}");
}

#[test]
fn a_cold_child_without_its_store_is_a_one_line_error() {
    let output = spade_bench(&["--cold-child", "snapshots"]);
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("--work-dir"), "{stderr}");
}
