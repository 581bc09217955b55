//! Running the `spade` binary as a user does, for the test binaries of this crate.

use std::process::{Command, Output};

use serde_json::Value;

/// `spade` with `args`, its log settings left at their defaults.
pub fn spade(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spade"))
        .args(args)
        .env_remove("SPADE_LOG")
        .output()
        .expect("run spade")
}

/// Its stdout as one JSON document, after it succeeded.
pub fn stdout_json(output: &Output) -> Value {
    assert!(
        output.status.success(),
        "spade failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("stdout is one JSON document")
}
