//! `spade import` and `spade export` as a user runs them, on Hydra's real apartment scene.

use std::path::{Path, PathBuf};

use serde_json::Value;

mod support;

use support::{spade, stdout_json};

fn apartment() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/spark_dsg/apartment_dsg_v1_1_3.json")
}

fn path(path: &Path) -> String {
    path.display().to_string()
}

fn stats(db: &Path) -> Value {
    stdout_json(&spade(&["stats", "--db", &path(db), "--json"]))
}

#[test]
fn a_hydra_scene_imports_plans_and_exports_through_the_binary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("apartment");
    let file = path(&apartment());
    let imported = stdout_json(&spade(&[
        "import",
        "--db",
        &path(&db),
        &file,
        "--session",
        "hydra run 1",
        "--json",
    ]));
    let report = &imported["import"];
    assert_eq!(report["poses"], 185);
    assert_eq!(report["features"], 7);
    assert_eq!(report["skipped"]["agents"], 102);
    assert_eq!(imported["write"]["session"], "hydra run 1");
    assert!(imported["elements_per_second"].as_f64().expect("rate") > 0.0);
    let before = stats(&db);

    // Ids above 2^53 are written as JSON integers with every digit: exact for a parser that
    // reads 64-bit integers (serde_json, Python, Go), and a JavaScript client needs a big-int
    // aware parser (README, "The `spade` command").
    let nodes = spade(&["nodes", "--db", &path(&db), "--layer", "pose", "--json"]);
    let text = String::from_utf8_lossy(&nodes.stdout);
    assert!(text.contains("\"id\": 8070450532247928838"), "{text:.300}");
    let nodes = stdout_json(&nodes);
    assert!(
        nodes.as_array().expect("array").iter().any(|node| {
            node["id"].as_u64() == Some(8070450532247928838) && node["name"] == "p6"
        })
    );
    let route = stdout_json(&spade(&[
        "plan",
        "--db",
        &path(&db),
        "--from",
        "-13.15,-2.45,1.75",
        "Inspect label-5",
        "--json",
    ]));
    assert_eq!(route["poses"][0].as_u64(), Some(8070450532247928838));
    assert!(route["cost"].as_f64().expect("cost") > 0.0);

    // A malformed file: one line on stderr naming the field, the store as it was.
    let bad = dir.path().join("bad.json");
    let whole = std::fs::read_to_string(apartment()).expect("read");
    let nodes_at = whole.find("\"nodes\":[").expect("a nodes array");
    let (head, tail) = whole.split_at(nodes_at);
    let broken = format!(
        "{head}{}",
        tail.replacen("\"layer\":3", "\"layer\":\"places\"", 1)
    );
    std::fs::write(&bad, broken).expect("write");
    let refused = spade(&["import", "--db", &path(&db), &path(&bad)]);
    assert_eq!(refused.status.code(), Some(2), "{refused:?}");
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        stderr.contains(".layer") && stderr.contains("invalid type"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(stats(&db), before, "nothing written");

    // Export, then import the export into a new store: the same map.
    let out = dir.path().join("out.json");
    let exported = stdout_json(&spade(&[
        "export",
        "--db",
        &path(&db),
        &path(&out),
        "--json",
    ]));
    assert_eq!(exported["export"]["nodes"], 1 + 1 + 185 + 7);
    let again = dir.path().join("again");
    stdout_json(&spade(&[
        "import",
        "--db",
        &path(&again),
        &path(&out),
        "--json",
    ]));
    let (mut first, mut second) = (stats(&db), stats(&again));
    for stats in [&mut first, &mut second] {
        stats
            .as_object_mut()
            .expect("stats object")
            .retain(|key, _| key != "size_on_disk_bytes");
    }
    assert_eq!(first, second);
}
