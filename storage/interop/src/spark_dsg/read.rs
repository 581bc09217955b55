//! Reading a spark-dsg JSON file into a [`DsgGraph`]: both encodings, every structural rule of
//! spark-dsg checked before anything is mapped.

use std::collections::HashMap;
use std::io::{BufRead, Read};

use serde::Deserialize;
use serde_json::{Map, Value};

use super::{DsgEdge, DsgGraph, DsgLayers, DsgNode, Version};
use crate::ImportError;

/// The file as serde reads it; extra fields are ignored (spark-dsg ignores them too).
#[derive(Deserialize)]
struct RawFile {
    #[serde(rename = "SPARK_DSG_header")]
    header: Option<RawHeader>,
    nodes: Vec<RawNode>,
    edges: Vec<RawEdge>,
    #[serde(default)]
    layer_names: Option<Value>,
    #[serde(default)]
    metadata: Option<Map<String, Value>>,
    #[serde(default)]
    mesh: Option<serde::de::IgnoredAny>,
}

#[derive(Deserialize)]
struct RawHeader {
    version: Version,
}

#[derive(Deserialize)]
struct RawNode {
    id: u64,
    layer: u64,
    #[serde(default)]
    partition: Option<u64>,
    /// A legacy agent's time stamp (its attributes have none).
    #[serde(default)]
    timestamp: Option<serde::de::IgnoredAny>,
    attributes: Map<String, Value>,
}

#[derive(Deserialize)]
struct RawEdge {
    source: u64,
    target: u64,
    #[serde(default)]
    info: Map<String, Value>,
}

/// Reads a spark-dsg JSON file: the current encoding (with its `SPARK_DSG_header`, 1.x) or the
/// legacy header-less one (read as 1.0.0). The file is parsed as it is read, never held whole.
///
/// # Errors
/// [`ImportError::Json`] with the path of the bad field and its line and column when the file
/// is not JSON or a field has the wrong type (an id written as a float, a number beyond 64
/// bits); [`ImportError::Graph`] when the graph breaks a rule of spark-dsg (a node twice, an edge
/// to a node that is not in the file, two edges between one pair, a self-loop, id 0);
/// [`ImportError::Version`] for a header of another major version; [`ImportError::Binary`] for a
/// file in spark-dsg's binary format.
pub fn read_json(reader: impl Read) -> Result<DsgGraph, ImportError> {
    let mut reader = std::io::BufReader::new(reader);
    if is_binary(reader.fill_buf()?) {
        return Err(ImportError::Binary);
    }
    let mut json = serde_json::Deserializer::from_reader(reader);
    let raw: RawFile = serde_path_to_error::deserialize(&mut json).map_err(json_error)?;
    json.end().map_err(|error| ImportError::Json {
        path: String::from("(after the graph)"),
        line: error.line(),
        column: error.column(),
        message: error.to_string(),
    })?;
    from_raw(raw)
}

/// Whether a file starts as spark-dsg's binary format does: a msgpack array of 32-bit length
/// holding the header's `SPARK_DSG` tag.
fn is_binary(start: &[u8]) -> bool {
    start.first() == Some(&0xdd) && start.windows(9).take(16).any(|tag| tag == b"SPARK_DSG")
}

fn json_error(error: serde_path_to_error::Error<serde_json::Error>) -> ImportError {
    let path = error.path().to_string();
    let inner = error.into_inner();
    ImportError::Json {
        path,
        line: inner.line(),
        column: inner.column(),
        message: inner.to_string(),
    }
}

