//! Hydra's scene graphs, as MIT-SPARK's spark-dsg saves them.
//!
//! A spark-dsg graph has layers of nodes (2 objects, with agents in partition 97; 3 places;
//! 4 rooms; 5 buildings), undirected edges inside a layer, and interlayer edges that are
//! parent-child links (the end in the higher layer is the parent, whatever the order of
//! `source` and `target`). [`read_json`] reads a file, [`to_scene`] maps it onto the 3DLSG (the
//! README's "Importing a Hydra scene graph" says what becomes of every layer and field), and
//! [`export_json`] writes a store back out as a file spark-dsg 1.1.x loads.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

mod attrs;
mod export;
mod floors;
mod mapping;
mod read;

pub use export::{ExportReport, export_json};
pub use mapping::to_scene;
pub use read::read_json;

/// The attribute key prefix of the fields a node or edge had in spark-dsg, each as a typed
/// value (`dsg.semantic_label`, `dsg.bounding_box.dimensions`, ...).
pub const ATTR_PREFIX: &str = "dsg.";
/// The prefix of the fields kept as their JSON text, because no typed value holds them exactly
/// (a null, an array of objects, an integer beyond 64-bit signed range).
pub const JSON_ATTR_PREFIX: &str = "dsg_json.";
/// Set on a node the import made that the file does not have (a Target for a map without
/// buildings, a Level for a floor of several rooms); the export leaves such nodes out.
pub const SYNTHETIC_ATTR: &str = "import.synthetic";
/// On the first Target: the file's graph metadata, as JSON text.
pub const GRAPH_METADATA_ATTR: &str = "import.graph_metadata";
/// On a Pose of a floor of several rooms: the symbol of its room (`R3`).
pub const ROOM_ATTR: &str = "import.room";
/// The prefix of a room's fields kept on its floor's Level: `rooms.R3.` then `dsg.` and the
/// field.
pub const ROOMS_PREFIX: &str = "rooms.";

/// A spark-dsg file version.
#[derive(Deserialize, Serialize, Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Version {
    /// Major version: only 1 is known.
    pub major: u32,
    /// Minor version.
    pub minor: u32,
    /// Patch version.
    pub patch: u32,
}

impl Version {
    /// What spark-dsg reads a file without a header as.
    pub const LEGACY: Version = Version {
        major: 1,
        minor: 0,
        patch: 0,
    };
    /// The version the export writes.
    pub const EXPORTED: Version = Version {
        major: 1,
        minor: 1,
        patch: 3,
    };
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.patch)
    }
}

/// The layer ids of the Hydra layers SPADE maps (from `layer_names` when a file gives them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DsgLayers {
    /// Objects (partition 0) and agents (any other partition).
    pub objects: u64,
    /// Places.
    pub places: u64,
    /// Rooms.
    pub rooms: u64,
    /// Buildings.
    pub buildings: u64,
}

impl Default for DsgLayers {
    fn default() -> DsgLayers {
        DsgLayers {
            objects: 2,
            places: 3,
            rooms: 4,
            buildings: 5,
        }
    }
}

/// What a node of the file is to SPADE.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum DsgKind {
    /// Layer 2, partition 0.
    Object,
    /// Layer 2, another partition: a robot's trajectory.
    Agent,
    /// Layer 3.
    Place,
    /// Layer 4.
    Room,
    /// Layer 5.
    Building,
    /// Any other layer (a mesh layer, 2D places, a layer of another project).
    Other,
}

/// A spark-dsg graph as read from a file.
#[derive(Clone, Debug, PartialEq)]
pub struct DsgGraph {
    /// The header's version ([`Version::LEGACY`] without one).
    pub version: Version,
    /// The layer ids.
    pub layers: DsgLayers,
    /// The nodes, in file order.
    pub nodes: Vec<DsgNode>,
    /// The edges, in file order: at most one per node pair, both ends nodes of the file.
    pub edges: Vec<DsgEdge>,
    /// The graph's metadata.
    pub metadata: Map<String, Value>,
    /// The file carried a mesh (not imported).
    pub had_mesh: bool,
}

impl DsgGraph {
    /// What `node` is.
    pub fn kind(&self, node: &DsgNode) -> DsgKind {
        let layers = &self.layers;
        match node.layer {
            layer if layer == layers.objects && node.partition == 0 => DsgKind::Object,
            layer if layer == layers.objects => DsgKind::Agent,
            layer if layer == layers.places => DsgKind::Place,
            layer if layer == layers.rooms => DsgKind::Room,
            layer if layer == layers.buildings => DsgKind::Building,
            _ => DsgKind::Other,
        }
    }
}

/// A node of a spark-dsg file.
#[derive(Clone, Debug, PartialEq)]
pub struct DsgNode {
    /// Its id: a [`symbol`] (a letter in the top byte, an index below it).
    pub id: u64,
    /// Its layer id.
    pub layer: u64,
    /// Its partition (0 but for agents).
    pub partition: u64,
    /// Its attributes, as in the file (the legacy encodings of a colour and a bounding box
    /// rewritten to the current ones).
    pub attributes: Map<String, Value>,
}

impl DsgNode {
    /// The `position` attribute, if it is three finite numbers.
    pub fn position(&self) -> Option<[f64; 3]> {
        let values = self.attributes.get("position")?.as_array()?;
        match values.as_slice() {
            [x, y, z] => {
                let point = [x.as_f64()?, y.as_f64()?, z.as_f64()?];
                point.iter().all(|v| v.is_finite()).then_some(point)
            }
            _ => None,
        }
    }

    /// The `name` attribute, if it is not empty.
    pub fn name(&self) -> Option<&str> {
        self.attributes
            .get("name")
            .and_then(Value::as_str)
            .filter(|name| !name.is_empty())
    }
}

/// An edge of a spark-dsg file.
#[derive(Clone, Debug, PartialEq)]
pub struct DsgEdge {
    /// One end.
    pub source: u64,
    /// The other end.
    pub target: u64,
    /// Its attributes (`weight`: for places, Hydra's obstacle clearance in metres).
    pub info: Map<String, Value>,
}

/// The fields spark-dsg gives an edge it was told nothing about.
pub(crate) fn default_edge_info() -> Map<String, Value> {
    let mut info = Map::new();
    info.insert(String::from("type"), Value::from("EdgeAttributes"));
    info.insert(String::from("weighted"), Value::from(false));
    info.insert(String::from("weight"), Value::from(1.0));
    info.insert(String::from("metadata"), Value::Object(Map::new()));
    info
}

/// spark-dsg's name of an id: its top byte as a letter, then the index below it (`p1920`).
pub fn symbol(id: u64) -> String {
    let category = (id >> 56) as u8;
    let index = id & ((1 << 56) - 1);
    if category.is_ascii_graphic() {
        format!("{}{index}", category as char)
    } else {
        format!("id{id}")
    }
}
