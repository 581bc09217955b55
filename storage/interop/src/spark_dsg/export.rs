//! A store written out as a spark-dsg 1.1.x JSON file.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;

use serde::Serialize;
use serde_json::{Map, Value, json};
use spade_model::{AttrValue, Layer, Node, NodeId, Relation};
use spade_storage::Store;

use super::attrs::unflatten;
use super::mapping::ADJACENT_KEY;
use super::{DsgLayers, ROOM_ATTR, ROOMS_PREFIX, SYNTHETIC_ATTR, Version};
use crate::ImportError;

/// What [`export_json`] wrote and left out.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ExportReport {
    /// Nodes written.
    pub nodes: usize,
    /// Edges written.
    pub edges: usize,
    /// Nodes the import had made (a synthetic building or floor), not written.
    pub synthetic_nodes: usize,
    /// Target-Target and Level-Level traversable edges (spark-dsg has none), not written.
    pub summary_edges: usize,
    /// Observations from a pose that is not the feature's parent (spark-dsg keeps one parent
    /// link), not written.
    pub other_observations: usize,
}

/// The spark-dsg layer of a 3DLSG layer.
fn dsg_layer(layer: Layer, layers: &DsgLayers) -> u64 {
    match layer {
        Layer::Target => layers.buildings,
        Layer::Level => layers.rooms,
        Layer::Pose => layers.places,
        Layer::Feature => layers.objects,
    }
}

/// The attribute type a node gets when the import did not record one.
fn default_type(layer: Layer) -> &'static str {
    match layer {
        Layer::Target => "SemanticNodeAttributes",
        Layer::Level => "RoomNodeAttributes",
        Layer::Pose => "PlaceNodeAttributes",
        Layer::Feature => "ObjectNodeAttributes",
    }
}

/// Writes every node and edge of `store` as a spark-dsg 1.1.3 JSON file: Targets as buildings,
/// Levels as rooms (a synthetic floor as the rooms it grouped), Poses as places, Features as
/// objects, each with the fields the import kept; every node's parent as an interlayer edge,
/// traversable pose edges as place edges, symbolic edges as they are. The nodes the import made
/// and the edges spark-dsg has no place for are counted in the report, not written.
///
/// `progress(records)` is told every few thousand records read from the store (nodes, then
/// edges).
///
/// # Errors
/// [`ImportError::Store`] if the store cannot be read, [`ImportError::Io`] if `out` fails.
pub fn export_json(
    store: &Store,
    out: impl Write,
    progress: &mut dyn FnMut(u64),
) -> Result<ExportReport, ImportError> {
    let layers = DsgLayers::default();
    let mut report = ExportReport::default();
    let mut nodes: BTreeMap<NodeId, Node> = BTreeMap::new();
    let mut read: u64 = 0;
    let mut tell = |read: &mut u64| {
        *read += 1;
        if (*read).is_multiple_of(4096) {
            progress(*read);
        }
    };
    for node in store.nodes() {
        let node = node?;
        nodes.insert(node.id, node);
        tell(&mut read);
    }
    let synthetic = |id: NodeId| {
        nodes
            .get(&id)
            .is_some_and(|node| node.attributes.get(SYNTHETIC_ATTR) == Some(&AttrValue::Bool(true)))
    };
    let mut out = std::io::BufWriter::new(out);
    let metadata = nodes
        .values()
        .find_map(
            |node| match node.attributes.get(super::GRAPH_METADATA_ATTR) {
                Some(AttrValue::Text(text)) => serde_json::from_str::<Value>(text).ok(),
                _ => None,
            },
        )
        .unwrap_or_else(|| Value::Object(Map::new()));
    write!(
        out,
        "{{\"SPARK_DSG_header\":{},\"directed\":false,\"multigraph\":false,\"layer_keys\":{},\
         \"layer_names\":{},\"metadata\":{},\"nodes\":[",
        json!({"project_name": "main", "version": Version::EXPORTED}),
        json!([{"layer": layers.objects, "partition": 0}, {"layer": layers.objects, "partition": 97},
               {"layer": layers.places, "partition": 0}, {"layer": layers.rooms, "partition": 0},
               {"layer": layers.buildings, "partition": 0}]),
        json!({"AGENTS": {"layer": layers.objects, "partition": 0},
               "OBJECTS": {"layer": layers.objects, "partition": 0},
               "PLACES": {"layer": layers.places, "partition": 0},
               "ROOMS": {"layer": layers.rooms, "partition": 0},
               "BUILDINGS": {"layer": layers.buildings, "partition": 0}}),
        metadata,
    )?;
    let mut edges = Links::default();
    let mut first = true;
    let mut emit = |record: Value, out: &mut dyn Write| -> std::io::Result<()> {
        if !first {
            out.write_all(b",")?;
        }
        first = false;
        serde_json::to_writer(&mut *out, &record).map_err(std::io::Error::other)
    };
    for node in nodes.values() {
        if synthetic(node.id) {
            report.synthetic_nodes += 1;
            if node.layer() == Layer::Level {
                for (room, fields, adjacent) in grouped_rooms(node) {
                    let record = json!({"id": room, "layer": layers.rooms, "partition": 0,
                                        "attributes": fields});
                    emit(record, &mut out)?;
                    report.nodes += 1;
                    if let Some(target) = node.parent.filter(|&target| !synthetic(target)) {
                        edges.link(target.0, room, None);
                    }
                    for other in adjacent {
                        edges.link(room, other, None);
                    }
                }
            }
            continue;
        }
        let mut fields = unflatten(&node.attributes, "");
        fields.insert(String::from("position"), json!(node.position));
        if !fields.contains_key("type") {
            fields.insert(String::from("type"), json!(default_type(node.layer())));
            fields.insert(String::from("name"), json!(node.name));
        }
        let record = json!({"id": node.id.0, "layer": dsg_layer(node.layer(), &layers),
                            "partition": 0, "attributes": fields});
        emit(record, &mut out)?;
        report.nodes += 1;
        match (node.parent, node.attributes.get(ROOM_ATTR)) {
            (Some(parent), _) if !synthetic(parent) => edges.link(parent.0, node.id.0, None),
            (_, Some(AttrValue::Text(room))) => {
                if let Some(room) = parse_symbol(room) {
                    edges.link(room, node.id.0, None);
                }
            }
            _ => {}
        }
    }
    for edge in store.edges() {
        let edge = edge?;
        tell(&mut read);
        let (Some(src), Some(dst)) = (nodes.get(&edge.src), nodes.get(&edge.dst)) else {
            continue;
        };
        let exported = !synthetic(src.id) && !synthetic(dst.id);
        let info = Some(&edge.attributes);
        match (&edge.relation, src.layer()) {
            (Relation::Traversable { .. }, Layer::Pose) => edges.link(src.id.0, dst.id.0, info),
            (Relation::Traversable { .. }, _) => report.summary_edges += 1,
            (Relation::Observational { .. }, _) => {
                if dst.parent == Some(src.id) || src.parent == Some(dst.id) {
                    edges.link(src.id.0, dst.id.0, info);
                } else {
                    report.other_observations += 1;
                }
            }
            (Relation::Symbolic { .. }, _) if exported => edges.link(src.id.0, dst.id.0, info),
            (Relation::Symbolic { .. }, _) => {}
        }
    }
    out.write_all(b"],\"edges\":[")?;
    for (index, (source, target, info)) in edges.edges.iter().enumerate() {
        if index > 0 {
            out.write_all(b",")?;
        }
        let record = json!({"source": source, "target": target, "info": info});
        serde_json::to_writer(&mut out, &record).map_err(std::io::Error::other)?;
    }
    report.edges = edges.edges.len();
    out.write_all(b"]}")?;
    out.flush()?;
    Ok(report)
}

