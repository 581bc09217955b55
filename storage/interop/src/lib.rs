//! Scene graphs of other systems in and out of a SPADE store.
//!
//! [`spark_dsg`] reads and writes MIT-SPARK's spark-dsg JSON, the format Hydra saves its 3D
//! scene graphs in: [`spark_dsg::read_json`] then [`spark_dsg::to_scene`] give the nodes and
//! edges of the 3DLSG with a report of everything the mapping did (generated names, synthetic
//! nodes, skipped agents, dropped fields); [`write`] writes them into a store in a few durable
//! batches of one session, after checking them against what the store already holds;
//! [`spark_dsg::export_json`] writes a store back out.
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let file = br#"{"directed": false, "multigraph": false, "layer_ids": [2, 3, 4, 5],
//!   "nodes": [
//!     {"id": 8070450532247928832, "layer": 3, "attributes": {"type": "PlaceNodeAttributes",
//!       "position": [0.0, 0.0, 1.0], "name": ""}},
//!     {"id": 8070450532247928833, "layer": 3, "attributes": {"type": "PlaceNodeAttributes",
//!       "position": [3.0, 4.0, 1.0], "name": ""}}],
//!   "edges": [{"source": 8070450532247928832, "target": 8070450532247928833,
//!     "info": {"type": "EdgeAttributes", "weighted": true, "weight": 0.4}}]}"#;
//! let graph = spade_interop::spark_dsg::read_json(&file[..])?;
//! let scene = spade_interop::spark_dsg::to_scene(&graph)?;
//! // One synthetic building with one floor holds the two places, joined at their distance.
//! assert_eq!(scene.report.targets, 1);
//! assert_eq!(scene.report.poses, 2);
//! assert_eq!(scene.report.traversable_edges, 1);
//! # Ok(()) }
//! ```

use std::collections::{BTreeMap, HashMap};
use std::time::Instant;

use serde::Serialize;
use spade_model::{Edge, Layer, Node, NodeId, Relation};
use spade_storage::{Store, WriteBatch};

pub mod spark_dsg;

/// Where an imported node keeps the name it had in its file (spark-dsg's `name` field).
pub const ORIGINAL_NAME_ATTR: &str = "dsg.name";

/// Whether `node` answers to `name`: its name, or the name it had in the file it was imported
/// from ([`ORIGINAL_NAME_ATTR`]), which the import made unique among its siblings.
pub fn answers_to(node: &Node, name: &str) -> bool {
    node.name == name
        || matches!(
            node.attributes.get(ORIGINAL_NAME_ATTR),
            Some(spade_model::AttrValue::Text(original)) if original == name
        )
}

/// Why a file could not be imported or exported. Nothing was written.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The file could not be read.
    #[error("cannot read the file: {0}")]
    Io(#[from] std::io::Error),
    /// Not JSON, or a field of the wrong type or out of range.
    #[error("not a spark-dsg file: at {path} (line {line}, column {column}): {message}")]
    Json {
        /// Where in the file: `nodes[12].id`.
        path: String,
        /// Line, from 1.
        line: usize,
        /// Column, from 1 (in a file of one line, the byte offset plus one).
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// The graph breaks a rule of spark-dsg or of the mapping.
    #[error("not a valid spark-dsg graph: {message}")]
    Graph {
        /// What is wrong, and where.
        message: String,
    },
    /// A header of a version this importer does not know.
    #[error("spark-dsg version {version} is not supported (1.x is)")]
    Version {
        /// The header's version.
        version: spark_dsg::Version,
    },
    /// A file in spark-dsg's binary format (`.sparkdsg`), which is not read yet.
    #[error(
        "this is spark-dsg's binary format (.sparkdsg), which SPADE does not read yet: save the \
         graph as JSON (spark_dsg: `graph.save(\"graph.json\")`) and import that"
    )]
    Binary,
    /// The graph conflicts with what the store holds (checked before anything is written).
    #[error("the store already holds {0}")]
    Conflict(String),
    /// The store refused or failed a batch.
    #[error(transparent)]
    Store(#[from] spade_storage::Error),
}

/// Nodes and edges for the store, parents before children, and what the mapping did.
#[derive(Clone, Debug)]
pub struct Imported {
    /// The nodes: Targets, Levels, Poses, Features.
    pub nodes: Vec<Node>,
    /// The edges.
    pub edges: Vec<Edge>,
    /// What became of the file.
    pub report: ImportReport,
}

