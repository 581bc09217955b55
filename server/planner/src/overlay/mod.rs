//! The overlay the exact planner searches: the 3DLSG's own hierarchy used as a partition, as
//! Customizable Route Planning (Delling et al.) and OSRM's multi-level Dijkstra do on road
//! networks.
//!
//! * **Cells** ([`Cell`]): one per target, holding its pose graph (every level, and the level
//!   crossings). Its **boundary** poses are those with a traversable edge into another target.
//! * **Customisation**: per cell, the shortest distances inside the cell between its boundary
//!   poses (its clique; unreachable pairs infinite, so a Level-0 in several pieces is exact).
//! * **The overlay graph** ([`NodeGraph`]): every boundary pose of every cell, joined by the
//!   cliques and by the crossing edges between cells. Any route between two targets is a route
//!   inside the start cell to a boundary pose, then overlay arcs, then a route inside the goal
//!   cell: searching the overlay is exact.
//! * **Landmarks** ([`Landmarks`]): distances from a few overlay nodes, statuses ignored, for
//!   goal-directed search that stays exact for any cost.
//!
//! An overlay is stamped with the scene revision it reflects. [`Overlay::updated`] brings it up
//! to date from the scene's [`SceneChanges`]: only the cells a change touched are customised
//! again; the node graph is renumbered only when a boundary changed, and the landmarks are
//! recomputed only when a route could have become shorter. Cells are shared between an overlay
//! and its updated copy, so an update costs what it customises.

mod cell;
mod cells;
mod landmarks;
mod nodes;
pub(crate) mod search;
mod update;

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use rkyv::{Archive, Deserialize, Serialize};
use spade_model::read::SceneRead;
use spade_model::{NodeId, Scope, TaskMode};

pub use cell::{Cell, CrossArc};
pub use cells::Cells;
pub use landmarks::{LANDMARKS, Landmarks};
pub use nodes::{NO_NODE, NodeGraph};

use crate::search::Search;
use crate::{Result, scene_error};
use cell::CellMembers;
use search::{OverlaySearch, Weights};
use update::Kept;

/// The exact planner's overlay of one scene revision (see the module docs).
#[derive(Clone, Debug)]
pub struct Overlay {
    revision: u64,
    /// One per target, by target id.
    cells: Cells,
    /// The cell of each level.
    level_cell: Arc<HashMap<u64, u32>>,
    pub(crate) nodes: Arc<NodeGraph>,
    landmarks: Arc<Landmarks>,
}

/// What an overlay is made of, as plain data: what a store keeps in its cache
/// ([`Overlay::to_parts`], [`Overlay::from_parts`]).
#[derive(Archive, Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
pub struct OverlayParts {
    /// The scene revision it reflects.
    pub revision: u64,
    /// Its cells, by target id.
    pub cells: Vec<Cell>,
    /// Its node graph.
    pub nodes: NodeGraph,
    /// Its landmarks.
    pub landmarks: Landmarks,
}

/// The layout version of [`OverlayParts`]: part of the name a stored copy is kept under.
pub const OVERLAY_PARTS_VERSION: u32 = 1;

/// How much of an overlay a build or update customised.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Customised {
    /// Cells customised (all of them for a build).
    pub cells: usize,
    /// Whether the node graph was renumbered.
    pub renumbered: bool,
    /// Whether the landmarks were recomputed.
    pub landmarks: bool,
}

impl Overlay {
    /// The scene revision the overlay reflects.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Its cells, by target id.
    pub fn cells(&self) -> &Cells {
        &self.cells
    }

    /// Its node graph.
    pub fn nodes(&self) -> &NodeGraph {
        &self.nodes
    }

    /// Its landmarks.
    pub fn landmarks(&self) -> &Landmarks {
        &self.landmarks
    }

    /// The cell index of a target.
    pub(crate) fn cell_index(&self, target: NodeId) -> Option<u32> {
        self.cells
            .position(target.0)
            .and_then(|index| u32::try_from(index).ok())
    }

