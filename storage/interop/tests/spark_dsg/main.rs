//! The spark-dsg import and export on Hydra's real apartment scene (both encodings) and on an
//! irregular map made here: counts per layer and relation as the README's mapping says, routes
//! whose costs equal a Dijkstra over the file's place graph computed here from the JSON, the
//! export -> import round trip, and malformed files refused with the store unchanged.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::path::PathBuf;

use serde_json::{Value, json};
use spade_interop::spark_dsg::{self, DsgGraph};
use spade_interop::{ImportError, Imported};
use spade_model::{Edge, Layer, Node, NodeId};
use spade_planner::{PlanError, PlanOptions, Planner, PlannerKind};
use spade_storage::Store;

mod malformed;

pub fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/spark_dsg")
        .join(name)
}

fn read_file(name: &str) -> (Value, DsgGraph) {
    let text = std::fs::read(data(name)).expect("the shared Hydra example is readable");
    let json: Value = serde_json::from_slice(&text).expect("the example is JSON");
    let graph = spark_dsg::read_json(&text[..]).expect("the example reads");
    (json, graph)
}

fn import(graph: &DsgGraph) -> (tempfile::TempDir, Store, Imported) {
    let dir = tempfile::tempdir().expect("temp dir");
    let store = spade_migrations::open(dir.path()).expect("store opens");
    let scene = spark_dsg::to_scene(graph).expect("the graph maps");
    spade_interop::write(&store, &scene, "import test", 100, &mut |_, _| {}).expect("written");
    (dir, store, scene)
}

fn all_of(store: &Store) -> (Vec<Node>, Vec<Edge>) {
    let nodes = store.nodes().collect::<Result<Vec<_>, _>>().expect("nodes");
    let edges = store.edges().collect::<Result<Vec<_>, _>>().expect("edges");
    (nodes, edges)
}

/// The file's place graph, from its JSON alone: positions and undirected Euclidean edges.
struct PlaceGraph {
    positions: HashMap<u64, [f64; 3]>,
    adjacent: HashMap<u64, Vec<(u64, f64)>>,
}

impl PlaceGraph {
    fn from_json(json: &Value, places_layer: u64) -> PlaceGraph {
        let mut positions = HashMap::new();
        for node in json["nodes"].as_array().expect("nodes") {
            if node["layer"].as_u64() == Some(places_layer) {
                let p = &node["attributes"]["position"];
                let point = [0, 1, 2].map(|axis| p[axis].as_f64().expect("coordinate"));
                positions.insert(node["id"].as_u64().expect("id"), point);
            }
        }
        let mut adjacent: HashMap<u64, Vec<(u64, f64)>> = HashMap::new();
        for edge in json["edges"].as_array().expect("edges") {
            let (a, b) = (edge["source"].as_u64(), edge["target"].as_u64());
            let (Some(a), Some(b)) = (a, b) else { continue };
            if let (Some(pa), Some(pb)) = (positions.get(&a), positions.get(&b)) {
                let cost = (0..3).map(|i| (pa[i] - pb[i]).powi(2)).sum::<f64>().sqrt();
                adjacent.entry(a).or_default().push((b, cost));
                adjacent.entry(b).or_default().push((a, cost));
            }
        }
        PlaceGraph {
            positions,
            adjacent,
        }
    }

    fn dijkstra(&self, from: u64) -> HashMap<u64, f64> {
        let mut best: HashMap<u64, f64> = HashMap::from([(from, 0.0)]);
        let mut heap = BinaryHeap::from([Reverse((Ordered(0.0), from))]);
        while let Some(Reverse((Ordered(cost), at))) = heap.pop() {
            if cost > best[&at] {
                continue;
            }
            for &(next, step) in self.adjacent.get(&at).into_iter().flatten() {
                let reach = cost + step;
                if best.get(&next).is_none_or(|&known| reach < known) {
                    best.insert(next, reach);
                    heap.push(Reverse((Ordered(reach), next)));
                }
            }
        }
        best
    }

    fn sorted_places(&self) -> Vec<u64> {
        let mut places: Vec<u64> = self.positions.keys().copied().collect();
        places.sort_unstable();
        places
    }
}

