//! The overlay's cells, by target id, shared in chunks between an overlay and its updated
//! copies: an update that customises a few cells copies the chunks they are in, not a pointer
//! to every cell of the city (whose reference counts alone would touch every cell's memory).

use std::collections::BTreeMap;
use std::sync::Arc;

use super::Cell;

/// Cells per chunk: what an update copies per chunk it replaces a cell in.
const CHUNK: usize = 64;

/// The cells of an overlay, ordered by target id.
#[derive(Clone, Debug, Default)]
pub struct Cells {
    chunks: Vec<Arc<Vec<Arc<Cell>>>>,
    len: usize,
}

impl Cells {
    /// `cells`, ordered by target id.
    pub(crate) fn from_vec(cells: Vec<Arc<Cell>>) -> Cells {
        let len = cells.len();
        let chunks = cells
            .chunks(CHUNK)
            .map(|chunk| Arc::new(chunk.to_vec()))
            .collect();
        Cells { chunks, len }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The cell at `index`.
    pub fn get(&self, index: usize) -> Option<&Arc<Cell>> {
        self.chunks.get(index / CHUNK)?.get(index % CHUNK)
    }

    /// Every cell, by target id.
    pub fn iter(&self) -> impl Iterator<Item = &Arc<Cell>> {
        self.chunks.iter().flat_map(|chunk| chunk.iter())
    }

    /// The index of `target`'s cell.
    pub fn position(&self, target: u64) -> Option<usize> {
        let after = self
            .chunks
            .partition_point(|chunk| chunk.first().is_some_and(|cell| cell.target <= target));
        let chunk = after.checked_sub(1)?;
        let within = self
            .chunks
            .get(chunk)?
            .binary_search_by_key(&target, |cell| cell.target)
            .ok()?;
        Some(chunk * CHUNK + within)
    }

    /// These cells with `replaced` (by index) in place of theirs; the chunks no replacement
    /// falls in are shared. Indices beyond the cells are ignored.
    pub(crate) fn with_replaced(&self, replaced: BTreeMap<usize, Arc<Cell>>) -> Cells {
        let mut chunks = self.chunks.clone();
        for (index, cell) in replaced {
            if let Some(slot) = chunks
                .get_mut(index / CHUNK)
                .and_then(|chunk| Arc::make_mut(chunk).get_mut(index % CHUNK))
            {
                *slot = cell;
            }
        }
        Cells {
            chunks,
            len: self.len,
        }
    }
}

#[cfg(test)]
mod tests {
    use spade_model::CsrGraph;
    use spade_model::TaskMode;

    use super::*;

    fn cell(target: u64) -> Arc<Cell> {
        Arc::new(Cell {
            target,
            levels: Vec::new(),
            level_scopes: Vec::new(),
            graph: CsrGraph::from_edges(0, TaskMode::PathFinding, &[]),
            passable: Vec::new(),
            base: Vec::new(),
            crossings: Vec::new(),
            boundary: Vec::new(),
            clique: Vec::new(),
            base_clique: Vec::new(),
        })
    }

    #[test]
    fn finds_every_cell_and_replaces_without_touching_other_chunks() {
        let targets: Vec<u64> = (0..200).map(|i| 3 * i + 1).collect();
        let cells = Cells::from_vec(targets.iter().map(|t| cell(*t)).collect());
        assert_eq!(cells.len(), 200);
        for (index, target) in targets.iter().enumerate() {
            assert_eq!(cells.position(*target), Some(index));
            assert_eq!(cells.get(index).map(|cell| cell.target), Some(*target));
            assert_eq!(cells.position(target + 1), None);
        }
        assert_eq!(cells.position(0), None);
        assert_eq!(cells.get(200), None);

        let mut replaced = BTreeMap::new();
        replaced.insert(70, cell(211));
        replaced.insert(71, cell(214));
        replaced.insert(500, cell(9));
        let updated = cells.with_replaced(replaced);
        assert_eq!(updated.len(), 200);
        assert!(!Arc::ptr_eq(
            cells.get(70).expect("a cell"),
            updated.get(70).expect("a cell")
        ));
        assert!(Arc::ptr_eq(&cells.chunks[0], &updated.chunks[0]));
        assert!(!Arc::ptr_eq(&cells.chunks[1], &updated.chunks[1]));
        assert!(Arc::ptr_eq(&cells.chunks[2], &updated.chunks[2]));
        let listed: Vec<u64> = updated.iter().map(|cell| cell.target).collect();
        assert_eq!(listed, targets);
    }
}
