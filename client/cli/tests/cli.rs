//! The `spade` binary as a user runs it: output, exit codes, errors.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;
use spade_model::{Layer, RelationKind};
use spade_sim::{City, CityConfig};

mod support;

use support::{spade, stdout_json};

/// Exit code 2 and exactly one line on stderr, which contains `needle`.
fn assert_one_line_error(output: &Output, needle: &str) {
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(stderr.trim_end().lines().count(), 1, "stderr: {stderr}");
    assert!(
        stderr.contains(needle),
        "stderr {stderr:?} lacks {needle:?}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

fn generate(db: &Path, targets: usize, seed: u64, extra_edges: u32) -> Value {
    stdout_json(&spade(&[
        "generate",
        "--db",
        &db.display().to_string(),
        "--targets",
        &targets.to_string(),
        "--seed",
        &seed.to_string(),
        "--extra-edges",
        &extra_edges.to_string(),
        "--json",
    ]))
}

#[test]
fn generate_then_stats_report_the_generated_city() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("city");
    let generated = generate(&db, 12, 5, 2);
    let stats = stdout_json(&spade(&[
        "stats",
        "--db",
        &db.display().to_string(),
        "--json",
    ]));
    assert_eq!(generated, stats);

    let city = City::generate(&CityConfig {
        targets: 12,
        seed: 5,
        extra_edges: 2,
    });
    let counts = city.counts();
    assert_eq!(stats["schema_version"], spade_storage::SCHEMA_VERSION);
    assert!(stats["revision"].as_u64().expect("revision") >= 1);
    for (layer, key) in [
        (Layer::Target, "target"),
        (Layer::Level, "level"),
        (Layer::Pose, "pose"),
        (Layer::Feature, "feature"),
    ] {
        assert_eq!(stats["nodes"][key], counts.nodes_in(layer) as u64, "{key}");
    }
    for (relation, key) in [
        (RelationKind::Symbolic, "symbolic"),
        (RelationKind::Traversable, "traversable"),
        (RelationKind::Observational, "observational"),
    ] {
        assert_eq!(
            stats["edges"][key],
            counts.edges_of(relation) as u64,
            "{key}"
        );
    }
    // The global graph: target-target traversable edges for path finding, target observations
    // (plus the K extras of each traversable one) for the other two modes.
    let global_traversable = city
        .edges
        .iter()
        .filter(|edge| edge.relation.kind() == RelationKind::Traversable)
        .filter(|edge| city.nodes[(edge.src.0 - 1) as usize].layer() == Layer::Target)
        .count() as u64;
    assert_eq!(
        stats["projected_global"]["path_finding"],
        global_traversable
    );
    assert!(
        stats["projected_global"]["anomaly_detection"]
            .as_u64()
            .expect("n")
            > 0
    );
    assert_eq!(
        stats["projected_global"]["anomaly_detection"],
        stats["projected_global"]["scene_understanding"],
        "no symbolic edges between targets in generated cities"
    );

    let check = spade(&["check", "--db", &db.display().to_string(), "--json"]);
    assert_eq!(stdout_json(&check)["consistent"], true);
}

#[test]
fn nodes_filters_and_sorts_by_id() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("city");
    generate(&db, 6, 1, 0);
    let db = db.display().to_string();

    let targets = stdout_json(&spade(&[
        "nodes", "--db", &db, "--layer", "target", "--json",
    ]));
    let targets = targets.as_array().expect("array");
    assert_eq!(targets.len(), 6);
    let ids: Vec<u64> = targets
        .iter()
        .map(|node| node["id"].as_u64().expect("id"))
        .collect();
    let mut sorted = ids.clone();
    sorted.sort_unstable();
    assert_eq!(ids, sorted);
    for node in targets {
        assert_eq!(node["layer"], "target");
        assert!(node["parent"].is_null());
        assert_eq!(node["position"].as_array().expect("xyz").len(), 3);
        assert!(node["class"].is_string() && node["name"].is_string());
    }

    let first = ids[0].to_string();
    let levels = stdout_json(&spade(&[
        "nodes", "--db", &db, "--parent", &first, "--json",
    ]));
    let levels = levels.as_array().expect("array");
    assert!(!levels.is_empty());
    assert!(
        levels
            .iter()
            .all(|node| node["layer"] == "level" && node["parent"] == ids[0])
    );

    let named = stdout_json(&spade(&[
        "nodes", "--db", &db, "--parent", &first, "--name", "level-0", "--json",
    ]));
    assert_eq!(named.as_array().expect("array").len(), 1);
    assert_eq!(named[0]["name"], "level-0");

    let everywhere = stdout_json(&spade(&[
        "nodes", "--db", &db, "--name", "level-0", "--json",
    ]));
    assert_eq!(
        everywhere.as_array().expect("array").len(),
        6,
        "one Level-0 per target"
    );
}