    /// A cell by index.
    pub(crate) fn cell(&self, index: u32) -> Option<&Cell> {
        self.cells.get(index as usize).map(Arc::as_ref)
    }

    /// A cell by index, shared.
    pub(crate) fn cell_arc(&self, index: u32) -> Option<&Arc<Cell>> {
        self.cells.get(index as usize)
    }

    /// The crossing arc `arc` of the node graph, out of a node of `cell`.
    pub(crate) fn crossing(&self, cell: u32, arc: usize) -> Option<&CrossArc> {
        let first = self.nodes.first_arc_of(cell);
        self.cells
            .get(cell as usize)?
            .crossings
            .get(arc.checked_sub(first)?)
    }

    /// One row of a cell's clique (current or base), by boundary slot.
    pub(crate) fn clique_row(&self, cell: u32, slot: usize, weights: Weights) -> Option<&[f64]> {
        let cell = self.cells.get(cell as usize)?;
        let k = cell.boundary.len();
        let table = match weights {
            Weights::Current => &cell.clique,
            Weights::Base => &cell.base_clique,
        };
        table.get(slot * k..(slot + 1) * k)
    }

    /// Builds and customises the overlay of `scene` from scratch.
    ///
    /// # Errors
    /// [`crate::PlanError::Scene`] if the scene cannot be read.
    pub fn build<S: SceneRead>(scene: &S) -> Result<(Overlay, Customised)> {
        let revision = scene.revision().map_err(scene_error)?;
        let targets = scene.children(Scope::Global).map_err(scene_error)?;
        let mut members: BTreeMap<u64, CellMembers> = BTreeMap::new();
        let mut level_target: HashMap<u64, u64> = HashMap::new();
        for target in &targets {
            let listed = CellMembers::read(scene, *target)?;
            for level in &listed.levels {
                level_target.insert(level.0, target.0);
            }
            members.insert(target.0, listed);
        }
        let mut level_scopes: BTreeMap<u64, Vec<(u64, u64)>> = BTreeMap::new();
        let mut pairs: Vec<(u64, u64)> = Vec::new();
        for scope in scene
            .crossing_scopes(TaskMode::PathFinding)
            .map_err(scene_error)?
        {
            let Scope::Between(a, b) = scope else {
                continue;
            };
            if members.contains_key(&a.0) && members.contains_key(&b.0) {
                pairs.push((a.0, b.0));
            } else if let (Some(ta), Some(tb)) = (level_target.get(&a.0), level_target.get(&b.0))
                && ta == tb
            {
                level_scopes.entry(*ta).or_default().push((a.0, b.0));
            }
        }
        let crossings = read_crossings(scene, &pairs, &members)?;
        let mut search = Search::default();
        let mut cells = Vec::with_capacity(members.len());
        for (target, listed) in &members {
            let cell = Cell::build(
                scene,
                NodeId(*target),
                listed,
                level_scopes.get(target).map(Vec::as_slice).unwrap_or(&[]),
                crossings.get(target).cloned().unwrap_or_default(),
                None,
                &mut search,
            )?;
            cells.push(Arc::new(cell));
        }
        let customised = Customised {
            cells: cells.len(),
            renumbered: true,
            landmarks: true,
        };
        let overlay = Overlay::assemble(revision, Cells::from_vec(cells), None);
        Ok((overlay, customised))
    }

    /// The overlay of `cells`, numbered and with its landmarks (those of `keep` when given).
    fn assemble(revision: u64, cells: Cells, keep: Option<Arc<Landmarks>>) -> Overlay {
        Overlay::assemble_from(revision, cells, Kept::default().with_landmarks(keep))
    }

