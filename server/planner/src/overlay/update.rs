//! Bringing an overlay up to date: the cells a scene change touched are customised again,
//! the rest shared with the overlay updated.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::Arc;

use spade_model::read::{SceneChanges, SceneRead};
use spade_model::{NodeId, Scope};

use super::cell::CellMembers;
use super::cells::Cells;
use super::{Cell, CrossArc, Customised, Landmarks, NodeGraph, Overlay, read_crossings};
use crate::search::Search;
use crate::{Result, scene_error};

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
        // Listed again only when the scene's targets may have changed: otherwise they are this
        // overlay's, and nothing here visits every cell.
        let listed_targets = if dirty.targets {
            let targets: Vec<u64> = scene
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
            Some(targets)
        } else {
            None
        };
        for target in &dirty.members {
            members.insert(*target, CellMembers::read(scene, NodeId(*target))?);
        }
        self.resolve_unresolved(&mut dirty, &members, listed_targets.as_deref());
        // Pairs re-read: their arcs replace those of both cells towards each other.
        let pairs: Vec<(u64, u64)> = dirty.pairs.iter().copied().collect();
        let mut pair_members: BTreeMap<u64, CellMembers> = BTreeMap::new();
        for (a, b) in &pairs {
            for side in [a, b] {
                if let Some(listed) = self.known_members(&members, *side) {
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

        let mut update = CellUpdate {
            scene,
            members: &members,
            pairs: &pairs,
            fresh: &fresh,
            level_scopes: &dirty.level_scopes,
            search: Search::default(),
            customised: Customised::default(),
            structure_changed: false,
            levels_changed: false,
        };
        let same_targets = listed_targets.as_ref().is_none_or(|targets| {
            targets.len() == self.cells.len()
                && targets
                    .iter()
                    .zip(self.cells.iter())
                    .all(|(target, cell)| *target == cell.target)
        });
        let cells = if same_targets {
            // The usual update (a status write, a few cells' members): the dirty cells are
            // customised again in place, every other chunk of cells shared.
            let mut replaced = BTreeMap::new();
            for target in &dirty.cells {
                let Some(index) = self.cells.position(*target) else {
                    continue;
                };
                if let Some(cell) = update.cell(self, *target)? {
                    replaced.insert(index, cell);
                }
            }
            self.cells.with_replaced(replaced)
        } else {
            let targets = listed_targets.unwrap_or_default();
            let mut cells: Vec<Arc<Cell>> = Vec::with_capacity(targets.len());
            for target in &targets {
                let previous = self
                    .cell_index(NodeId(*target))
                    .and_then(|i| self.cell_arc(i));
                match previous {
                    Some(previous) if !dirty.cells.contains(target) => cells.push(previous.clone()),
                    _ => cells.extend(update.cell(self, *target)?),
                }
            }
            update.structure_changed = true;
            update.levels_changed = true;
            update.customised.renumbered = true;
            Cells::from_vec(cells)
        };
        let CellUpdate {
            mut customised,
            structure_changed,
            levels_changed,
            ..
        } = update;
        customised.landmarks = structure_changed;
        let kept = Kept {
            landmarks: (!structure_changed).then(|| self.landmarks.clone()),
            nodes: (!customised.renumbered).then(|| self.nodes.clone()),
            level_cell: (!levels_changed).then(|| self.level_cell.clone()),
        };
        let overlay = Overlay::assemble_from(changes.revision, cells, kept);
        Ok((overlay, customised))
    }

    /// The levels and poses of `target`'s cell: as read by this update, else as this overlay
    /// has them; `None` for a target of neither.
    fn known_members(
        &self,
        members: &BTreeMap<u64, CellMembers>,
        target: u64,
    ) -> Option<CellMembers> {
        members.get(&target).cloned().or_else(|| {
            self.cell_index(NodeId(target))
                .and_then(|index| self.cell(index))
                .map(|cell| CellMembers {
                    levels: cell.levels.iter().map(|level| NodeId(*level)).collect(),
                    poses: cell.graph.node_ids.clone(),
                })
        })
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
        listed_targets: Option<&[u64]>,
    ) {
        let is_target = |node: u64| match listed_targets {
            Some(targets) => targets.binary_search(&node).is_ok(),
            None => self.cells.position(node).is_some(),
        };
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

/// One update's customisation of the cells it touches, and what that changed beyond them.
struct CellUpdate<'a, S> {
    scene: &'a S,
    /// The members read again, by target.
    members: &'a BTreeMap<u64, CellMembers>,
    /// The target pairs whose crossings were read again, and those crossings.
    pairs: &'a [(u64, u64)],
    fresh: &'a BTreeMap<u64, Vec<CrossArc>>,
    /// The level crossing scopes the changes name, by target.
    level_scopes: &'a BTreeMap<u64, BTreeSet<(u64, u64)>>,
    search: Search,
    customised: Customised,
    /// Whether a boundary, a free-flow clique or a crossing's cost changed (the landmarks).
    structure_changed: bool,
    /// Whether a cell's levels changed (the level index).
    levels_changed: bool,
}

impl<S: SceneRead> CellUpdate<'_, S> {
    /// `target`'s cell customised again (`None` for a target with no members), noting what
    /// changed from its version in `overlay`.
    fn cell(&mut self, overlay: &Overlay, target: u64) -> Result<Option<Arc<Cell>>> {
        let Some(listed) = overlay.known_members(self.members, target) else {
            return Ok(None);
        };
        let previous = overlay
            .cell_index(NodeId(target))
            .and_then(|index| overlay.cell(index));
        let crossings = merged_crossings(previous, self.pairs, self.fresh, target);
        let level_scopes = merged_level_scopes(previous, self.level_scopes.get(&target), &listed);
        let cell = Cell::build(
            self.scene,
            NodeId(target),
            &listed,
            &level_scopes,
            crossings,
            previous,
            &mut self.search,
        )?;
        self.customised.cells += 1;
        self.structure_changed |= previous.is_none_or(|previous| {
            previous.boundary != cell.boundary
                || previous.base_clique != cell.base_clique
                || base_crossings_differ(previous, &cell)
        });
        self.customised.renumbered |= previous.is_none_or(|previous| {
            previous.boundary != cell.boundary || crossing_ends_differ(previous, &cell)
        });
        self.levels_changed |= previous.is_none_or(|previous| previous.levels != cell.levels);
        Ok(Some(Arc::new(cell)))
    }
}

/// What an update carries over from the overlay it updates.
#[derive(Default)]
pub(super) struct Kept {
    pub(super) landmarks: Option<Arc<Landmarks>>,
    pub(super) nodes: Option<Arc<NodeGraph>>,
    pub(super) level_cell: Option<Arc<HashMap<u64, u32>>>,
}

impl Kept {
    pub(super) fn with_landmarks(mut self, landmarks: Option<Arc<Landmarks>>) -> Kept {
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