#[test]
fn a_reader_that_stops_reading_ends_spade_quietly() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;

    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("city");
    generate(&db, 120, 3, 0);
    // A listing far larger than a pipe's buffer: `spade nodes` is still printing when the
    // reader goes away, as with `spade nodes --db DIR | head -1`.
    let mut child = Command::new(env!("CARGO_BIN_EXE_spade"))
        .args(["nodes", "--db", &db.display().to_string()])
        .env_remove("SPADE_LOG")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run spade");
    let mut first = String::new();
    BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut first)
        .expect("the first line");
    assert!(first.contains("target"), "{first:?}");
    let output = child.wait_with_output().expect("spade ends");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(output.status.success(), "{output:?}");
}

#[test]
fn bad_arguments_and_missing_stores_are_one_line_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("nothing-here").display().to_string();
    assert_one_line_error(
        &spade(&["stats", "--db", &missing, "--json"]),
        "no SPADE store",
    );
    assert_one_line_error(&spade(&["nodes", "--db", &missing]), "no SPADE store");
    assert!(
        !Path::new(&missing).exists(),
        "reading must not create a store"
    );

    assert_one_line_error(
        &spade(&["generate", "--db", &missing, "--targets", "many"]),
        "--targets",
    );
    assert_one_line_error(&spade(&["stats"]), "--db");
    assert_one_line_error(&spade(&["frobnicate"]), "frobnicate");
    assert!(spade(&["--help"]).status.success());

    let db = dir.path().join("city");
    generate(&db, 2, 1, 0);
    let db = db.display().to_string();
    assert_one_line_error(
        &spade(&["nodes", "--db", &db, "--layer", "room"]),
        "unknown layer \"room\"",
    );
    assert_one_line_error(
        &spade(&["nodes", "--db", &db, "--parent", "999999"]),
        "--parent 999999: no such node",
    );
    assert_one_line_error(
        &spade(&["generate", "--db", &db, "--targets", "3"]),
        "already holds a map",
    );
}

