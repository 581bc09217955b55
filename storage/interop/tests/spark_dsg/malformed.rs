//! Malformed files: each refused with an error that says what and where, before anything is
//! mapped or written.

use serde_json::{Value, json};
use spade_interop::ImportError;
use spade_interop::spark_dsg;

use super::irregular_file;

fn refuse(text: &str) -> ImportError {
    match spark_dsg::read_json(text.as_bytes()).and_then(|graph| spark_dsg::to_scene(&graph)) {
        Ok(scene) => panic!("accepted: {:?}", scene.report),
        Err(error) => error,
    }
}

fn edited(edit: impl FnOnce(&mut Value)) -> String {
    let mut file = irregular_file();
    edit(&mut file);
    file.to_string()
}

fn assert_says(error: &ImportError, parts: &[&str]) {
    let text = error.to_string();
    for part in parts {
        assert!(text.contains(part), "{text:?} does not say {part:?}");
    }
}

#[test]
fn a_truncated_file_names_the_line_and_column_it_ends_at() {
    let whole = irregular_file().to_string();
    let cut = &whole[..whole.len() / 2];
    let error = refuse(cut);
    assert!(
        matches!(error, ImportError::Json { line: 1, .. }),
        "{error}"
    );
    assert_says(&error, &["EOF while parsing"]);
    assert_says(&refuse(""), &["EOF while parsing"]);
    assert_says(&refuse("[1, 2]"), &["invalid type"]);
    assert_says(&refuse("{\"nodes\": []}"), &["missing field `edges`"]);
}

#[test]
fn an_id_written_as_a_float_or_beyond_64_bits_is_refused_by_its_path() {
    let float_id = edited(|file| file["nodes"][3]["id"] = json!(8.070450532247929e18));
    assert_says(&refuse(&float_id), &["nodes[3].id", "floating point"]);
    let too_big = irregular_file().to_string().replacen(
        "\"id\":4755801206503243776",
        "\"id\":18446744073709551616",
        1,
    );
    assert_says(&refuse(&too_big), &["nodes[0].id"]);
    let huge = irregular_file()
        .to_string()
        .replacen("\"layer\":5", "\"layer\":1e400", 1);
    assert_says(&refuse(&huge), &["number out of range"]);
    let negative = edited(|file| file["edges"][0]["source"] = json!(-1));
    assert_says(&refuse(&negative), &["edges[0].source", "invalid value"]);
}

#[test]
fn a_field_of_the_wrong_type_is_refused_by_its_path() {
    let layer = edited(|file| file["nodes"][2]["layer"] = json!("rooms"));
    assert_says(&refuse(&layer), &["nodes[2].layer", "invalid type: string"]);
    let attributes = edited(|file| file["nodes"][5]["attributes"] = json!([1, 2]));
    assert_says(
        &refuse(&attributes),
        &["nodes[5].attributes", "expected a map"],
    );
    let nodes = edited(|file| file["nodes"] = json!({"a": 1}));
    assert_says(&refuse(&nodes), &["nodes", "expected a sequence"]);
    let missing = edited(|file| {
        file["edges"][4]
            .as_object_mut()
            .expect("an edge")
            .remove("target");
    });
    assert_says(&refuse(&missing), &["edges[4]", "missing field `target`"]);
}

#[test]
fn graph_rules_are_checked_with_the_elements_named() {
    let dangling = edited(|file| file["edges"][2]["target"] = json!(12345));
    assert_says(
        &refuse(&dangling),
        &["edges[2]", "target", "12345", "is not a node"],
    );
    let duplicate = edited(|file| {
        let again = file["nodes"][6].clone();
        file["nodes"].as_array_mut().expect("nodes").push(again);
    });
    assert_says(
        &refuse(&duplicate),
        &["appears twice", "first at nodes[6]", "p1"],
    );
    let twice = edited(|file| {
        let again = file["edges"][0].clone();
        file["edges"].as_array_mut().expect("edges").push(again);
    });
    assert_says(
        &refuse(&twice),
        &["a second edge between p0 and p1", "edges[0]"],
    );
    let self_loop = edited(|file| file["edges"][1]["target"] = file["edges"][1]["source"].clone());
    assert_says(&refuse(&self_loop), &["edges[1]", "to itself"]);
    let zero = edited(|file| file["nodes"][0]["id"] = json!(0));
    assert_says(&refuse(&zero), &["nodes[0]", "id 0 is reserved"]);
    let version = edited(|file| file["SPARK_DSG_header"]["version"]["major"] = json!(2));
    assert_says(&refuse(&version), &["version 2.1.3 is not supported"]);
    let no_position =
        edited(|file| file["nodes"][7]["attributes"]["position"] = json!([1.0, null, 2.0]));
    assert_says(&refuse(&no_position), &["nodes[7]", "p2", "no position"]);
}

#[test]
fn unknown_fields_and_attribute_types_are_tolerated() {
    let extra = edited(|file| {
        file["extra_top_level"] = json!({"anything": [1, 2, 3]});
        file["nodes"][5]["unknown_field"] = json!(true);
        file["nodes"][5]["attributes"]["type"] = json!("SomeFutureAttributes");
        file["nodes"][5]["attributes"]["future"] = json!({"nested": [{"a": null}]});
    });
    let graph = spark_dsg::read_json(extra.as_bytes()).expect("extra fields are read past");
    let scene = spark_dsg::to_scene(&graph).expect("maps");
    let p0 = scene
        .nodes
        .iter()
        .find(|node| node.id.0 == (u64::from(b'p') << 56))
        .expect("p0");
    assert_eq!(
        p0.attributes.get("dsg_json.future.nested"),
        Some(&spade_model::AttrValue::Text(String::from(
            "[{\"a\":null}]"
        )))
    );
}

#[test]
fn the_binary_format_is_named_and_refused() {
    let path = super::data("apartment_dsg_v1_1_3.sparkdsg");
    let bytes = std::fs::read(path).expect("the shared binary example");
    let error = spark_dsg::read_json(&bytes[..]).expect_err("not read yet");
    assert!(matches!(error, ImportError::Binary), "{error}");
    assert_says(
        &error,
        &["binary format (.sparkdsg)", "save the graph as JSON"],
    );
}