/// The file's edges: at most one per node pair, each with its fields (those an edge of the
/// store kept, else spark-dsg's defaults).
#[derive(Default)]
struct Links {
    edges: Vec<(u64, u64, Map<String, Value>)>,
    at: HashMap<(u64, u64), usize>,
}

impl Links {
    /// The edge `a`-`b`; `attributes`, when an edge of the store had the pair, give its fields.
    fn link(&mut self, a: u64, b: u64, attributes: Option<&BTreeMap<String, AttrValue>>) {
        let fields = attributes
            .map(|attributes| unflatten(attributes, ""))
            .filter(|fields| fields.contains_key("type"));
        let pair = (a.min(b), a.max(b));
        match (self.at.get(&pair), fields) {
            (Some(&index), Some(fields)) => self.edges[index].2 = fields,
            (Some(_), None) => {}
            (None, fields) => {
                self.at.insert(pair, self.edges.len());
                let fields = fields.unwrap_or_else(super::default_edge_info);
                self.edges.push((a, b, fields));
            }
        }
    }
}

/// The rooms a synthetic floor Level holds: id, fields, adjacent rooms.
fn grouped_rooms(level: &Node) -> Vec<(u64, Map<String, Value>, Vec<u64>)> {
    let mut symbols: Vec<&str> = level
        .attributes
        .keys()
        .filter_map(|key| key.strip_prefix(ROOMS_PREFIX)?.split('.').next())
        .collect();
    symbols.dedup();
    symbols
        .into_iter()
        .filter_map(|room| {
            let id = parse_symbol(room)?;
            let root = format!("{ROOMS_PREFIX}{room}.");
            let mut fields = unflatten(&level.attributes, &root);
            fields
                .entry("type")
                .or_insert_with(|| json!("RoomNodeAttributes"));
            let adjacent = match level.attributes.get(&format!("{root}{ADJACENT_KEY}")) {
                Some(AttrValue::Text(text)) => text.split(' ').filter_map(parse_symbol).collect(),
                _ => Vec::new(),
            };
            Some((id, fields, adjacent))
        })
        .collect()
}

/// The id of a [`super::symbol`]: a letter and an index (`R3`), or `id` and a whole id.
pub(super) fn parse_symbol(text: &str) -> Option<u64> {
    if let Some(id) = text.strip_prefix("id").and_then(|id| id.parse().ok()) {
        return Some(id);
    }
    let mut chars = text.chars();
    let category = chars.next()?;
    let index: u64 = chars.as_str().parse().ok()?;
    if !category.is_ascii_graphic() || index >= 1 << 56 {
        return None;
    }
    Some((u64::from(category as u8) << 56) | index)
}