#[test]
fn a_corrupt_store_is_a_one_line_error_not_a_panic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("city");
    generate(&db, 3, 1, 1);
    // Overwrite the middle of sled's data file with garbage.
    let data = db.join("db");
    let mut bytes = std::fs::read(&data).expect("read db file");
    let start = bytes.len() / 3;
    let end = (start + 4096).min(bytes.len());
    for byte in &mut bytes[start..end] {
        *byte = 0xA5;
    }
    std::fs::write(&data, &bytes).expect("write garbage");
    let output = spade(&["stats", "--db", &db.display().to_string(), "--json"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    if output.status.success() {
        // sled may recover to the last intact state: then the store must still be consistent.
        let check = spade(&["check", "--db", &db.display().to_string(), "--json"]);
        assert!(!String::from_utf8_lossy(&check.stderr).contains("panicked"));
    } else {
        assert_one_line_error(&output, "spade: error:");
    }

    let not_a_store = dir.path().join("conf-only");
    std::fs::create_dir_all(&not_a_store).expect("mkdir");
    std::fs::write(not_a_store.join("conf"), b"\x00\x01garbage").expect("write");
    let output = spade(&["stats", "--db", &not_a_store.display().to_string()]);
    assert_one_line_error(&output, "spade: error:");
}

#[test]
fn small_batches_never_split_a_target_from_its_transition_level() {
    // Regression: with batches cut by record count alone, a Target could land in one batch and
    // the Level it names as its transition level in the next, and the ingest failed.
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("city").display().to_string();
    let output = spade(&[
        "generate",
        "--db",
        &db,
        "--targets",
        "3",
        "--batch-records",
        "1",
        "--json",
    ]);
    let stats = stdout_json(&output);
    assert_eq!(stats["nodes"]["target"], 3);
    assert!(
        stats["revision"].as_u64().expect("revision") > 3,
        "many small batches"
    );
}

#[test]
fn plan_prints_a_route_from_each_planner_and_names_what_is_wrong() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("city");
    generate(&db, 9, 4, 2);
    let db = db.display().to_string();
    let targets = stdout_json(&spade(&[
        "nodes", "--db", &db, "--layer", "target", "--json",
    ]));
    let last = targets.as_array().and_then(|t| t.last()).expect("targets")["name"]
        .as_str()
        .expect("name")
        .to_owned();
    let first = targets[0]["id"].as_u64().expect("id").to_string();
    let level = stdout_json(&spade(&[
        "nodes", "--db", &db, "--parent", &first, "--name", "level-0", "--json",
    ]));
    let level = level[0]["id"].as_u64().expect("level").to_string();
    let pose = stdout_json(&spade(&[
        "nodes", "--db", &db, "--parent", &level, "--name", "pose-0", "--json",
    ]));
    let position: Vec<f64> = pose[0]["position"]
        .as_array()
        .expect("xyz")
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect();
    let from = format!("{},{},{},0.5", position[0], position[1], position[2]);
    let goal = format!("GoTo {last}");

    let mut costs = Vec::new();
    for planner in ["spade", "flat", "flat-subsampled"] {
        let route = stdout_json(&spade(&[
            "plan",
            "--db",
            &db,
            "--from",
            &from,
            &goal,
            "--planner",
            planner,
            "--json",
        ]));
        assert_eq!(route["planner"], planner);
        let poses = route["poses"].as_array().expect("poses");
        assert_eq!(
            poses[0], pose[0]["id"],
            "{planner} starts at the localised pose"
        );
        assert_eq!(route["targets"][0].as_u64().expect("id").to_string(), first);
        for key in ["edges_exposed", "nodes_settled", "micros"] {
            assert!(route[key].is_u64(), "{planner} {key}");
        }
        costs.push(route["cost"].as_f64().expect("cost"));
    }
    assert!(
        (costs[1] - costs[2]).abs() < 1e-9,
        "flat and flat-subsampled agree: {costs:?}"
    );
    assert!(
        costs[0] >= costs[1] - 1e-9,
        "spade is never below the optimum: {costs:?}"
    );

    let with_alternatives = stdout_json(&spade(&[
        "plan",
        "--db",
        &db,
        "--from",
        &from,
        &goal,
        "--alternatives",
        "2",
        "--json",
    ]));
    assert!(with_alternatives["alternatives"].is_array());

    let typo = format!("GoTo {}x", last);
    assert_one_line_error(
        &spade(&["plan", "--db", &db, "--from", &from, &typo]),
        "closest:",
    );
    assert_one_line_error(
        &spade(&["plan", "--db", &db, "--from", &from, "GoTo level-0 of"]),
        "column",
    );
    assert_one_line_error(
        &spade(&["plan", "--db", &db, "--from", "5000,5000,0", &goal]),
        "farther than",
    );
    assert_one_line_error(
        &spade(&["plan", "--db", &db, "--from", "1,nan,0", &goal]),
        "y is \"nan\"",
    );
    assert_one_line_error(
        &spade(&[
            "plan",
            "--db",
            &db,
            "--from",
            &from,
            &goal,
            "--planner",
            "astar",
        ]),
        "astar",
    );
}

/// `spade simulate --json`: one JSON record per line, the summary last.
fn simulate_json(db: &str, strategy: &str) -> (Vec<Value>, Value) {
    let output = spade(&[
        "simulate",
        "--db",
        db,
        "--goals",
        "3",
        "--obstructions",
        "4",
        "--seed",
        "2",
        "--strategy",
        strategy,
        "--json",
    ]);
    assert_eq!(
        output.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let mut lines: Vec<Value> = String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(|line| serde_json::from_str(line).expect("each line is one JSON record"))
        .collect();
    let summary = lines.pop().expect("a summary line");
    (lines, summary)
}

#[test]
fn simulate_prints_one_record_per_event_then_a_summary() {
    let dir = tempfile::tempdir().expect("tempdir");
    for strategy in ["spade", "global"] {
        let db = dir.path().join(strategy);
        generate(&db, 16, 2, 1);
        let db = db.display().to_string();
        let (events, summary) = simulate_json(&db, strategy);
        assert_eq!(summary["strategy"], strategy);
        assert_eq!(summary["goals"], 3);
        let reached = summary["reached"].as_u64().expect("reached");
        let unreachable = summary["unreachable"].as_u64().expect("unreachable");
        assert_eq!(reached + unreachable, 3, "{summary}");
        assert_eq!(summary["collisions"], 0);
        assert_eq!(summary["blocked_traversals"], 0);
        let counts = &summary["counts"];
        let mut total = 0;
        for kind in [
            "plan",
            "geometric-detour",
            "local-replan",
            "global-replan",
            "reached",
            "unreachable",
        ] {
            let count = counts[kind].as_u64().expect("every kind counted");
            let logged = events.iter().filter(|event| event["kind"] == kind).count();
            assert_eq!(count as usize, logged, "{kind}");
            total += count;
        }
        assert_eq!(total as usize, events.len());
        assert_eq!(counts["reached"].as_u64(), Some(reached));
        let micros: u64 = events
            .iter()
            .map(|event| event["micros"].as_u64().expect("micros"))
            .sum();
        assert_eq!(summary["planning_micros"].as_u64(), Some(micros));
        for event in &events {
            assert!(
                event["step"].is_u64() && event["edges_exposed"].is_u64(),
                "{event}"
            );
        }
        let steps: Vec<u64> = events
            .iter()
            .filter_map(|event| event["step"].as_u64())
            .collect();
        assert!(steps.windows(2).all(|pair| pair[0] <= pair[1]), "{steps:?}");
    }
}

#[test]
fn simulate_refuses_an_unknown_strategy_on_one_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("city");
    generate(&db, 4, 1, 0);
    let db = db.display().to_string();
    assert_one_line_error(
        &spade(&["simulate", "--db", &db, "--strategy", "teleport"]),
        "unknown strategy `teleport`",
    );
    let missing = dir.path().join("nothing-here").display().to_string();
    assert_one_line_error(
        &spade(&["simulate", "--db", &missing, "--json"]),
        "no SPADE store",
    );
}

