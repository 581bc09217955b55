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
mod landmarks;
pub(crate) mod search;

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::Arc;

use rkyv::{Archive, Deserialize, Serialize};
use spade_model::read::{SceneChanges, SceneRead};
use spade_model::{NodeId, Scope, TaskMode};

pub use cell::{Cell, CrossArc};
pub use landmarks::{LANDMARKS, Landmarks};

use crate::search::Search;
use crate::{Result, scene_error};
use cell::CellMembers;
use search::{OverlaySearch, Weights};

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
    fn build(cells: &[Arc<Cell>]) -> NodeGraph {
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
        for cell in cells {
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

/// The exact planner's overlay of one scene revision (see the module docs).
#[derive(Clone, Debug)]
pub struct Overlay {
    revision: u64,
    /// One per target, by target id.
    cells: Vec<Arc<Cell>>,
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

/// Which cells and crossings one update reads again.
#[derive(Default)]
struct Dirty {
    /// Cells whose levels or poses (so also graph) must be listed again.
    members: BTreeSet<u64>,
    /// Cells whose pose graph must be read again.
    cells: BTreeSet<u64>,
    /// Target pairs whose crossing scope must be read again.
    pairs: BTreeSet<(u64, u64)>,
    /// Level crossing scopes seen, by their target.
    level_scopes: BTreeMap<u64, BTreeSet<(u64, u64)>>,
    /// Crossing scopes whose sides were not known levels or targets before the member update.
    unresolved: Vec<(u64, u64)>,
    /// Whether the targets must be listed again.
    targets: bool,
}

impl Overlay {
    /// The scene revision the overlay reflects.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Its cells, by target id.
    pub fn cells(&self) -> &[Arc<Cell>] {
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
            .binary_search_by_key(&target.0, |cell| cell.target)
            .ok()
            .and_then(|index| u32::try_from(index).ok())
    }

    /// A cell by index.
    pub(crate) fn cell(&self, index: u32) -> Option<&Cell> {
        self.cells.get(index as usize).map(Arc::as_ref)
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
        let overlay = Overlay::assemble(revision, cells, None);
        Ok((overlay, customised))
    }

    /// The overlay of `cells`, numbered and with its landmarks (those of `keep` when given).
    fn assemble(revision: u64, cells: Vec<Arc<Cell>>, keep: Option<Arc<Landmarks>>) -> Overlay {
        Overlay::assemble_from(revision, cells, Kept::default().with_landmarks(keep))
    }

    /// The overlay of `cells` with what `kept` carries over from the previous one (what a
    /// change did not touch), the rest computed.
    fn assemble_from(revision: u64, cells: Vec<Arc<Cell>>, kept: Kept) -> Overlay {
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

    /// The overlay brought up to the scene's current revision: unchanged if it is current, else
    /// customised again where [`SceneRead::changes_since`] says the scene changed, or built
    /// again when the scene cannot say (or is at an earlier revision than the overlay).
    ///
    /// # Errors
    /// [`crate::PlanError::Scene`] if the scene cannot be read.
    pub fn updated<S: SceneRead>(&self, scene: &S) -> Result<(Overlay, Customised)> {
        let revision = scene.revision().map_err(scene_error)?;
        if revision == self.revision {
            return Ok((self.clone(), Customised::default()));
        }
        if revision < self.revision {
            // Of a later history than the scene's (a store restored from a backup): its
            // changes cannot be undone, only rebuilt.
            return Overlay::build(scene);
        }
        match scene.changes_since(self.revision).map_err(scene_error)? {
            Some(changes) => self.apply(scene, &changes),
            None => Overlay::build(scene),
        }
    }

    /// The overlay with `changes` applied (read from `scene`), stamped `changes.revision`.
    ///
    /// # Errors
    /// [`crate::PlanError::Scene`] if the scene cannot be read.
    pub fn apply<S: SceneRead>(
        &self,
        scene: &S,
        changes: &SceneChanges,
    ) -> Result<(Overlay, Customised)> {
        let mut dirty = self.dirty(changes);
        let mut members: BTreeMap<u64, CellMembers> = BTreeMap::new();
        let mut targets: Vec<u64> = self.cells.iter().map(|cell| cell.target).collect();
        if dirty.targets {
            targets = scene
                .children(Scope::Global)
                .map_err(scene_error)?
                .into_iter()
                .map(|target| target.0)
                .collect();
            for target in &targets {
                if self.cell_index(NodeId(*target)).is_none() {
                    dirty.members.insert(*target);
                }
            }
        }
        for target in &dirty.members {
            members.insert(*target, CellMembers::read(scene, NodeId(*target))?);
        }
        self.resolve_unresolved(&mut dirty, &members, &targets);
        // Pairs re-read: their arcs replace those of both cells towards each other.
        let pairs: Vec<(u64, u64)> = dirty.pairs.iter().copied().collect();
        let known_members = |target: u64| -> Option<CellMembers> {
            members.get(&target).cloned().or_else(|| {
                self.cell_index(NodeId(target))
                    .and_then(|index| self.cell(index))
                    .map(|cell| CellMembers {
                        levels: cell.levels.iter().map(|level| NodeId(*level)).collect(),
                        poses: cell.graph.node_ids.clone(),
                    })
            })
        };
        let mut pair_members: BTreeMap<u64, CellMembers> = BTreeMap::new();
        for (a, b) in &pairs {
            for side in [a, b] {
                if let Some(listed) = known_members(*side) {
                    pair_members.insert(*side, listed);
                }
            }
        }
        let fresh = read_crossings(scene, &pairs, &pair_members)?;
        for (a, b) in &pairs {
            dirty.cells.insert(*a);
            dirty.cells.insert(*b);
        }
        dirty.cells.extend(dirty.members.iter().copied());

        let mut search = Search::default();
        let mut cells: Vec<Arc<Cell>> = Vec::with_capacity(targets.len());
        let mut customised = Customised::default();
        let same_targets = targets.len() == self.cells.len()
            && targets
                .iter()
                .zip(&self.cells)
                .all(|(target, cell)| *target == cell.target);
        let mut structure_changed = !same_targets;
        let mut levels_changed = !same_targets;
        for target in &targets {
            let previous = self
                .cell_index(NodeId(*target))
                .and_then(|index| self.cells.get(index as usize));
            if !dirty.cells.contains(target)
                && let Some(previous) = previous
            {
                cells.push(previous.clone());
                continue;
            }
            let Some(listed) = known_members(*target) else {
                continue;
            };
            let crossings = merged_crossings(previous.map(Arc::as_ref), &pairs, &fresh, *target);
            let level_scopes = merged_level_scopes(
                previous.map(Arc::as_ref),
                dirty.level_scopes.get(target),
                &listed,
            );
            let cell = Cell::build(
                scene,
                NodeId(*target),
                &listed,
                &level_scopes,
                crossings,
                previous.map(Arc::as_ref),
                &mut search,
            )?;
            customised.cells += 1;
            structure_changed |= previous.is_none_or(|previous| {
                previous.boundary != cell.boundary
                    || previous.base_clique != cell.base_clique
                    || base_crossings_differ(previous, &cell)
            });
            customised.renumbered |= previous.is_none_or(|previous| {
                previous.boundary != cell.boundary || crossing_ends_differ(previous, &cell)
            });
            levels_changed |= previous.is_none_or(|previous| previous.levels != cell.levels);
            cells.push(Arc::new(cell));
        }
        customised.renumbered |= !same_targets;
        customised.landmarks = structure_changed;
        let kept = Kept {
            landmarks: (!structure_changed).then(|| self.landmarks.clone()),
            nodes: (!customised.renumbered).then(|| self.nodes.clone()),
            level_cell: (!levels_changed).then(|| self.level_cell.clone()),
        };
        let overlay = Overlay::assemble_from(changes.revision, cells, kept);
        Ok((overlay, customised))
    }

    /// The cells, pairs and targets `changes` touch, as far as this overlay knows its levels.
    fn dirty(&self, changes: &SceneChanges) -> Dirty {
        let mut dirty = Dirty::default();
        for scope in &changes.member_scopes {
            match *scope {
                Scope::Global => dirty.targets = true,
                Scope::Within(node) => {
                    if self.cell_index(node).is_some() {
                        dirty.members.insert(node.0);
                    } else if let Some(cell) =
                        self.level_cell.get(&node.0).and_then(|c| self.cell(*c))
                    {
                        dirty.members.insert(cell.target);
                    }
                    // Otherwise a pose's features, or a node no longer here: its parent's
                    // scope is listed too.
                }
                Scope::Between(..) => {}
            }
        }
        for scope in &changes.edge_scopes {
            match *scope {
                Scope::Within(node) => {
                    if let Some(cell) = self.level_cell.get(&node.0).and_then(|c| self.cell(*c)) {
                        dirty.cells.insert(cell.target);
                    }
                }
                Scope::Between(a, b) => dirty.unresolved.push((a.0, b.0)),
                Scope::Global => {}
            }
        }
        dirty
    }

    /// Sorts the crossing scopes of `dirty.unresolved` into target pairs and level crossings,
    /// with the members read since (new levels, new targets).
    fn resolve_unresolved(
        &self,
        dirty: &mut Dirty,
        members: &BTreeMap<u64, CellMembers>,
        targets: &[u64],
    ) {
        let is_target = |node: u64| targets.binary_search(&node).is_ok();
        let level_target = |level: u64| -> Option<u64> {
            for (target, listed) in members {
                if listed.levels.iter().any(|known| known.0 == level) {
                    return Some(*target);
                }
            }
            self.level_cell
                .get(&level)
                .and_then(|cell| self.cell(*cell))
                .map(|cell| cell.target)
        };
        for (a, b) in std::mem::take(&mut dirty.unresolved) {
            if is_target(a) && is_target(b) {
                dirty.pairs.insert((a, b));
            } else if let (Some(ta), Some(tb)) = (level_target(a), level_target(b))
                && ta == tb
            {
                dirty.cells.insert(ta);
                dirty.level_scopes.entry(ta).or_default().insert((a, b));
            }
        }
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
        let cells: Vec<Arc<Cell>> = cells.into_iter().map(Arc::new).collect();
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

/// A cell's crossings after an update: its previous ones towards the targets whose pairs were
/// not read again, and the fresh ones of the pairs read.
fn merged_crossings(
    previous: Option<&Cell>,
    pairs: &[(u64, u64)],
    fresh: &BTreeMap<u64, Vec<CrossArc>>,
    target: u64,
) -> Vec<CrossArc> {
    let reread = |other: u64| {
        pairs
            .iter()
            .any(|&(a, b)| (a == target && b == other) || (b == target && a == other))
    };
    let mut crossings: Vec<CrossArc> = previous
        .map(|cell| {
            cell.crossings
                .iter()
                .filter(|arc| !reread(arc.to_target))
                .copied()
                .collect()
        })
        .unwrap_or_default();
    if let Some(arcs) = fresh.get(&target) {
        crossings.extend(arcs.iter().copied());
    }
    crossings
}

/// A cell's level crossing scopes after an update: the previous ones and those the changes
/// name, of levels the cell still has.
fn merged_level_scopes(
    previous: Option<&Cell>,
    named: Option<&BTreeSet<(u64, u64)>>,
    members: &CellMembers,
) -> Vec<(u64, u64)> {
    let has = |level: u64| members.levels.iter().any(|known| known.0 == level);
    let mut scopes: BTreeSet<(u64, u64)> = previous
        .map(|cell| cell.level_scopes.iter().copied().collect())
        .unwrap_or_default();
    if let Some(named) = named {
        scopes.extend(named.iter().copied());
    }
    scopes
        .into_iter()
        .filter(|(a, b)| has(*a) && has(*b))
        .collect()
}

/// What an update carries over from the overlay it updates.
#[derive(Default)]
struct Kept {
    landmarks: Option<Arc<Landmarks>>,
    nodes: Option<Arc<NodeGraph>>,
    level_cell: Option<Arc<HashMap<u64, u32>>>,
}

impl Kept {
    fn with_landmarks(mut self, landmarks: Option<Arc<Landmarks>>) -> Kept {
        self.landmarks = landmarks;
        self
    }
}

/// Whether two versions of a cell differ in their crossings' edges or ends (what numbers the
/// node graph's arcs), costs and statuses aside.
fn crossing_ends_differ(a: &Cell, b: &Cell) -> bool {
    a.crossings.len() != b.crossings.len()
        || a.crossings.iter().zip(&b.crossings).any(|(x, y)| {
            (x.edge, x.from, x.to_target, x.to) != (y.edge, y.from, y.to_target, y.to)
        })
}

/// Whether two versions of a cell differ in their crossings' ends or costs (statuses aside).
fn base_crossings_differ(a: &Cell, b: &Cell) -> bool {
    a.crossings.len() != b.crossings.len()
        || a.crossings.iter().zip(&b.crossings).any(|(x, y)| {
            x.edge != y.edge || x.from != y.from || x.to != y.to || x.weight != y.weight
        })
}
