//! A spark-dsg graph mapped onto the 3DLSG. The README's "Importing a Hydra scene graph" is
//! the user's account of these rules; the tests hold them to it.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

use serde_json::{Map, Value};
use spade_model::{AttrValue, Edge, InspectionStatus, LayerFields, Node, NodeId, Relation};

use super::attrs::{self, Sink};
use super::floors::{self, Floor};
use super::{DsgGraph, DsgKind, DsgNode, ROOM_ATTR, SYNTHETIC_ATTR, symbol};
use crate::{ImportError, ImportReport, Imported};

mod edges;

use edges::{Fields, parent_child};

/// Under a grouped room's fields: the symbols of the rooms it is adjacent to.
pub(super) const ADJACENT_KEY: &str = "adjacent";

/// On a Target-Target or Level-Level edge the import derived from the place edges.
pub const DERIVED_ATTR: &str = "import.derived";

/// The farthest a position may be from the origin along any axis, metres: beyond it a distance
/// between two nodes could overflow (a millionth of the range of a 64-bit float's square).
pub const MAX_COORDINATE_M: f64 = 1e12;

/// The structural rank of a kind: an interlayer edge's parent is its higher-ranked end.
fn rank(kind: DsgKind) -> Option<u8> {
    match kind {
        DsgKind::Object => Some(0),
        DsgKind::Place => Some(1),
        DsgKind::Room => Some(2),
        DsgKind::Building => Some(3),
        DsgKind::Agent | DsgKind::Other => None,
    }
}

/// Maps `graph` onto the 3DLSG: nodes parents first (targets, levels, poses, features), then
/// edges. Ids are the file's (an edge's id is derived from its ends and relation), so mapping
/// the same file twice gives the same scene.
///
/// # Errors
/// [`ImportError::Graph`] when a place or an object has no finite position.
pub fn to_scene(graph: &DsgGraph) -> Result<Imported, ImportError> {
    Mapper::new(graph)?.run()
}

struct Mapper<'g> {
    graph: &'g DsgGraph,
    kinds: HashMap<u64, DsgKind>,
    nodes: HashMap<u64, &'g DsgNode>,
    /// Each mapped node's structural parent in the file (the nearest layer above wins).
    parents: HashMap<u64, (u8, u64)>,
    /// Interlayer links that were not a node's parent: (child, parent).
    other_links: Vec<(u64, u64)>,
    report: ImportReport,
    /// The names taken, by parent.
    names: HashSet<(Option<u64>, String)>,
    out_nodes: Vec<Node>,
    out_edges: Vec<Edge>,
    /// The Level each room became or was grouped into, and whether it is the room itself.
    room_level: HashMap<u64, (u64, bool)>,
    /// Each written node's place in `out_nodes`.
    written: HashMap<u64, usize>,
    /// The ids of the edges written so far.
    edge_ids: HashSet<u64>,
    /// Each file edge's place in the file, by its ends (lower id first).
    edge_index: HashMap<(u64, u64), usize>,
    /// The rooms each grouped room is adjacent to.
    room_adjacency: BTreeMap<u64, BTreeSet<u64>>,
}