#[test]
fn demo_runs_a_mission_over_grpc_and_writes_its_svg() {
    let dir = tempfile::tempdir().expect("temporary folder");
    let svg = dir.path().join("mission.svg");
    let svg_arg = svg.to_str().expect("utf-8 path");
    let output = spade(&[
        "demo",
        "--targets",
        "30",
        "--goals",
        "2",
        "--obstructions",
        "10",
        "--out",
        svg_arg,
    ]);
    assert!(
        output.status.success(),
        "demo failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains("2 reached, 0 unreachable, of 2"),
        "{stdout}"
    );
    assert!(stdout.contains("SVG of the mission:"), "{stdout}");
    let drawing = std::fs::read_to_string(&svg).expect("the SVG is written");
    assert!(
        drawing.starts_with("<svg") && drawing.contains("<polyline"),
        "{drawing:.200}"
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("event") && stderr.contains("reached"),
        "{stderr}"
    );
}

#[test]
fn remote_commands_without_a_server_are_one_line_errors() {
    let output = spade(&["stats", "--addr", "127.0.0.1:1"]);
    assert_one_line_error(&output, "cannot connect to 127.0.0.1:1");
    let output = spade(&["plan", "--addr", "127.0.0.1:1", "--from", "0,0,0", "GoTo x"]);
    assert_one_line_error(&output, "cannot connect");
    let output = spade(&["obstruct", "--addr", "127.0.0.1:1", "--box", "1,2,3"]);
    assert_one_line_error(&output, "six numbers");
    let output = spade(&["plan", "--from", "0,0,0", "GoTo x"]);
    assert_one_line_error(&output, "--db");
    let output = spade(&["serve", "--addr", "not-an-address", "--db", "x"]);
    assert_one_line_error(&output, "not an address");
}

#[test]
fn check_scrub_reads_every_record_and_names_a_damaged_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("city");
    generate(&db, 4, 2, 0);
    let db_arg = db.display().to_string();
    let clean = stdout_json(&spade(&["check", "--db", &db_arg, "--scrub", "--json"]));
    assert_eq!(clean["consistent"], true);
    assert_eq!(clean["scrub"]["clean"], true, "{clean}");
    assert_eq!(clean["scrub"]["damaged"], 0);
    assert!(clean["scrub"]["records"]["nodes"].as_u64().expect("n") > 0);
    assert!(clean["scrub"]["digests_checked"].as_u64().expect("n") > 0);

    {
        let store = spade_migrations::open(&db).expect("open");
        store
            .raw()
            .tree(spade_storage::keys::tree::NODES)
            .expect("tree")
            .insert(&spade_storage::keys::id(3), &[0xde, 0xad])
            .expect("damage node 3");
        store.close().expect("close");
    }
    let damaged = spade(&["check", "--db", &db_arg, "--scrub"]);
    assert_one_line_error(&damaged, "the scrub found damaged records (1)");
    let stdout = String::from_utf8_lossy(&damaged.stdout);
    assert!(
        stdout.contains("damaged: nodes key 0000000000000003"),
        "{stdout}"
    );
}