/// What an import made of a file: counts of what was written, and of everything that was
/// generated, placed by a rule, kept elsewhere or skipped.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ImportReport {
    /// The file's version (`1.0.0` for the legacy encoding).
    pub version: String,
    /// Nodes in the file.
    pub file_nodes: usize,
    /// Edges in the file.
    pub file_edges: usize,
    /// Targets written.
    pub targets: usize,
    /// Levels written.
    pub levels: usize,
    /// Poses written.
    pub poses: usize,
    /// Features written.
    pub features: usize,
    /// Traversable edges written (place-place, and the derived ones).
    pub traversable_edges: usize,
    /// Observational edges written (place-object).
    pub observational_edges: usize,
    /// Symbolic edges written (parent-child links, adjacency).
    pub symbolic_edges: usize,
    /// Nodes made by the import.
    pub synthetic: Synthetic,
    /// What became of the rooms.
    pub rooms: Rooms,
    /// Places without a room, put on the floor nearest their height of their building (or of
    /// the nearest target).
    pub places_without_room: usize,
    /// Objects without a place, put under the place nearest them.
    pub objects_without_place: usize,
    /// Names generated or made unique.
    pub names: Names,
    /// Traversable edges derived from the place edges crossing between two targets or levels.
    pub derived: Derived,
    /// What was not imported.
    pub skipped: Skipped,
    /// Attribute fields not kept (too long for the store), by field, with how many times.
    pub dropped_fields: BTreeMap<String, u64>,
    /// The pieces of the pose graph (poses joined by traversable edges), largest first: a
    /// route exists between two poses exactly when they are in one piece.
    pub pose_components: Vec<usize>,
}

/// Nodes the import made.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Synthetic {
    /// A Target for a map without buildings.
    pub targets: usize,
    /// A Level for each floor of several rooms (or of a building without rooms).
    pub levels: usize,
}

/// What became of the rooms.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Rooms {
    /// Rooms that are a floor by themselves: each is a Level.
    pub as_levels: usize,
    /// Rooms of a floor of several: kept as fields of the floor's Level, their places marked.
    pub grouped: usize,
    /// Links of a grouped room (to its places, its building), kept as that grouping.
    pub links_as_grouping: usize,
}

/// Names generated or changed.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Names {
    /// Nodes without a name, named by their symbol (`p1920`).
    pub generated: usize,
    /// Names a sibling already had, made unique by the symbol (`chair (O12)`); the original
    /// stays in `dsg.name`.
    pub made_unique: usize,
}

/// Edges the import derived.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Derived {
    /// Target-Target traversable edges.
    pub target_edges: usize,
    /// Level-Level traversable edges.
    pub level_edges: usize,
}

/// What was not imported, counted.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Skipped {
    /// Agent nodes (a robot's trajectory: layer 2, partition 97).
    pub agents: usize,
    /// Nodes of layers SPADE does not map.
    pub other_layer_nodes: usize,
    /// Edges with an end among those.
    pub edges_of_skipped_nodes: usize,
    /// Objects in a map without places.
    pub objects_without_places: usize,
    /// Links between nodes that have no store node to join.
    pub links: usize,
    /// The file's mesh.
    pub mesh: bool,
}

impl ImportReport {
    fn new(graph: &spark_dsg::DsgGraph) -> ImportReport {
        ImportReport {
            version: graph.version.to_string(),
            file_nodes: graph.nodes.len(),
            file_edges: graph.edges.len(),
            skipped: Skipped {
                mesh: graph.had_mesh,
                ..Skipped::default()
            },
            ..ImportReport::default()
        }
    }

    fn count(&mut self, nodes: &[Node], edges: &[Edge]) {
        for node in nodes {
            match node.layer() {
                Layer::Target => self.targets += 1,
                Layer::Level => self.levels += 1,
                Layer::Pose => self.poses += 1,
                Layer::Feature => self.features += 1,
            }
        }
        let poses: HashMap<NodeId, usize> = nodes
            .iter()
            .filter(|node| node.layer() == Layer::Pose)
            .enumerate()
            .map(|(index, node)| (node.id, index))
            .collect();
        let mut pieces = Pieces::new(poses.len());
        for edge in edges {
            match edge.relation {
                Relation::Traversable { .. } => {
                    self.traversable_edges += 1;
                    if let (Some(&a), Some(&b)) = (poses.get(&edge.src), poses.get(&edge.dst)) {
                        pieces.join(a, b);
                    }
                }
                Relation::Observational { .. } => self.observational_edges += 1,
                Relation::Symbolic { .. } => self.symbolic_edges += 1,
            }
        }
        self.pose_components = pieces.sizes();
    }
}

/// Union-find over the poses.
struct Pieces {
    parent: Vec<usize>,
}

impl Pieces {
    fn new(len: usize) -> Pieces {
        Pieces {
            parent: (0..len).collect(),
        }
    }

    fn root(&mut self, mut at: usize) -> usize {
        while self.parent[at] != at {
            self.parent[at] = self.parent[self.parent[at]];
            at = self.parent[at];
        }
        at
    }

    fn join(&mut self, a: usize, b: usize) {
        let (a, b) = (self.root(a), self.root(b));
        self.parent[a.max(b)] = a.min(b);
    }