impl<'g> Mapper<'g> {
    fn new(graph: &'g DsgGraph) -> Result<Mapper<'g>, ImportError> {
        let mut mapper = Mapper {
            graph,
            kinds: HashMap::with_capacity(graph.nodes.len()),
            nodes: HashMap::with_capacity(graph.nodes.len()),
            parents: HashMap::new(),
            other_links: Vec::new(),
            report: ImportReport::new(graph),
            names: HashSet::new(),
            out_nodes: Vec::new(),
            out_edges: Vec::new(),
            room_level: HashMap::new(),
            written: HashMap::new(),
            room_adjacency: BTreeMap::new(),
            edge_ids: HashSet::new(),
            edge_index: graph
                .edges
                .iter()
                .enumerate()
                .map(|(index, edge)| {
                    let (a, b) = (edge.source, edge.target);
                    ((a.min(b), a.max(b)), index)
                })
                .collect(),
        };
        for (index, node) in graph.nodes.iter().enumerate() {
            let kind = graph.kind(node);
            if matches!(kind, DsgKind::Place | DsgKind::Object) && node.position().is_none() {
                return Err(ImportError::Graph {
                    message: format!(
                        "nodes[{index}]: {} has no position of three finite numbers",
                        symbol(node.id)
                    ),
                });
            }
            if let Some(point) = node.position()
                && point.iter().any(|value| value.abs() > MAX_COORDINATE_M)
            {
                return Err(ImportError::Graph {
                    message: format!(
                        "nodes[{index}]: {} is at {point:?}, beyond {MAX_COORDINATE_M:e} m of the \
                         origin (distances from it would not be finite)",
                        symbol(node.id)
                    ),
                });
            }
            match kind {
                DsgKind::Agent => mapper.report.skipped.agents += 1,
                DsgKind::Other => mapper.report.skipped.other_layer_nodes += 1,
                DsgKind::Object | DsgKind::Place | DsgKind::Room | DsgKind::Building => {}
            }
            mapper.kinds.insert(node.id, kind);
            mapper.nodes.insert(node.id, node);
        }
        for edge in &graph.edges {
            let (a, b) = (mapper.kinds[&edge.source], mapper.kinds[&edge.target]);
            let (Some(rank_a), Some(rank_b)) = (rank(a), rank(b)) else {
                mapper.report.skipped.edges_of_skipped_nodes += 1;
                continue;
            };
            if rank_a == rank_b {
                continue;
            }
            let (child, parent, parent_rank) = if rank_a < rank_b {
                (edge.source, edge.target, rank_b)
            } else {
                (edge.target, edge.source, rank_a)
            };
            match mapper.parents.get(&child) {
                Some(&(rank, _)) if rank <= parent_rank => {
                    mapper.other_links.push((child, parent));
                }
                Some(&(_, other)) => {
                    mapper.other_links.push((child, other));
                    mapper.parents.insert(child, (parent_rank, parent));
                }
                None => {
                    mapper.parents.insert(child, (parent_rank, parent));
                }
            }
        }
        Ok(mapper)
    }

    fn of_kind(&self, kind: DsgKind) -> impl Iterator<Item = &'g DsgNode> + '_ {
        self.graph
            .nodes
            .iter()
            .filter(move |node| self.kinds[&node.id] == kind)
    }

    fn parent_of(&self, child: u64, kind: DsgKind) -> Option<u64> {
        self.parents
            .get(&child)
            .map(|&(_, parent)| parent)
            .filter(|parent| self.kinds[parent] == kind)
    }

    /// An id no node of the file and no node made so far has (each made node is written
    /// before the next id is asked for).
    fn fresh_id(&self, category: u8) -> u64 {
        let mut id = (u64::from(category) << 56) | (1 << 55);
        while self.kinds.contains_key(&id) || self.written.contains_key(&id) {
            id += 1;
        }
        id
    }

    /// A name for a node under `parent`: the file's, else its symbol; made unique among its
    /// siblings by its symbol.
    fn name(&mut self, parent: Option<u64>, id: u64, given: Option<&str>) -> String {
        let base = match given {
            Some(name) => name.to_owned(),
            None => {
                self.report.names.generated += 1;
                symbol(id)
            }
        };
        let mut name = base.clone();
        let mut attempt = 1;
        while self.names.contains(&(parent, name.clone())) {
            name = if attempt == 1 {
                format!("{base} ({})", symbol(id))
            } else {
                format!("{base} ({}, {attempt})", symbol(id))
            };
            attempt += 1;
        }
        if name != base {
            self.report.names.made_unique += 1;
        }
        self.names.insert((parent, name.clone()));
        name
    }

    fn attributes(&mut self, node: &DsgNode) -> BTreeMap<String, AttrValue> {
        let mut attributes = BTreeMap::new();
        attrs::flatten(
            &node.attributes,
            "",
            &["position"],
            &mut Sink {
                attributes: &mut attributes,
                dropped: &mut self.report.dropped_fields,
            },
        );
        attributes
    }

    fn run(mut self) -> Result<Imported, ImportError> {
        let targets = self.targets();
        self.keep_graph_metadata();
        let floors = self.floors(&targets);
        self.levels(&targets, &floors);
        self.places(&targets, &floors);
        self.objects();
        self.edges();
        self.report.count(&self.out_nodes, &self.out_edges);
        Ok(Imported {
            nodes: self.out_nodes,
            edges: self.out_edges,
            report: self.report,
        })
    }

    /// The Targets: every building, or one synthetic Target for a map without buildings.
    /// Returns (id, position) of each, in file order.
    fn targets(&mut self) -> Vec<(u64, [f64; 3])> {
        let buildings: Vec<&DsgNode> = self.of_kind(DsgKind::Building).collect();
        let mut targets = Vec::new();
        for building in buildings {
            let position = building
                .position()
                .unwrap_or_else(|| self.centroid(DsgKind::Place));
            let name = self.name(None, building.id, building.name());
            let mut node = Node::target(NodeId(building.id), &name, "building", position);
            node.attributes = self.attributes(building);
            self.push_node(node);
            targets.push((building.id, position));
        }
        let has_content = self.of_kind(DsgKind::Place).next().is_some()
            || self.of_kind(DsgKind::Room).next().is_some();
        if targets.is_empty() && has_content {
            let id = self.fresh_id(b'B');
            let position = self.centroid(DsgKind::Place);
            let name = self.name(None, id, Some("building"));
            let node = Node::target(NodeId(id), &name, "building", position)
                .with_attribute(SYNTHETIC_ATTR, AttrValue::Bool(true));
            self.push_node(node);
            self.report.synthetic.targets += 1;
            targets.push((id, position));
        }
        targets
    }

    /// The file's graph metadata, on the first Target.
    fn keep_graph_metadata(&mut self) {
        if self.graph.metadata.is_empty() {
            return;
        }
        let text = Value::Object(self.graph.metadata.clone()).to_string();
        match self.out_nodes.first_mut() {
            Some(target) if text.len() <= spade_storage::MAX_TEXT_BYTES => {
                target
                    .attributes
                    .insert(super::GRAPH_METADATA_ATTR.to_owned(), AttrValue::Text(text));
            }
            _ => {
                *self
                    .report
                    .dropped_fields
                    .entry(String::from("(graph metadata)"))
                    .or_default() += 1;
            }
        }
    }

    fn centroid(&self, kind: DsgKind) -> [f64; 3] {
        let mut sum = [0.0; 3];
        let mut count = 0.0;
        for point in self.of_kind(kind).filter_map(DsgNode::position) {
            for axis in 0..3 {
                sum[axis] += point[axis];
            }
            count += 1.0;
        }
        if count == 0.0 {
            return [0.0; 3];
        }
        sum.map(|value| value / count)
    }

    /// The target a node with no structural parent there belongs to: the nearest in the plane.
    fn nearest_target(targets: &[(u64, [f64; 3])], position: Option<[f64; 3]>) -> u64 {
        let Some(point) = position else {
            return targets[0].0;
        };
        targets
            .iter()
            .min_by(|a, b| planar(a.1, point).total_cmp(&planar(b.1, point)))
            .map_or(targets[0].0, |target| target.0)
    }

    /// Each target's floors, lowest first, from its rooms' heights.
    fn floors(&mut self, targets: &[(u64, [f64; 3])]) -> HashMap<u64, Vec<Floor>> {
        let mut rooms_of: HashMap<u64, Vec<(u64, f64)>> = HashMap::new();
        let rooms: Vec<&DsgNode> = self.of_kind(DsgKind::Room).collect();
        for room in rooms {
            let target = match self.parent_of(room.id, DsgKind::Building) {
                Some(building) => building,
                None => Self::nearest_target(targets, room.position()),
            };
            let height = room.position().map_or(0.0, |point| point[2]);
            rooms_of.entry(target).or_default().push((room.id, height));
        }
        targets
            .iter()
            .map(|&(target, position)| {
                let floors = match rooms_of.remove(&target) {
                    Some(rooms) => floors::floors(rooms),
                    None => vec![Floor {
                        rooms: Vec::new(),
                        height: position[2],
                    }],
                };
                (target, floors)
            })
            .collect()
    }

    /// The Levels: a floor of one room is that room; any other floor is a synthetic Level
    /// holding its rooms' fields. Each target's Level-0 is its transition level.
    fn levels(&mut self, targets: &[(u64, [f64; 3])], floors: &HashMap<u64, Vec<Floor>>) {
        for &(target, target_position) in targets {
            let mut level_ids = Vec::new();
            for (index, floor) in floors[&target].iter().enumerate() {
                let index = i32::try_from(index).unwrap_or(i32::MAX);
                let node = match floor.rooms.as_slice() {
                    [room_id] => {
                        let room = self.nodes[room_id];
                        let position = room.position().unwrap_or(target_position);
                        let name = self.name(Some(target), room.id, room.name());
                        let mut node =
                            Node::level(NodeId(room.id), NodeId(target), &name, index, position);
                        node.class = String::from("room");
                        node.attributes = self.attributes(room);
                        self.room_level.insert(room.id, (room.id, true));
                        self.report.rooms.as_levels += 1;
                        node
                    }
                    rooms => {
                        let id = self.fresh_id(b'L');
                        let name = self.name(Some(target), id, Some(&format!("floor-{index}")));
                        let position = [target_position[0], target_position[1], floor.height];
                        let mut node =
                            Node::level(NodeId(id), NodeId(target), &name, index, position)
                                .with_attribute(SYNTHETIC_ATTR, AttrValue::Bool(true));
                        node.class = String::from("floor");
                        for &room_id in rooms {
                            self.keep_room(&mut node.attributes, room_id);
                            self.room_level.insert(room_id, (id, false));
                            self.report.rooms.grouped += 1;
                        }
                        self.report.synthetic.levels += 1;
                        node
                    }
                };
                level_ids.push(node.id);
                self.push_node(node);
            }
            if let Some(&level_zero) = level_ids.first()
                && let Some(&at) = self.written.get(&target)
            {
                let target_node = &mut self.out_nodes[at];
                target_node.fields = LayerFields::Target {
                    inspection: InspectionStatus::Pending,
                    transition_level: Some(level_zero),
                };
            }
        }
    }

    /// A room of a floor of several, kept as fields of that floor's Level under its symbol.
    fn keep_room(&mut self, attributes: &mut BTreeMap<String, AttrValue>, room_id: u64) {
        let room = self.nodes[&room_id];
        let root = format!("{}{}.", super::ROOMS_PREFIX, symbol(room_id));
        attrs::flatten(
            &room.attributes,
            &root,
            &[],
            &mut Sink {
                attributes,
                dropped: &mut self.report.dropped_fields,
            },
        );
    }

    /// The Poses: each place under the Level of its room's floor; a place without a room goes
    /// to the floor nearest its height of its building (or of the nearest target).
    fn places(&mut self, targets: &[(u64, [f64; 3])], floors: &HashMap<u64, Vec<Floor>>) {
        let places: Vec<&DsgNode> = self.of_kind(DsgKind::Place).collect();
        let level_of_floor: HashMap<(u64, usize), u64> = self
            .out_nodes
            .iter()
            .filter_map(|node| match (&node.fields, node.parent) {
                (&LayerFields::Level { index }, Some(target)) => {
                    Some(((target.0, usize::try_from(index).ok()?), node.id.0))
                }
                _ => None,
            })
            .collect();
        for place in places {
            let position = place.position().unwrap_or_default();
            let room = self.parent_of(place.id, DsgKind::Room);
            let (level, grouped_room) = match room.and_then(|room| self.room_level.get(&room)) {
                Some(&(level, is_room)) => (level, (!is_room).then_some(room).flatten()),
                None => {
                    self.report.places_without_room += 1;
                    let target = self
                        .parent_of(place.id, DsgKind::Building)
                        .unwrap_or_else(|| Self::nearest_target(targets, Some(position)));
                    let floor = floors::nearest(&floors[&target], position[2]);
                    let level = level_of_floor[&(target, floor)];
                    if !self.synthetic(level) {
                        // The room the place was put in, as a link of the file would say.
                        self.push_edge(place.id, level, parent_child(), Fields::Defaults);
                    }
                    (level, None)
                }
            };
            let name = self.name(Some(level), place.id, place.name());
            let mut node = Node::pose(
                NodeId(place.id),
                NodeId(level),
                &name,
                position,
                yaw(&place.attributes).unwrap_or(0.0),
            );
            node.class = String::from("place");
            node.attributes = self.attributes(place);
            if let Some(room) = grouped_room {
                node.attributes
                    .insert(ROOM_ATTR.to_owned(), AttrValue::Text(symbol(room)));
            }
            self.push_node(node);
        }
    }

    /// The Features: each object under its place (a place-object link), else under the place
    /// nearest it, observed from that place.
    fn objects(&mut self) {
        let objects: Vec<&DsgNode> = self.of_kind(DsgKind::Object).collect();
        let places: Vec<(u64, [f64; 3])> = self
            .of_kind(DsgKind::Place)
            .filter_map(|place| Some((place.id, place.position()?)))
            .collect();
        for object in objects {
            let position = object.position().unwrap_or_default();
            let place = match self.parent_of(object.id, DsgKind::Place) {
                Some(place) => place,
                None => {
                    let nearest = places
                        .iter()
                        .min_by(|a, b| distance(a.1, position).total_cmp(&distance(b.1, position)));
                    let Some(&(place, _)) = nearest else {
                        self.report.skipped.objects_without_places += 1;
                        continue;
                    };
                    self.report.objects_without_place += 1;
                    place
                }
            };
            let name = self.name(Some(place), object.id, object.name());
            let class = self.object_class(object);
            let mut node = Node::feature(NodeId(object.id), NodeId(place), &name, &class, position);
            node.attributes = self.attributes(object);
            let observation = Relation::Observational {
                confidence: confidence(&object.attributes).unwrap_or(1.0),
                distance: distance(self.position_of(place), position),
            };
            self.push_edge(
                place,
                object.id,
                observation,
                Fields::File(place, object.id),
            );
            self.push_node(node);
        }
    }

    /// An object's class: its label's name from the graph's `labelspace` metadata, else
    /// `label-<n>`, else `object`.
    fn object_class(&self, object: &DsgNode) -> String {
        let Some(label) = object
            .attributes
            .get("semantic_label")
            .and_then(Value::as_u64)
        else {
            return String::from("object");
        };
        let named = self
            .graph
            .metadata
            .get("labelspace")
            .and_then(|space| match space {
                Value::Object(names) => names.get(&label.to_string()),
                Value::Array(names) => usize::try_from(label).ok().and_then(|i| names.get(i)),
                Value::Null | Value::Bool(_) | Value::Number(_) | Value::String(_) => None,
            })
            .and_then(Value::as_str)
            .filter(|name| !name.is_empty());
        named.map_or_else(|| format!("label-{label}"), str::to_owned)
    }

    fn position_of(&self, id: u64) -> [f64; 3] {
        self.nodes[&id].position().unwrap_or_default()
    }

    fn push_node(&mut self, node: Node) {
        self.written.insert(node.id.0, self.out_nodes.len());
        self.out_nodes.push(node);
    }

    /// A written node.
    fn written_node(&self, id: u64) -> Option<&Node> {
        self.written.get(&id).map(|&at| &self.out_nodes[at])
    }

    /// A written node's parent.
    fn parent_written(&self, id: u64) -> Option<u64> {
        self.written_node(id)?.parent.map(|parent| parent.0)
    }
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn planar(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The heading about +z of a place's `orientation` quaternion.
fn yaw(fields: &Map<String, Value>) -> Option<f64> {
    let q = fields.get("orientation")?.as_object()?;
    let part = |key: &str| q.get(key).and_then(Value::as_f64);
    let (w, x, y, z) = (part("w")?, part("x")?, part("y")?, part("z")?);
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    yaw.is_finite().then_some(yaw)
}

/// A detection confidence in `metadata.confidence`, when it is in [0, 1].
fn confidence(fields: &Map<String, Value>) -> Option<f64> {
    fields
        .get("metadata")?
        .get("confidence")?
        .as_f64()
        .filter(|value| (0.0..=1.0).contains(value))
}
