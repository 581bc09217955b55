//! The soak suite's quick run, as a user runs it: the binary serves the store from a process of
//! its own and loads it with 32 clients; every answer but the deliberate errors is OK, and the
//! server's metrics endpoint counted exactly the calls the clients made.

use std::process::Command;

#[test]
fn the_quick_soak_answers_every_call_and_the_server_counts_them_all() {
    let work = tempfile::tempdir().expect("a folder");
    let output = Command::new(env!("CARGO_BIN_EXE_spade-bench"))
        .args(["--suite", "soak", "--quick", "--work-dir"])
        .arg(work.path())
        .env_remove("SPADE_LOG")
        .output()
        .expect("run spade-bench");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let document: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("one JSON document");
    let soak = &document["soak"];
    assert_eq!(soak["clients"], 32);
    assert_eq!(soak["unexpected_errors"], 0, "{soak:#}");
    assert_eq!(soak["server_counts_match"], true, "{soak:#}");
    assert!(
        soak["deliberate_errors"].as_u64().expect("a count") > 0,
        "{soak:#}"
    );
    assert!(
        soak["navigations"].as_u64().expect("a count") > 0,
        "{soak:#}"
    );
    let rpcs = soak["rpcs"].as_array().expect("rows");
    for rpc in [
        "spade.v1.Planner/Plan",
        "spade.v1.Planner/Navigate",
        "spade.v1.SceneGraph/ApplyBatch",
        "spade.v1.Obstructions/SetEdgeStatus",
        "spade.v1.Obstructions/ReportObstacle",
        "spade.v1.SceneGraph/GetNode",
    ] {
        let row = rpcs
            .iter()
            .find(|row| row["rpc"] == rpc)
            .unwrap_or_else(|| panic!("no row for {rpc}: {soak:#}"));
        assert!(row["calls"].as_u64().expect("calls") > 0, "{row:#}");
        assert_eq!(
            row["server_calls"].as_f64(),
            row["calls"].as_f64(),
            "{row:#}"
        );
    }
    let resources = soak["resources"].as_array().expect("readings");
    assert!(resources.len() >= 2);
    assert!(
        resources
            .iter()
            .all(|reading| reading["fds"].as_u64() > Some(0))
    );
}
