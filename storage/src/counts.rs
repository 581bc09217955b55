//! The node and edge counters every batch keeps in `meta`.

use spade_model::{Layer, RelationKind};

use crate::keys;

/// Node counts per layer and edge counts per relation, kept in `meta` by every batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// Nodes, indexed as [`Layer::ALL`].
    pub nodes: [u64; 4],
    /// Edges, indexed as [`RelationKind::ALL`].
    pub edges: [u64; 3],
}

impl Counts {
    fn layer_slot(layer: Layer) -> usize {
        match layer {
            Layer::Target => 0,
            Layer::Level => 1,
            Layer::Pose => 2,
            Layer::Feature => 3,
        }
    }

    fn relation_slot(relation: RelationKind) -> usize {
        match relation {
            RelationKind::Symbolic => 0,
            RelationKind::Traversable => 1,
            RelationKind::Observational => 2,
        }
    }

    /// Nodes in `layer`.
    pub fn nodes_in(&self, layer: Layer) -> u64 {
        self.nodes[Counts::layer_slot(layer)]
    }

    /// Edges of `relation`.
    pub fn edges_of(&self, relation: RelationKind) -> u64 {
        self.edges[Counts::relation_slot(relation)]
    }

    pub(crate) fn add_node(&mut self, layer: Layer) {
        self.nodes[Counts::layer_slot(layer)] += 1;
    }

    pub(crate) fn remove_node(&mut self, layer: Layer) {
        let slot = &mut self.nodes[Counts::layer_slot(layer)];
        *slot = slot.saturating_sub(1);
    }

    pub(crate) fn add_edge(&mut self, relation: RelationKind) {
        self.edges[Counts::relation_slot(relation)] += 1;
    }

    pub(crate) fn remove_edge(&mut self, relation: RelationKind) {
        let slot = &mut self.edges[Counts::relation_slot(relation)];
        *slot = slot.saturating_sub(1);
    }

    pub(crate) fn to_bytes(self) -> Vec<u8> {
        self.nodes
            .iter()
            .chain(&self.edges)
            .flat_map(|count| count.to_be_bytes())
            .collect()
    }

    pub(crate) fn from_bytes(bytes: &[u8]) -> Option<Counts> {
        if bytes.len() != 56 {
            return None;
        }
        let mut values = bytes.chunks_exact(8).filter_map(keys::read_u64);
        let mut counts = Counts::default();
        for slot in counts.nodes.iter_mut().chain(counts.edges.iter_mut()) {
            *slot = values.next()?;
        }
        Some(counts)
    }
}