fn from_raw(raw: RawFile) -> Result<DsgGraph, ImportError> {
    let legacy = raw.header.is_none();
    let version = raw.header.map_or(Version::LEGACY, |header| header.version);
    if version.major != 1 {
        return Err(ImportError::Version { version });
    }
    let layers = match &raw.layer_names {
        Some(names) if !legacy => DsgLayers::from_names(names)?,
        _ => DsgLayers::default(),
    };
    let mut graph = DsgGraph {
        version,
        layers,
        nodes: Vec::with_capacity(raw.nodes.len()),
        edges: Vec::with_capacity(raw.edges.len()),
        metadata: raw.metadata.unwrap_or_default(),
        had_mesh: raw.mesh.is_some(),
    };
    let mut index_of: HashMap<u64, usize> = HashMap::with_capacity(raw.nodes.len());
    for (index, node) in raw.nodes.into_iter().enumerate() {
        if node.id == 0 {
            return Err(graph_error(format!(
                "nodes[{index}]: node id 0 is reserved by spade (valid ids are 1..2^64-1)"
            )));
        }
        if let Some(first) = index_of.insert(node.id, index) {
            return Err(graph_error(format!(
                "nodes[{index}]: node {} (id {}) appears twice, first at nodes[{first}]",
                super::symbol(node.id),
                node.id
            )));
        }
        // A legacy file has no partitions: spark-dsg takes an agent's from its symbol (its
        // record has a timestamp); every other node is in partition 0.
        let partition = match node.partition {
            Some(partition) => partition,
            None if legacy && node.timestamp.is_some() => node.id >> 56,
            None => 0,
        };
        let mut attributes = node.attributes;
        super::attrs::normalise_legacy(&mut attributes);
        graph.nodes.push(DsgNode {
            id: node.id,
            layer: node.layer,
            partition,
            attributes,
        });
    }
    let mut pairs: HashMap<(u64, u64), usize> = HashMap::with_capacity(raw.edges.len());
    for (index, edge) in raw.edges.into_iter().enumerate() {
        for (end, id) in [("source", edge.source), ("target", edge.target)] {
            if !index_of.contains_key(&id) {
                return Err(graph_error(format!(
                    "edges[{index}]: {end} {} (id {id}) is not a node of the file",
                    super::symbol(id)
                )));
            }
        }
        if edge.source == edge.target {
            return Err(graph_error(format!(
                "edges[{index}]: joins node {} to itself",
                super::symbol(edge.source)
            )));
        }
        let pair = (edge.source.min(edge.target), edge.source.max(edge.target));
        if let Some(first) = pairs.insert(pair, index) {
            return Err(graph_error(format!(
                "edges[{index}]: a second edge between {} and {} (the first is edges[{first}]); \
                 spark-dsg keeps at most one edge per node pair",
                super::symbol(pair.0),
                super::symbol(pair.1)
            )));
        }
        graph.edges.push(DsgEdge {
            source: edge.source,
            target: edge.target,
            info: edge.info,
        });
    }
    Ok(graph)
}

fn graph_error(message: String) -> ImportError {
    ImportError::Graph { message }
}

impl DsgLayers {
    /// The layers a 1.1.x file names (`layer_names`: a name -> `{layer, partition}` map, or in
    /// 1.1.0 a name -> layer id map); names it does not give keep their defaults.
    fn from_names(names: &Value) -> Result<DsgLayers, ImportError> {
        let mut layers = DsgLayers::default();
        let Some(names) = names.as_object() else {
            return Err(graph_error(String::from(
                "layer_names: expected an object of layer names",
            )));
        };
        for (name, key) in names {
            let layer = match key {
                Value::Number(number) => number.as_u64(),
                Value::Object(key) => key.get("layer").and_then(Value::as_u64),
                Value::Null | Value::Bool(_) | Value::String(_) | Value::Array(_) => None,
            };
            let Some(layer) = layer else {
                return Err(graph_error(format!(
                    "layer_names.{name}: expected a layer id or {{\"layer\": id, \"partition\": id}}"
                )));
            };
            match name.as_str() {
                "OBJECTS" => layers.objects = layer,
                "PLACES" => layers.places = layer,
                "ROOMS" => layers.rooms = layer,
                "BUILDINGS" => layers.buildings = layer,
                _ => {}
            }
        }
        Ok(layers)
    }
}