#[derive(Clone, Copy)]
struct Ordered(f64);
impl PartialEq for Ordered {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}
impl Eq for Ordered {}
impl PartialOrd for Ordered {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Ordered {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// Plans `pairs` with `kind` and checks every answer against the place graph: a route exactly
/// when Dijkstra reaches the goal, its cost Dijkstra's, its steps edges of the file. Returns
/// how many routes were found.
fn check_routes(
    store: &Store,
    places: &PlaceGraph,
    pairs: &[(u64, u64)],
    kind: PlannerKind,
) -> usize {
    let mut planner = Planner::new(store, kind).expect("planner builds");
    let options = PlanOptions::default();
    let mut found = 0;
    for &(from, to) in pairs {
        let p = places.positions[&from];
        let expected = places.dijkstra(from).get(&to).copied();
        let goal = format!("GoTo #{to}");
        match (
            planner.plan(store, [p[0], p[1], p[2], 0.0], &goal, &options),
            expected,
        ) {
            (Ok(route), Some(cost)) => {
                assert!(
                    (route.cost_m - cost).abs() <= 1e-9 * cost.max(1.0),
                    "{kind:?} {from} -> {to}: route {} m, Dijkstra over the file {cost} m",
                    route.cost_m
                );
                let poses = route.pose_ids();
                assert_eq!(poses.first(), Some(&NodeId(from)));
                assert_eq!(poses.last(), Some(&NodeId(to)));
                for step in poses.windows(2) {
                    let joined = places.adjacent[&step[0].0]
                        .iter()
                        .any(|&(n, _)| n == step[1].0);
                    assert!(
                        joined,
                        "{from} -> {to}: {} -> {} is no edge of the file",
                        step[0], step[1]
                    );
                }
                found += 1;
            }
            (Err(PlanError::NoPath { .. }), None) => {}
            (answer, expected) => panic!(
                "{kind:?} {from} -> {to}: planner {:?}, Dijkstra over the file {expected:?}",
                answer.map(|route| route.cost_m)
            ),
        }
    }
    found
}

fn spread_pairs(places: &[u64], count: usize) -> Vec<(u64, u64)> {
    let n = places.len();
    (0..count)
        .map(|i| (places[(i * 37 + 5) % n], places[(i * 91 + 13) % n]))
        .filter(|(a, b)| a != b)
        .collect()
}

fn relation_counts(edges: &[Edge]) -> BTreeMap<&'static str, usize> {
    let mut counts = BTreeMap::new();
    for edge in edges {
        *counts.entry(edge.relation.kind().as_str()).or_default() += 1;
    }
    counts
}

fn layer_counts(nodes: &[Node]) -> [usize; 4] {
    Layer::ALL.map(|layer| nodes.iter().filter(|node| node.layer() == layer).count())
}

#[test]
fn the_apartment_imports_as_the_mapping_says_in_both_encodings() {
    for name in ["apartment_dsg_v1_1_3.json", "apartment_dsg.json"] {
        let (_json, graph) = read_file(name);
        let (_dir, store, scene) = import(&graph);
        let (nodes, edges) = all_of(&store);
        // 1 building -> 1 Target; its 1 room is its only floor -> 1 Level; 185 places -> Poses;
        // 7 objects -> Features; 102 agents skipped.
        assert_eq!(layer_counts(&nodes), [1, 1, 185, 7], "{name}");
        let counts = relation_counts(&edges);
        // 396 place-place -> Traversable; 7 place-object -> Observational; symbolic: 135
        // place-room links, 1 room-building link, and the 50 places without a room, put in
        // the floor's one room.
        assert_eq!(counts["traversable"], 396, "{name}");
        assert_eq!(counts["observational"], 7, "{name}");
        assert_eq!(counts["symbolic"], 135 + 1 + 50, "{name}");
        let report = &scene.report;
        assert_eq!(report.skipped.agents, 102, "{name}");
        assert_eq!(report.skipped.edges_of_skipped_nodes, 102 + 101, "{name}");
        assert_eq!(report.places_without_room, 50, "{name}");
        assert_eq!(
            report.names.generated, 185,
            "{name}: every place is unnamed"
        );
        assert_eq!(report.pose_components.iter().sum::<usize>(), 185);
        assert!(store.check_consistency().expect("check").is_consistent());
        let place = nodes
            .iter()
            .find(|node| node.id.0 == 8070450532247928838)
            .expect("p6 is there, its id above 2^53 kept exactly");
        assert_eq!(place.name, "p6");
        assert_eq!(place.class, "place");
        // A place edge keeps Hydra's clearance (its `weight`) as an attribute; its cost is the
        // distance.
        let edge = edges
            .iter()
            .find(|edge| {
                let ends = [edge.src.0, edge.dst.0];
                ends.contains(&8070450532247928838) && ends.contains(&8070450532247928850)
            })
            .expect("the file's first edge, p6-p18");
        assert_eq!(
            edge.attributes.get("dsg.weight"),
            Some(&spade_model::AttrValue::Float(0.7280110120773315))
        );
        assert!(matches!(
            edge.relation,
            spade_model::Relation::Traversable { .. }
        ));
    }
}

#[test]
fn both_encodings_of_the_apartment_give_the_same_structure() {
    let structure = |name: &str| {
        let (_json, graph) = read_file(name);
        let scene = spark_dsg::to_scene(&graph).expect("maps");
        let nodes: Vec<_> = scene
            .nodes
            .iter()
            .map(|n| (n.id, n.parent, n.name.clone(), n.class.clone(), n.position))
            .collect();
        let mut edges: Vec<_> = scene.edges.iter().map(|e| (e.id, e.src, e.dst)).collect();
        edges.sort_unstable();
        (nodes, edges)
    };
    assert_eq!(
        structure("apartment_dsg.json"),
        structure("apartment_dsg_v1_1_3.json")
    );
}

#[test]
fn routes_on_the_apartment_cost_what_a_dijkstra_over_the_file_says() {
    for name in ["apartment_dsg_v1_1_3.json", "apartment_dsg.json"] {
        let (json, graph) = read_file(name);
        let (_dir, store, _) = import(&graph);
        let places = PlaceGraph::from_json(&json, 3);
        let pairs = spread_pairs(&places.sorted_places(), 80);
        for kind in [PlannerKind::Spade, PlannerKind::Flat] {
            let found = check_routes(&store, &places, &pairs, kind);
            assert!(
                found > pairs.len() / 2,
                "{name} {kind:?}: {found} of {}",
                pairs.len()
            );
        }
    }
}

#[test]
fn the_apartment_exported_and_imported_again_is_the_same_graph() {
    let (_json, graph) = read_file("apartment_dsg_v1_1_3.json");
    let (_dir, store, _) = import(&graph);
    let mut file = Vec::new();
    let report = spark_dsg::export_json(&store, &mut file, &mut |_| {}).expect("exports");
    assert_eq!(report.nodes, 1 + 1 + 185 + 7);
    let exported: Value = serde_json::from_slice(&file).expect("the export is JSON");
    assert_eq!(
        exported["SPARK_DSG_header"]["version"],
        json!({"major": 1, "minor": 1, "patch": 3})
    );
    let again = spark_dsg::read_json(&file[..]).expect("the export reads");
    let (_dir2, store2, _) = import(&again);
    assert_eq!(all_of(&store), all_of(&store2));
}

/// A map made to be irregular: two buildings, one with a floor of two rooms and a floor of one
/// room up a staircase, one without rooms; places without rooms, a dead end, a piece apart, a
/// repeated name, objects without places, an agent and a node of a layer SPADE does not map.
pub fn irregular_file() -> Value {
    let id = |c: u8, i: u64| (u64::from(c) << 56) | i;
    let place = |i: u64, x: f64, y: f64, z: f64, name: &str| {
        json!({"id": id(b'p', i), "layer": 3, "partition": 0, "attributes": {
            "type": "PlaceNodeAttributes", "position": [x, y, z], "name": name, "distance": 0.4,
            "semantic_feature": {"rows": 0, "cols": 0, "data": null},
            "voxblox_mesh_connections": [{"block": [1, 2, 3], "vertex": 4, "label": null}]}})
    };
    let room = |i: u64, x: f64, z: f64| {
        json!({"id": id(b'R', i), "layer": 4, "partition": 0, "attributes": {
            "type": "RoomNodeAttributes", "position": [x, 0.0, z], "name": format!("R({i})"),
            "semantic_label": 3, "color": {"r": 1, "g": 2, "b": 3, "a": 255},
            "semantic_class_probabilities": {}}})
    };
    let building = |i: u64, x: f64| {
        json!({"id": id(b'B', i), "layer": 5, "partition": 0, "attributes": {
            "type": "SemanticNodeAttributes", "position": [x, 0.0, 1.0], "name": "B", "semantic_label": 22}})
    };
    let object = |i: u64, x: f64, z: f64| {
        json!({"id": id(b'O', i), "layer": 2, "partition": 0, "attributes": {
            "type": "ObjectNodeAttributes", "position": [x, 0.5, z], "name": "chair",
            "semantic_label": 5, "metadata": {"confidence": 0.75}}})
    };
    let nodes = vec![
        building(0, 2.0),
        building(1, 20.0),
        room(0, 1.0, 1.2),
        room(1, 5.0, 1.0),
        room(2, 6.0, 4.6),
        place(0, 0.0, 0.0, 1.0, ""),
        place(1, 1.0, 0.0, 1.0, "door"),
        place(2, 2.0, 0.0, 1.0, ""),
        place(3, 3.0, 0.5, 1.0, "door"),
        place(4, 4.0, 0.0, 1.0, ""),
        place(5, 5.0, 1.0, 1.0, ""),
        place(6, 6.0, 0.0, 1.0, ""),
        place(7, 6.0, 2.0, 4.5, ""),
        place(8, 7.0, 2.0, 4.5, ""),
        place(9, 2.0, 3.0, 1.0, ""),
        place(10, 18.0, 3.0, 1.0, ""),
        place(11, 19.0, 2.0, 1.2, ""),
        place(12, 21.0, 2.0, 1.0, ""),
        place(13, 22.0, 4.0, 1.0, ""),
        place(14, 10.0, -8.0, 1.0, ""),
        place(15, 10.5, -8.0, 1.0, ""),
        object(0, 1.0, 1.0),
        object(1, 7.2, 4.4),
        object(2, 0.4, 1.1),
        json!({"id": id(b'a', 0), "layer": 2, "partition": 97, "attributes": {
            "type": "AgentNodeAttributes", "position": [0.0, 0.0, 1.0], "external_key": 18446744073709551000_u64}}),
        json!({"id": id(b'T', 0), "layer": 20, "partition": 0, "attributes": {
            "type": "Place2dNodeAttributes", "position": [0.0, 0.0, 0.0]}}),
    ];
    let pairs: Vec<(u64, u64)> = vec![
        // Places: a walk through rooms 0 and 1, up the stairs into room 2, out to building 1.
        (id(b'p', 0), id(b'p', 1)),
        (id(b'p', 1), id(b'p', 2)),
        (id(b'p', 2), id(b'p', 3)),
        (id(b'p', 3), id(b'p', 4)),
        (id(b'p', 4), id(b'p', 5)),
        (id(b'p', 5), id(b'p', 6)),
        (id(b'p', 4), id(b'p', 6)),
        (id(b'p', 6), id(b'p', 7)),
        (id(b'p', 7), id(b'p', 8)),
        (id(b'p', 2), id(b'p', 9)),
        (id(b'p', 10), id(b'p', 9)),
        (id(b'p', 10), id(b'p', 11)),
        (id(b'p', 11), id(b'p', 12)),
        (id(b'p', 12), id(b'p', 13)),
        (id(b'p', 14), id(b'p', 15)),
        // Interlayer links, either order.
        (id(b'R', 0), id(b'p', 0)),
        (id(b'p', 1), id(b'R', 0)),
        (id(b'p', 2), id(b'R', 0)),
        (id(b'R', 1), id(b'p', 3)),
        (id(b'R', 1), id(b'p', 4)),
        (id(b'R', 1), id(b'p', 5)),
        (id(b'R', 1), id(b'p', 6)),
        (id(b'R', 2), id(b'p', 7)),
        (id(b'R', 2), id(b'p', 8)),
        (id(b'B', 0), id(b'R', 0)),
        (id(b'R', 1), id(b'B', 0)),
        (id(b'B', 0), id(b'R', 2)),
        (id(b'p', 10), id(b'B', 1)),
        (id(b'O', 0), id(b'p', 1)),
        (id(b'O', 2), id(b'R', 0)),
        // Same-layer links.
        (id(b'R', 0), id(b'R', 1)),
        (id(b'R', 1), id(b'R', 2)),
        (id(b'B', 0), id(b'B', 1)),
        (id(b'a', 0), id(b'p', 0)),
        (id(b'T', 0), id(b'p', 0)),
    ];
    let edges: Vec<Value> = pairs
        .into_iter()
        .map(|(source, target)| {
            json!({"source": source, "target": target,
                   "info": {"type": "EdgeAttributes", "weighted": true, "weight": 0.3}})
        })
        .collect();
    json!({"SPARK_DSG_header": {"project_name": "main", "version": {"major": 1, "minor": 1, "patch": 3}},
           "directed": false, "multigraph": false, "metadata": {"labelspace": {"5": "chair"}},
           "layer_names": {"OBJECTS": {"layer": 2, "partition": 0}, "PLACES": {"layer": 3, "partition": 0},
                           "ROOMS": {"layer": 4, "partition": 0}, "BUILDINGS": {"layer": 5, "partition": 0}},
           "nodes": nodes, "edges": edges})
}

fn irregular() -> (Value, DsgGraph) {
    let json = irregular_file();
    let graph = spark_dsg::read_json(json.to_string().as_bytes()).expect("reads");
    (json, graph)
}

#[test]
fn an_irregular_map_imports_as_the_mapping_says() {
    let (_json, graph) = irregular();
    let (_dir, store, scene) = import(&graph);
    let report = &scene.report;
    // B0: floor 0 groups rooms 0 and 1 (a synthetic Level), room 2 is floor 1; B1 has no
    // rooms: one synthetic floor.
    assert_eq!(
        (report.targets, report.levels, report.poses, report.features),
        (2, 3, 16, 3)
    );
    assert_eq!(report.synthetic.levels, 2);
    assert_eq!((report.rooms.as_levels, report.rooms.grouped), (1, 2));
    // p9 (near B0) and p11..p15 have no room; p10 hangs from B1.
    assert_eq!(report.places_without_room, 7);
    assert_eq!(report.objects_without_place, 2);
    assert_eq!(report.derived.target_edges, 1, "p9-p10 crosses B0 -> B1");
    assert_eq!(
        report.derived.level_edges, 1,
        "p6-p7 climbs floor 0 -> room 2"
    );
    assert_eq!(
        (report.skipped.agents, report.skipped.other_layer_nodes),
        (1, 1)
    );
    assert_eq!(
        report.names.made_unique, 2,
        "the second `door` of floor 0, the second `B`"
    );
    assert_eq!(report.pose_components, vec![14, 2]);
    let (nodes, _) = all_of(&store);
    let by_id: HashMap<u64, &Node> = nodes.iter().map(|node| (node.id.0, node)).collect();
    let p3 = by_id[&((u64::from(b'p') << 56) | 3)];
    assert_eq!(p3.name, "door (p3)");
    let chair = by_id[&((u64::from(b'O') << 56) | 1)];
    assert_eq!(chair.class, "chair", "from the metadata's labelspace");
    assert_eq!(
        chair.parent,
        Some(NodeId((u64::from(b'p') << 56) | 8)),
        "its nearest place"
    );
    let r2 = by_id[&((u64::from(b'R') << 56) | 2)];
    assert!(matches!(
        r2.fields,
        spade_model::LayerFields::Level { index: 1 }
    ));
    assert!(store.check_consistency().expect("check").is_consistent());
}

#[test]
fn routes_on_an_irregular_map_cost_what_a_dijkstra_over_the_file_says() {
    let (json, graph) = irregular();
    let (_dir, store, _) = import(&graph);
    let places = PlaceGraph::from_json(&json, 3);
    let all = places.sorted_places();
    let pairs: Vec<(u64, u64)> = all
        .iter()
        .flat_map(|&a| all.iter().map(move |&b| (a, b)))
        .filter(|(a, b)| a != b)
        .collect();
    for kind in [
        PlannerKind::Spade,
        PlannerKind::Flat,
        PlannerKind::FlatSubsampled,
    ] {
        let found = check_routes(&store, &places, &pairs, kind);
        assert_eq!(found, 14 * 13 + 2, "{kind:?}: every pair of one piece");
    }
}

#[test]
fn an_irregular_map_exported_and_imported_again_is_the_same_graph() {
    let (_json, graph) = irregular();
    let (_dir, store, _) = import(&graph);
    let mut file = Vec::new();
    let report = spark_dsg::export_json(&store, &mut file, &mut |_| {}).expect("exports");
    assert_eq!(report.synthetic_nodes, 2, "the two synthetic floors");
    assert_eq!(
        report.summary_edges, 2,
        "the derived Target-Target and Level-Level edges"
    );
    let again = spark_dsg::read_json(&file[..]).expect("the export reads");
    let (_dir2, store2, _) = import(&again);
    assert_eq!(all_of(&store), all_of(&store2));
}

#[test]
fn importing_the_same_file_again_changes_nothing() {
    let (_json, graph) = irregular();
    let (_dir, store, scene) = import(&graph);
    let before = all_of(&store);
    spade_interop::write(&store, &scene, "again", 7, &mut |_, _| {}).expect("written again");
    assert_eq!(all_of(&store), before);
}

#[test]
fn a_node_the_store_holds_elsewhere_is_a_conflict_and_nothing_is_written() {
    let (_json, graph) = irregular();
    let dir = tempfile::tempdir().expect("temp dir");
    let store = spade_migrations::open(dir.path()).expect("store opens");
    let mut batch = spade_storage::WriteBatch::new("earlier");
    batch.upsert_node(Node::target(NodeId(7), "B", "building", [0.0; 3]));
    store.apply(&batch).expect("written");
    let scene = spark_dsg::to_scene(&graph).expect("maps");
    let error = spade_interop::write(&store, &scene, "import", 100, &mut |_, _| {})
        .expect_err("the name B is taken among the targets");
    assert!(matches!(error, ImportError::Conflict(_)), "{error}");
    assert!(error.to_string().contains("named \"B\""), "{error}");
    assert_eq!(store.revision().expect("revision"), 1, "nothing written");
}

#[test]
fn every_target_with_poses_is_reached_by_its_name_from_every_pose_of_its_pieces() {
    let (json, graph) = irregular();
    let (_dir, store, _) = import(&graph);
    let places = PlaceGraph::from_json(&json, 3);
    let mut planner = Planner::new(&store, PlannerKind::Spade).expect("planner");
    let (nodes, _) = all_of(&store);
    let mut checked = 0;
    for target in nodes.iter().filter(|node| node.layer() == Layer::Target) {
        let spade_model::LayerFields::Target {
            transition_level: Some(level),
            ..
        } = target.fields
        else {
            continue;
        };
        let terminals: Vec<u64> = nodes
            .iter()
            .filter(|node| node.parent == Some(level))
            .map(|node| node.id.0)
            .collect();
        for &from in &places.sorted_places() {
            let reach = places.dijkstra(from);
            let Some(best) = terminals
                .iter()
                .filter_map(|t| reach.get(t))
                .copied()
                .reduce(f64::min)
            else {
                continue; // another piece than the target's
            };
            let p = places.positions[&from];
            let goal = format!("GoTo \"{}\"", target.name);
            let route = planner
                .plan(
                    &store,
                    [p[0], p[1], p[2], 0.0],
                    &goal,
                    &PlanOptions::default(),
                )
                .unwrap_or_else(|error| panic!("{goal} from {from}: {error}"));
            assert!((route.cost_m - best).abs() <= 1e-9, "{goal} from {from}");
            checked += 1;
        }
    }
    assert_eq!(
        checked,
        16 + 14,
        "B from every pose, `B (B1)` from its piece of 14"
    );
}
