//! The overlay graph: every boundary pose of every cell, numbered cell by cell, and the
//! crossing arcs between them.

use rkyv::{Archive, Deserialize, Serialize};

use super::cells::Cells;

/// The overlay's nodes (the boundary poses, numbered cell by cell) and its crossing arcs.
#[derive(Archive, Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
pub struct NodeGraph {
    /// Per cell, its first node; one more entry at the end (the node count).
    pub first: Vec<u32>,
    /// Per node, its cell.
    pub cell: Vec<u32>,
    /// Per node, its arcs: `offsets[node]..offsets[node + 1]`.
    pub offsets: Vec<u32>,
    /// Per arc, its head node ([`NO_NODE`] if its far end is no boundary pose).
    pub heads: Vec<u32>,
    /// Per arc, its edge id.
    pub edges: Vec<u64>,
}

/// The head of an arc whose far end is not a boundary pose of a cell (never the case for a
/// consistent overlay; such an arc is never searched over).
pub const NO_NODE: u32 = u32::MAX;

impl NodeGraph {
    /// Number of overlay nodes.
    pub fn node_count(&self) -> usize {
        self.cell.len()
    }

    /// Number of crossing arcs (twice the crossing edges).
    pub fn arc_count(&self) -> usize {
        self.heads.len()
    }

    pub(crate) fn cell_of(&self, node: u32) -> Option<u32> {
        self.cell.get(node as usize).copied()
    }

    pub(crate) fn first_of(&self, cell: u32) -> u32 {
        self.first.get(cell as usize).copied().unwrap_or(u32::MAX)
    }

    pub(crate) fn slot_of(&self, node: u32) -> Option<u32> {
        let cell = self.cell_of(node)?;
        node.checked_sub(self.first_of(cell))
    }

    pub(crate) fn arcs(&self, node: u32) -> std::ops::Range<usize> {
        match (
            self.offsets.get(node as usize),
            self.offsets.get(node as usize + 1),
        ) {
            (Some(&start), Some(&end)) => start as usize..end as usize,
            _ => 0..0,
        }
    }

    /// The first arc of a cell's nodes: a cell's arcs are those of its nodes, contiguous, in
    /// the order of its [`Cell::crossings`].
    pub(crate) fn first_arc_of(&self, cell: u32) -> usize {
        self.offsets
            .get(self.first_of(cell) as usize)
            .map_or(usize::MAX, |arc| *arc as usize)
    }

    /// Numbers the boundary poses of `cells` and joins them by their crossing arcs, each cell's
    /// arcs in the order of its crossings (an arc whose far end is not a boundary pose of a cell
    /// gets the head [`NO_NODE`]: it cannot happen, since both ends' cells read the same
    /// crossing scope, and the arc keeps its place so that the order holds).
    pub(super) fn build(cells: &Cells) -> NodeGraph {
        let mut first = Vec::with_capacity(cells.len() + 1);
        let mut cell_of = Vec::new();
        let mut total = 0u32;
        for (index, cell) in cells.iter().enumerate() {
            first.push(total);
            let count = u32::try_from(cell.boundary.len()).unwrap_or(u32::MAX);
            total = total.saturating_add(count);
            cell_of.extend(std::iter::repeat_n(
                u32::try_from(index).unwrap_or(u32::MAX),
                cell.boundary.len(),
            ));
        }
        first.push(total);
        let targets: Vec<u64> = cells.iter().map(|cell| cell.target).collect();
        let node_of = |target: u64, pose: u64| -> Option<u32> {
            let index = targets.binary_search(&target).ok()?;
            let cell = cells.get(index)?;
            let slot = cell.slot_of(cell.index_of(pose)?)?;
            Some(first.get(index)? + u32::try_from(slot).ok()?)
        };
        // Each cell's crossings are sorted by tail slot, then edge: the node graph's arc order.
        let mut arcs: Vec<(u32, u32, u64)> = Vec::new();
        for cell in cells.iter() {
            for arc in &cell.crossings {
                let Some(tail) = node_of(cell.target, arc.from) else {
                    continue;
                };
                let head = node_of(arc.to_target, arc.to).unwrap_or(NO_NODE);
                arcs.push((tail, head, arc.edge));
            }
        }
        let mut offsets = vec![0u32; total as usize + 1];
        for arc in &arcs {
            if let Some(count) = offsets.get_mut(arc.0 as usize + 1) {
                *count += 1;
            }
        }
        for i in 1..offsets.len() {
            offsets[i] += offsets[i - 1];
        }
        NodeGraph {
            first,
            cell: cell_of,
            offsets,
            heads: arcs.iter().map(|arc| arc.1).collect(),
            edges: arcs.iter().map(|arc| arc.2).collect(),
        }
    }
}
