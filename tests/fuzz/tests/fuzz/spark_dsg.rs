//! The spark-dsg reader and mapping (`spade_interop::spark_dsg::{read_json, to_scene}`) on
//! small Hydra-like graphs drawn with the shapes that break importers: ids from a small pool
//! (duplicates, dangling edges, self-loops, pairs twice, 0), layers SPADE does not map,
//! agents, positions missing or NaN, names missing or repeated, interlayer edges in either
//! order and skipping layers; written as JSON, then corrupted.
//!
//! Each case asserts: no panic; a refusal says what is wrong; an accepted file maps to nodes
//! and edges the store would take (every parent in the scene on the layer above, names unique
//! among siblings, ends of every edge in the scene and of layers its relation allows,
//! attribute texts within the store's bound); an undamaged file of distinct ids without
//! dangling edges is accepted.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicU32, Ordering};

use proptest::prelude::*;
use serde_json::{Value, json};
use spade_fuzz::{Corruption, DEFAULT_CASES, cases, corrupted, corruption, run};
use spade_interop::spark_dsg;
use spade_model::{AttrValue, Layer};

/// One node drawn: its id's pool slot and letter, layer, partition, position, name.
#[derive(Debug, Clone)]
struct DrawnNode {
    slot: u64,
    layer: u64,
    agent: bool,
    position: Option<[f64; 3]>,
    name: Option<&'static str>,
}

fn letter(layer: u64, agent: bool) -> u8 {
    match (layer, agent) {
        (2, true) => b'a',
        (2, false) => b'O',
        (3, _) => b'p',
        (4, _) => b'R',
        (5, _) => b'B',
        _ => b'T',
    }
}

fn drawn_node() -> impl Strategy<Value = DrawnNode> {
    let coordinate = prop_oneof![
        98 => -50.0..50.0f64,
        1 => Just(f64::NAN),
        1 => Just(1e300),
    ];
    (
        0..12u64,
        prop_oneof![3 => Just(3u64), 2 => Just(2), 2 => Just(4), 1 => Just(5), 1 => Just(20)],
        proptest::bool::weighted(0.15),
        proptest::option::weighted(0.99, [coordinate.clone(), coordinate.clone(), coordinate]),
        proptest::option::of(prop_oneof![
            Just("chair"),
            Just("door"),
            Just(""),
            Just("B(0)")
        ]),
    )
        .prop_map(|(slot, layer, agent, position, name)| DrawnNode {
            slot,
            layer,
            agent,
            position,
            name,
        })
}

fn id_of(node: &DrawnNode) -> u64 {
    (u64::from(letter(node.layer, node.agent)) << 56) | node.slot
}

#[derive(Debug, Clone)]
struct Drawn {
    nodes: Vec<DrawnNode>,
    edges: Vec<(usize, usize)>,
    zero_id: bool,
    legacy: bool,
}

/// Mostly well-formed graphs (distinct ids, edges between nodes of the file, each pair once),
/// each rule broken now and then: a node's id taken from another (5 %), an edge to a node that
/// is not there or to itself, a pair twice.
fn drawn() -> impl Strategy<Value = Drawn> {
    (
        proptest::collection::vec((drawn_node(), proptest::bool::weighted(0.05)), 1..16),
        proptest::collection::vec((0..64usize, 0..64usize, 0..100u8), 0..24),
        proptest::bool::weighted(0.03),
        proptest::bool::ANY,
    )
        .prop_map(|(nodes, edges, zero_id, legacy)| {
            let count = nodes.len();
            let nodes: Vec<DrawnNode> = nodes
                .into_iter()
                .enumerate()
                .map(|(index, (mut node, duplicate))| {
                    node.slot = if duplicate && index > 0 {
                        index as u64 - 1
                    } else {
                        index as u64
                    };
                    node
                })
                .collect();
            let mut seen = HashSet::new();
            let edges = edges
                .into_iter()
                .filter_map(|(a, b, rule)| {
                    let (a, b) = match rule {
                        0..=2 => (a, count + b),         // dangling
                        3..=4 => (a % count, a % count), // self-loop
                        _ => (a % count, b % count),
                    };
                    let pair = (a.min(b), a.max(b));
                    let again = rule >= 95; // a pair twice
                    (a != b || rule <= 4).then_some(())?;
                    (seen.insert(pair) || again).then_some((a, b))
                })
                .collect();
            Drawn {
                nodes,
                edges,
                zero_id,
                legacy,
            }
        })
}

