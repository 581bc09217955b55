//! The mapping's edges: the file's edges among mapped nodes, the links it made, and the
//! Target-Target and Level-Level edges derived from the place edges between them.

use std::collections::BTreeSet;

use spade_model::{AttrValue, Edge, EdgeId, NodeId, Relation, SymbolicKind};

use super::{ADJACENT_KEY, DERIVED_ATTR, DsgKind, Mapper, distance, rank};
use crate::spark_dsg::attrs::{self, Sink};
use crate::spark_dsg::{DsgEdge, symbol};

/// The fields an edge of the mapping gets.
pub(super) enum Fields {
    /// Those of the file's edge between these two nodes (spark-dsg's defaults where the file
    /// has none: an object placed by the nearest place).
    File(u64, u64),
    /// spark-dsg's defaults: a link the import made.
    Defaults,
    /// The mark of a Target-Target or Level-Level summary the import derived.
    Derived,
}

impl Mapper<'_> {
    /// An edge between store nodes `a` and `b` with `fields` (one per relation and pair: a
    /// second link of the file joining the same two store nodes is counted, not written).
    pub(super) fn push_edge(&mut self, a: u64, b: u64, relation: Relation, fields: Fields) {
        let id = edge_id(relation.kind().code(), a, b);
        if !self.edge_ids.insert(id) {
            // A node linked to two rooms that became one Level, say.
            self.report.skipped.links += 1;
            return;
        }
        let mut edge = Edge::new(EdgeId(id), NodeId(a), NodeId(b), relation);
        let defaults;
        let info = match fields {
            Fields::Derived => {
                edge.attributes
                    .insert(DERIVED_ATTR.to_owned(), AttrValue::Bool(true));
                self.out_edges.push(edge);
                return;
            }
            Fields::File(x, y) => match self.edge_index.get(&(x.min(y), x.max(y))) {
                Some(&index) => &self.graph.edges[index].info,
                None => {
                    defaults = crate::spark_dsg::default_edge_info();
                    &defaults
                }
            },
            Fields::Defaults => {
                defaults = crate::spark_dsg::default_edge_info();
                &defaults
            }
        };
        attrs::flatten(
            info,
            "",
            &[],
            &mut Sink {
                attributes: &mut edge.attributes,
                dropped: &mut self.report.dropped_fields,
            },
        );
        self.out_edges.push(edge);
    }

    /// The file's edges among mapped nodes, then the Target-Target and Level-Level traversable
    /// edges derived from the place edges that cross between them.
    pub(super) fn edges(&mut self) {
        let mut crossings: BTreeSet<(u64, u64, bool)> = BTreeSet::new();
        let graph = self.graph;
        for edge in &graph.edges {
            self.edge(edge, &mut crossings);
        }
        for (child, parent) in std::mem::take(&mut self.other_links) {
            match (self.stored(child), self.stored(parent)) {
                (Some(a), Some(b)) if !self.synthetic(a) && !self.synthetic(b) => {
                    self.push_edge(a, b, parent_child(), Fields::File(child, parent));
                }
                (Some(_), Some(_)) => self.report.rooms.links_as_grouping += 1,
                _ => self.report.skipped.links += 1,
            }
        }
        for (room, others) in std::mem::take(&mut self.room_adjacency) {
            let level = self.room_level[&room].0;
            let symbols: Vec<String> = others.into_iter().map(symbol).collect();
            let key = format!(
                "{}{}.{}",
                crate::spark_dsg::ROOMS_PREFIX,
                symbol(room),
                ADJACENT_KEY
            );
            let text = symbols.join(" ");
            match self.written.get(&level) {
                Some(&at) if text.len() <= spade_storage::MAX_TEXT_BYTES => {
                    self.out_nodes[at]
                        .attributes
                        .insert(key, AttrValue::Text(text));
                }
                _ => *self.report.dropped_fields.entry(key).or_default() += 1,
            }
        }
        for (a, b, between_targets) in crossings {
            let cost = distance(self.stored_position(a), self.stored_position(b));
            self.push_edge(a, b, Relation::traversable(cost), Fields::Derived);
            if between_targets {
                self.report.derived.target_edges += 1;
            } else {
                self.report.derived.level_edges += 1;
            }
        }
    }

    pub(super) fn edge(&mut self, edge: &DsgEdge, crossings: &mut BTreeSet<(u64, u64, bool)>) {
        let (source, target) = (edge.source, edge.target);
        let (a, b) = (self.kinds[&source], self.kinds[&target]);
        if rank(a).is_none() || rank(b).is_none() {
            return;
        }
        match (a, b) {
            (DsgKind::Place, DsgKind::Place) => {
                let cost = distance(self.position_of(source), self.position_of(target));
                self.push_edge(
                    source,
                    target,
                    Relation::traversable(cost),
                    Fields::File(source, target),
                );
                let level_a = self.parent_written(source);
                let level_b = self.parent_written(target);
                let target_a = level_a.and_then(|level| self.parent_written(level));
                let target_b = level_b.and_then(|level| self.parent_written(level));
                let (Some(level_a), Some(level_b), Some(target_a), Some(target_b)) =
                    (level_a, level_b, target_a, target_b)
                else {
                    return;
                };
                if target_a != target_b {
                    crossings.insert((target_a.min(target_b), target_a.max(target_b), true));
                } else if level_a != level_b {
                    crossings.insert((level_a.min(level_b), level_a.max(level_b), false));
                }
            }
            _ if a == b => match (self.stored(source), self.stored(target)) {
                (Some(x), Some(y)) if !self.synthetic(x) && !self.synthetic(y) => {
                    self.push_edge(x, y, adjacent(), Fields::File(source, target));
                }
                (Some(_), Some(_)) if a == DsgKind::Room => {
                    let (low, high) = (source.min(target), source.max(target));
                    let grouped = if self.synthetic(self.room_level[&low].0) {
                        low
                    } else {
                        high
                    };
                    let other = if grouped == low { high } else { low };
                    self.room_adjacency
                        .entry(grouped)
                        .or_default()
                        .insert(other);
                }
                _ => self.report.skipped.links += 1,
            },
            _ => {
                let (child, parent) = if rank(a) < rank(b) {
                    (source, target)
                } else {
                    (target, source)
                };
                if self.parents.get(&child).map(|&(_, p)| p) != Some(parent) {
                    return; // an extra link, written with the others
                }
                if self.kinds[&child] == DsgKind::Object && self.kinds[&parent] == DsgKind::Place {
                    return; // its observation, written with the feature
                }
                match (self.stored(child), self.stored(parent)) {
                    (Some(x), Some(y)) if !self.synthetic(x) && !self.synthetic(y) => {
                        self.push_edge(x, y, parent_child(), Fields::File(child, parent));
                    }
                    _ => self.report.rooms.links_as_grouping += 1,
                }
            }
        }
    }

    /// The store node a file node is: itself, or for a grouped room the floor's Level.
    pub(super) fn stored(&self, id: u64) -> Option<u64> {
        match self.kinds.get(&id) {
            Some(DsgKind::Room) => self.room_level.get(&id).map(|&(level, _)| level),
            Some(DsgKind::Object) => self.written.contains_key(&id).then_some(id),
            Some(DsgKind::Place | DsgKind::Building) => Some(id),
            _ => None,
        }
    }

    /// A node the import made (not in the file).
    pub(super) fn synthetic(&self, id: u64) -> bool {
        !self.kinds.contains_key(&id)
    }

    pub(super) fn stored_position(&self, id: u64) -> [f64; 3] {
        self.written_node(id).map_or([0.0; 3], |node| node.position)
    }
}

pub(super) fn parent_child() -> Relation {
    Relation::Symbolic {
        kind: SymbolicKind::ParentChild,
    }
}

fn adjacent() -> Relation {
    Relation::Symbolic {
        kind: SymbolicKind::Adjacent,
    }
}

/// An edge's id: a hash of its relation and its ends (in either order), never 0.
pub(crate) fn edge_id(tag: u8, a: u64, b: u64) -> u64 {
    let (low, high) = (a.min(b), a.max(b));
    let mut hasher = blake3::Hasher::new();
    hasher.update(b"spade spark-dsg edge");
    hasher.update(&[tag]);
    hasher.update(&low.to_le_bytes());
    hasher.update(&high.to_le_bytes());
    let digest = hasher.finalize();
    let mut bytes = [0; 8];
    bytes.copy_from_slice(&digest.as_bytes()[..8]);
    u64::from_le_bytes(bytes).max(1)
}