    /// The overlay of `cells` with what `kept` carries over from the previous one (what a
    /// change did not touch), the rest computed.
    fn assemble_from(revision: u64, cells: Cells, kept: Kept) -> Overlay {
        let level_cell = kept.level_cell.unwrap_or_else(|| {
            Arc::new(
                cells
                    .iter()
                    .enumerate()
                    .flat_map(|(index, cell)| {
                        let index = u32::try_from(index).unwrap_or(u32::MAX);
                        cell.levels.iter().map(move |level| (*level, index))
                    })
                    .collect(),
            )
        });
        let nodes = kept
            .nodes
            .unwrap_or_else(|| Arc::new(NodeGraph::build(&cells)));
        let mut overlay = Overlay {
            revision,
            cells,
            level_cell,
            nodes,
            landmarks: Arc::new(Landmarks::default()),
        };
        overlay.landmarks = match kept.landmarks {
            Some(landmarks) => landmarks,
            None => Arc::new(Landmarks::compute(&overlay, &mut OverlaySearch::default())),
        };
        overlay
    }

    /// Plain data for a store to keep ([`Overlay::from_parts`] reads it back).
    pub fn to_parts(&self) -> OverlayParts {
        OverlayParts {
            revision: self.revision,
            cells: self.cells.iter().map(|cell| Cell::clone(cell)).collect(),
            nodes: NodeGraph::clone(&self.nodes),
            landmarks: Landmarks::clone(&self.landmarks),
        }
    }

    /// The overlay of stored parts, or `None` when they do not hold together (cells out of
    /// order, a node graph or landmarks of another numbering): then build it again.
    pub fn from_parts(parts: OverlayParts) -> Option<Overlay> {
        let OverlayParts {
            revision,
            cells,
            nodes,
            landmarks,
        } = parts;
        let ordered = cells.windows(2).all(|pair| pair[0].target < pair[1].target);
        let cells = Cells::from_vec(cells.into_iter().map(Arc::new).collect());
        let numbered = NodeGraph::build(&cells);
        let fits = landmarks.fits(numbered.node_count());
        if !ordered || numbered != nodes || !fits {
            return None;
        }
        let mut overlay = Overlay::assemble(revision, cells, Some(Arc::new(landmarks)));
        overlay.nodes = Arc::new(nodes);
        Some(overlay)
    }
}

/// Reads the crossing scopes of `pairs` and sorts their traversable pose-to-pose arcs into
/// each side's cell (by target id), given each side's poses.
fn read_crossings<S: SceneRead>(
    scene: &S,
    pairs: &[(u64, u64)],
    members: &BTreeMap<u64, CellMembers>,
) -> Result<BTreeMap<u64, Vec<CrossArc>>> {
    let mut crossings: BTreeMap<u64, Vec<CrossArc>> = BTreeMap::new();
    let is_pose = |target: u64, pose: u64| {
        members
            .get(&target)
            .is_some_and(|listed| listed.poses.binary_search(&pose).is_ok())
    };
    for &(a, b) in pairs {
        crossings.entry(a).or_default();
        crossings.entry(b).or_default();
        let graph = scene
            .local_graph(Scope::between(NodeId(a), NodeId(b)), TaskMode::PathFinding)
            .map_err(scene_error)?;
        for (tail_slot, &tail) in graph.node_ids.iter().enumerate() {
            let (from_target, to_target) = if is_pose(a, tail) {
                (a, b)
            } else if is_pose(b, tail) {
                (b, a)
            } else {
                continue;
            };
            for arc in graph.arcs(tail_slot) {
                let head = graph
                    .targets
                    .get(arc)
                    .and_then(|slot| graph.node_ids.get(*slot as usize));
                let (Some(&head), Some(&weight), Some(&status), Some(&edge)) = (
                    head,
                    graph.weights.get(arc),
                    graph.status.get(arc),
                    graph.edge_ids.get(arc),
                ) else {
                    continue;
                };
                if !is_pose(to_target, head) || status == spade_model::STATUS_NONE {
                    continue;
                }
                crossings.entry(from_target).or_default().push(CrossArc {
                    edge,
                    from: tail,
                    to_target,
                    to: head,
                    weight,
                    status,
                });
            }
        }
    }
    Ok(crossings)
}