fn to_file(drawn: &Drawn) -> (Vec<u8>, bool) {
    let ids: Vec<u64> = drawn.nodes.iter().map(id_of).collect();
    let distinct = ids.iter().collect::<HashSet<_>>().len() == ids.len();
    let nodes: Vec<Value> = drawn
        .nodes
        .iter()
        .zip(&ids)
        .enumerate()
        .map(|(index, (node, &id))| {
            let id = if drawn.zero_id && index == 0 { 0 } else { id };
            let mut attributes = json!({"type": "NodeAttributes", "semantic_label": node.slot,
                                        "metadata": {"confidence": 0.5}});
            if let Some(position) = node.position {
                attributes["position"] = json!(position);
            }
            if let Some(name) = node.name {
                attributes["name"] = json!(name);
            }
            let mut record = json!({"id": id, "layer": node.layer, "attributes": attributes});
            if !drawn.legacy {
                record["partition"] = json!(if node.agent { 97 } else { 0 });
            }
            record
        })
        .collect();
    let mut pairs = HashSet::new();
    let edges: Vec<Value> = drawn
        .edges
        .iter()
        .map(|&(a, b)| {
            let end = |at: usize| ids.get(at).copied().unwrap_or(12_345 + at as u64);
            let (source, target) = (end(a), end(b));
            pairs.insert((source.min(target), source.max(target), source == target));
            json!({"source": source, "target": target,
                   "info": {"type": "EdgeAttributes", "weighted": true, "weight": 0.5}})
        })
        .collect();
    let clean_edges = drawn
        .edges
        .iter()
        .all(|&(a, b)| a < ids.len() && b < ids.len() && ids[a] != ids[b])
        && pairs.len() == drawn.edges.len();
    let mut file = json!({"directed": false, "nodes": nodes, "edges": edges});
    if !drawn.legacy {
        file["SPARK_DSG_header"] = json!({"version": {"major": 1, "minor": 1, "patch": 3}});
    }
    let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    let positioned = drawn.nodes.iter().all(|node| {
        // Places and objects need one; a legacy file without time stamps has no agents.
        let needed = node.layer == 3 || (node.layer == 2 && (!node.agent || drawn.legacy));
        let in_range = node
            .position
            .is_none_or(|p| !finite(&p) || p.iter().all(|v| v.abs() <= 1e12));
        in_range && (!needed || node.position.is_some_and(|p| finite(&p)))
    });
    let valid = distinct && clean_edges && !drawn.zero_id && positioned;
    (file.to_string().into_bytes(), valid)
}

/// Cases whose file was accepted and mapped: the test asserts they are not a handful.
static ACCEPTED: AtomicU32 = AtomicU32::new(0);

fn check(drawn: &Drawn, corruption: &Corruption) -> Result<(), TestCaseError> {
    let (file, valid) = to_file(drawn);
    let undamaged = matches!(corruption, Corruption::None);
    let bytes = corrupted(&file, corruption);
    let scene = match spark_dsg::read_json(&bytes[..]).and_then(|graph| spark_dsg::to_scene(&graph))
    {
        Ok(scene) => scene,
        Err(error) => {
            prop_assert!(!(undamaged && valid), "a valid file is refused: {}", error);
            prop_assert!(!error.to_string().is_empty());
            return Ok(());
        }
    };
    let layers: HashMap<_, _> = scene
        .nodes
        .iter()
        .map(|node| (node.id, node.layer()))
        .collect();
    let mut names = HashSet::new();
    for (at, node) in scene.nodes.iter().enumerate() {
        match (node.parent, node.layer().parent_layer()) {
            (None, None) => {}
            (Some(parent), Some(expected)) => {
                prop_assert_eq!(layers.get(&parent).copied(), Some(expected), "{:?}", node);
                // Parents come first, as the batches need them.
                prop_assert!(scene.nodes[..at].iter().any(|other| other.id == parent));
            }
            (parent, expected) => prop_assert!(
                false,
                "{:?} under {:?}, expected {:?}",
                node,
                parent,
                expected
            ),
        }
        prop_assert!(
            names.insert((node.member_of(), node.name.clone())),
            "a name twice: {:?}",
            node
        );
        prop_assert!(!node.name.is_empty());
        prop_assert!(node.position.iter().all(|v| v.is_finite()));
        for (key, value) in &node.attributes {
            prop_assert!(key.len() <= spade_storage::MAX_TEXT_BYTES);
            match value {
                AttrValue::Text(text) => prop_assert!(text.len() <= spade_storage::MAX_TEXT_BYTES),
                AttrValue::Float(real) => prop_assert!(real.is_finite()),
                AttrValue::Vector(reals) => prop_assert!(reals.iter().all(|v| v.is_finite())),
                AttrValue::Bool(_) | AttrValue::Int(_) => {}
            }
        }
    }
    let mut edge_ids = HashSet::new();
    for edge in &scene.edges {
        prop_assert!(edge_ids.insert(edge.id), "an edge id twice: {:?}", edge);
        let (Some(&a), Some(&b)) = (layers.get(&edge.src), layers.get(&edge.dst)) else {
            return Err(TestCaseError::fail(format!("a dangling edge {edge:?}")));
        };
        prop_assert!(edge.src != edge.dst);
        prop_assert!(
            edge.relation.kind().allows(a, b),
            "{:?} between {:?} and {:?}",
            edge,
            a,
            b
        );
        prop_assert!(edge.relation.weight().is_finite() && edge.relation.weight() >= 0.0);
    }
    let targets = scene
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Target)
        .count();
    prop_assert_eq!(targets, scene.report.targets);
    ACCEPTED.fetch_add(1, Ordering::Relaxed);
    Ok(())
}

#[test]
fn the_spark_dsg_import_refuses_or_maps_to_what_the_store_takes() {
    let cases = cases(DEFAULT_CASES);
    run(
        "spark-dsg",
        cases,
        // A third of the files undamaged: a corrupted JSON text is mostly refused by the
        // parser, and the mapping must see many files it accepts.
        (
            drawn(),
            prop_oneof![1 => Just(Corruption::None), 2 => corruption().boxed()],
        ),
        |(drawn, corruption)| check(&drawn, &corruption),
    );
    let accepted = ACCEPTED.load(Ordering::Relaxed);
    println!("spark-dsg: {accepted} of {cases} files accepted and mapped");
    assert!(
        accepted >= cases / 10,
        "only {accepted} of {cases} files were accepted"
    );
}