    /// The pieces' sizes, largest first.
    fn sizes(&mut self) -> Vec<usize> {
        let mut sizes: HashMap<usize, usize> = HashMap::new();
        for at in 0..self.parent.len() {
            *sizes.entry(self.root(at)).or_default() += 1;
        }
        let mut sizes: Vec<usize> = sizes.into_values().collect();
        sizes.sort_unstable_by(|a, b| b.cmp(a));
        sizes
    }
}

/// How [`write`] went.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WriteReport {
    /// The session every batch was written in.
    pub session: String,
    /// Batches committed, each one revision and one flush.
    pub batches: usize,
    /// The first and last revision written.
    pub revisions: [u64; 2],
    /// Nodes and edges written.
    pub records: usize,
    /// Wall-clock seconds, flushes included.
    pub seconds: f64,
}

/// Writes `imported` into `store` in durable batches of about `batch_records` records, all in
/// `session`: each Target with its Levels (a Target names its transition Level), then the
/// Poses, the Features and the edges. `progress(done, total)` after each batch.
///
/// Before the first batch every node is checked against the store: a node of another layer or
/// parent under one of the file's ids, or a sibling of another id holding one of its names, is a
/// [`ImportError::Conflict`] and nothing is written. Importing the same file again rewrites the
/// same nodes and edges (ids come from the file), so an import cut short is completed by running
/// it again.
///
/// # Errors
/// [`ImportError::Conflict`] as above; [`ImportError::Store`] if a batch is refused or cannot be
/// written (the batches before it stay committed).
pub fn write(
    store: &Store,
    imported: &Imported,
    session: &str,
    batch_records: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<WriteReport, ImportError> {
    check_against(store, &imported.nodes)?;
    let started = Instant::now();
    let total = imported.nodes.len() + imported.edges.len();
    let batch_records = batch_records.max(1);
    let mut levels_of: HashMap<_, Vec<&Node>> = HashMap::new();
    for node in &imported.nodes {
        if node.layer() == Layer::Level
            && let Some(parent) = node.parent
        {
            levels_of.entry(parent).or_default().push(node);
        }
    }
    let mut batch = WriteBatch::new(session);
    let mut report = WriteReport {
        session: session.to_owned(),
        batches: 0,
        revisions: [0, 0],
        records: 0,
        seconds: 0.0,
    };
    let mut commit =
        |batch: &mut WriteBatch, report: &mut WriteReport| -> Result<(), ImportError> {
            if batch.is_empty() {
                return Ok(());
            }
            let revision = store.apply(batch)?.revision;
            if report.batches == 0 {
                report.revisions[0] = revision;
            }
            report.revisions[1] = revision;
            report.batches += 1;
            report.records += batch.len();
            progress(report.records, total);
            *batch = WriteBatch::new(session);
            Ok(())
        };
    for node in &imported.nodes {
        match node.layer() {
            Layer::Target => {
                if batch.len() >= batch_records {
                    commit(&mut batch, &mut report)?;
                }
                batch.upsert_node(node.clone());
                for level in levels_of.get(&node.id).into_iter().flatten() {
                    batch.upsert_node((*level).clone());
                }
            }
            Layer::Level => {}
            Layer::Pose | Layer::Feature => {
                batch.upsert_node(node.clone());
                if batch.len() >= batch_records {
                    commit(&mut batch, &mut report)?;
                }
            }
        }
    }
    commit(&mut batch, &mut report)?;
    for edge in &imported.edges {
        batch.upsert_edge(edge.clone());
        if batch.len() >= batch_records {
            commit(&mut batch, &mut report)?;
        }
    }
    commit(&mut batch, &mut report)?;
    report.seconds = started.elapsed().as_secs_f64();
    Ok(report)
}

/// The conflicts a batch would find only part of the way through the import. A store without
/// nodes has none: its two reads a node are skipped then.
fn check_against(store: &Store, nodes: &[Node]) -> Result<(), ImportError> {
    let counts = store.counts()?;
    if Layer::ALL.iter().all(|&layer| counts.nodes_in(layer) == 0) {
        return Ok(());
    }
    for node in nodes {
        if let Some(stored) = store.node(node.id)?
            && (stored.layer() != node.layer() || stored.parent != node.parent)
        {
            return Err(ImportError::Conflict(format!(
                "node {} as a {} under {:?}; the file has it as a {} under {:?}",
                node.id,
                stored.layer(),
                stored.parent,
                node.layer(),
                node.parent
            )));
        }
        if let Some(owner) = store.child_by_name(node.member_of(), &node.name)?
            && owner != node.id
        {
            return Err(ImportError::Conflict(format!(
                "a node {owner} named {:?} in {}, where the file puts node {}",
                node.name,
                node.member_of(),
                node.id
            )));
        }
    }
    Ok(())
}
