//! The search's table of lattice nodes: what it knows of each node met (its clearance, tested
//! once, and its A* state), and the open list's buffer.
//!
//! A lattice of at most [`FLAT_MAX_NODES`] nodes is a flat array indexed by node, kept per
//! thread and reused by the next search: a stamp per entry says whether this search wrote it,
//! so no search clears or allocates it again, and a lookup is an index rather than a hash
//! (the `detour/*` cases of `benches/detour.rs`). A larger lattice (a search of the whole 3D
//! window) keeps its nodes in a hash map, as sparse as the search.

use std::cell::Cell;

use crate::key::KeyMap;

/// The largest lattice whose table is flat: 4 MiB per thread, a one-layer search of a window
/// 512 voxels across.
const FLAT_MAX_NODES: u64 = 1 << 18;
/// The largest open list a thread keeps for its next search (1.5 MiB); a larger one, of a
/// search with a large budget, is freed.
const OPEN_KEPT: usize = 1 << 16;

/// What a search knows of a lattice node's clearance.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub(super) enum Clearance {
    /// The robot standing on it touches an occupied voxel.
    Blocked,
    /// The robot standing on it keeps clear; its steps are tested one by one.
    Free,
    /// No occupied voxel within the setup's reach: free, and so is every step out of it.
    Clear,
}

/// The step (an index into the setup's steps) by which no node is reached: the start's.
pub(super) const NO_STEP: u8 = u8::MAX;

/// What the search knows of one lattice node.
#[derive(Copy, Clone, Debug)]
pub(super) struct NodeState {
    /// The cost of the best path found to it so far; infinite while none is.
    pub(super) g: f64,
    /// Which search wrote this entry (flat table only).
    stamp: u32,
    /// The step that reached it on that path, or [`NO_STEP`].
    pub(super) parent_step: u8,
    pub(super) clearance: Clearance,
    pub(super) closed: bool,
    /// Whether it is one of the goal nodes (free, with a free link to the end).
    pub(super) goal: bool,
}

impl NodeState {
    const UNSEEN: NodeState = NodeState {
        g: f64::INFINITY,
        stamp: 0,
        parent_step: NO_STEP,
        clearance: Clearance::Blocked,
        closed: false,
        goal: false,
    };

    fn new(clearance: Clearance, stamp: u32) -> NodeState {
        NodeState {
            clearance,
            stamp,
            ..NodeState::UNSEEN
        }
    }
}

/// An open node of the search: its costs and its packed key.
#[derive(Copy, Clone, Debug)]
pub(super) struct Open {
    pub(super) f: f64,
    pub(super) g: f64,
    pub(super) key: u64,
}

/// The buffers a thread's searches reuse.
#[derive(Default)]
struct Reused {
    slots: Vec<NodeState>,
    generation: u32,
    open: Vec<Open>,
}

thread_local! {
    static REUSED: Cell<Reused> = Cell::new(Reused::default());
}

/// The nodes of one search's lattice, indexed `0..count`.
pub(super) struct Cells {
    /// Flat entries, valid where their stamp is `generation`; empty for a large lattice.
    slots: Vec<NodeState>,
    /// How many of `slots` belong to this lattice.
    flat_len: u64,
    generation: u32,
    /// The nodes beyond the flat entries.
    sparse: KeyMap<u64, NodeState>,
    /// The open list's buffer, kept with the table so that it is reused too.
    pub(super) open: Vec<Open>,
}

impl Cells {
    /// A table for `count` nodes, none of them met yet.
    pub(super) fn for_nodes(count: u64) -> Cells {
        let mut reused = REUSED.try_with(Cell::take).unwrap_or_default();
        reused.open.clear();
        let flat_len = if count <= FLAT_MAX_NODES { count } else { 0 };
        let wanted = usize::try_from(flat_len).unwrap_or(0);
        if reused.slots.len() < wanted {
            reused.slots.resize(wanted, NodeState::UNSEEN);
        }
        reused.generation = reused.generation.wrapping_add(1);
        if reused.generation == 0 {
            // After 2^32 searches on this thread a stamp could repeat: start the count again.
            reused.slots.fill(NodeState::UNSEEN);
            reused.generation = 1;
        }
        Cells {
            slots: reused.slots,
            flat_len,
            generation: reused.generation,
            sparse: KeyMap::default(),
            open: reused.open,
        }
    }

    /// Room for about `nodes` nodes outside the flat table, so a search of that many never
    /// rehashes.
    pub(super) fn reserve_sparse(&mut self, nodes: usize) {
        if self.flat_len == 0 {
            self.sparse.reserve(nodes);
        }
    }

    /// Node `index`, if it was met.
    pub(super) fn get(&self, index: u64) -> Option<&NodeState> {
        if index < self.flat_len {
            let slot = self.slots.get(usize::try_from(index).ok()?)?;
            return (slot.stamp == self.generation).then_some(slot);
        }
        self.sparse.get(&index)
    }

    /// Node `index`, met now with `clearance()` if it was not before.
    pub(super) fn get_or_insert_with(
        &mut self,
        index: u64,
        clearance: impl FnOnce() -> Clearance,
    ) -> &mut NodeState {
        let generation = self.generation;
        let flat = usize::try_from(index)
            .ok()
            .filter(|_| index < self.flat_len)
            .and_then(|at| self.slots.get_mut(at));
        match flat {
            Some(slot) => {
                if slot.stamp != generation {
                    *slot = NodeState::new(clearance(), generation);
                }
                slot
            }
            None => self
                .sparse
                .entry(index)
                .or_insert_with(|| NodeState::new(clearance(), generation)),
        }
    }
}

impl Drop for Cells {
    /// Hands the buffers back to the thread for its next search.
    fn drop(&mut self) {
        let mut open = std::mem::take(&mut self.open);
        if open.capacity() > OPEN_KEPT {
            open = Vec::new();
        }
        let reused = Reused {
            slots: std::mem::take(&mut self.slots),
            generation: self.generation,
            open,
        };
        // During the thread's teardown there is no next search: the buffers are dropped.
        let _ = REUSED.try_with(|cell| cell.set(reused));
    }
}
