//! What about a map a planner user should know before planning on it: levels whose pose graph
//! is in several pieces, targets and levels without poses, and crossings between targets with
//! no Target-Target edge. None of them stops the exact planner; each changes what the paper
//! walk can do, or says the map may be missing something.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use spade_model::read::{SceneChanges, SceneRead};
use spade_model::{Layer, NodeId, RelationKind, Scope, TaskMode};

use crate::{Result, scene_error};

/// One warning about a map ([`map_warnings`]).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum MapWarning {
    /// A level's pose graph is in several pieces: a route from one piece to another must leave
    /// the level (through another level or target), and the paper walk may not find it.
    LevelInPieces {
        /// The level.
        level: NodeId,
        /// Its target.
        target: NodeId,
        /// How many pieces (at least 2).
        pieces: usize,
    },
    /// A level without any pose: nothing can be planned to it.
    LevelWithoutPoses {
        /// The level.
        level: NodeId,
        /// Its target.
        target: NodeId,
    },
    /// A target without any pose in any of its levels (or without levels).
    TargetWithoutPoses {
        /// The target.
        target: NodeId,
    },
    /// Poses of two targets are joined by traversable crossings but the target graph has no
    /// traversable edge between them: the exact planner uses the crossings; the paper walk and
    /// the global route's alternatives do not see this way.
    CrossingWithoutTargetEdge {
        /// The lower target id.
        a: NodeId,
        /// The higher one.
        b: NodeId,
    },
}

impl fmt::Display for MapWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MapWarning::LevelInPieces {
                level,
                target,
                pieces,
            } => write!(
                f,
                "level #{level} of target #{target}: its pose graph is in {pieces} pieces"
            ),
            MapWarning::LevelWithoutPoses { level, target } => {
                write!(f, "level #{level} of target #{target} has no pose")
            }
            MapWarning::TargetWithoutPoses { target } => {
                write!(f, "target #{target} has no pose")
            }
            MapWarning::CrossingWithoutTargetEdge { a, b } => write!(
                f,
                "targets #{a} and #{b} are joined by pose crossings but have no Target-Target \
                 traversable edge"
            ),
        }
    }
}

/// The warnings about the whole map, sorted: every target's levels in pieces or without poses,
/// whether it has no pose at all, and every crossing between targets that has no Target-Target
/// edge.
///
/// # Errors
/// [`crate::PlanError::Scene`] if the scene cannot be read.
pub fn map_warnings<S: SceneRead>(scene: &S) -> Result<Vec<MapWarning>> {
    let targets = scene.children(Scope::Global).map_err(scene_error)?;
    let crossings = scene
        .crossing_scopes(TaskMode::PathFinding)
        .map_err(scene_error)?;
    warnings_of(scene, targets, &crossings)
}

/// The warnings about what `changes` touched, sorted: the targets whose levels, poses or pose
/// edges changed, and the crossings that changed.
///
/// # Errors
/// [`crate::PlanError::Scene`] if the scene cannot be read.
pub fn change_warnings<S: SceneRead>(scene: &S, changes: &SceneChanges) -> Result<Vec<MapWarning>> {
    let mut targets = BTreeSet::new();
    let mut crossings = Vec::new();
    for scope in changes.member_scopes.iter().chain(&changes.edge_scopes) {
        match *scope {
            Scope::Within(node) => targets.extend(target_of(scene, node)?),
            Scope::Between(a, b) => {
                crossings.push(*scope);
                targets.extend(target_of(scene, a)?);
                targets.extend(target_of(scene, b)?);
            }
            Scope::Global => {}
        }
    }
    warnings_of(scene, targets, &crossings)
}

/// The target a target or level belongs to (itself for a target); `None` for a pose, a
/// feature or a node not in the map.
fn target_of<S: SceneRead>(scene: &S, node: NodeId) -> Result<Option<NodeId>> {
    let Some(found) = scene.node(node).map_err(scene_error)? else {
        return Ok(None);
    };
    Ok(match (found.layer(), found.parent) {
        (Layer::Target, _) => Some(node),
        (Layer::Level, parent) => parent,
        (Layer::Pose | Layer::Feature, _) => None,
    })
}

fn warnings_of<S: SceneRead>(
    scene: &S,
    targets: impl IntoIterator<Item = NodeId>,
    crossings: &[Scope],
) -> Result<Vec<MapWarning>> {
    let mut warnings = BTreeSet::new();
    for target in targets {
        target_warnings(scene, target, &mut warnings)?;
    }
    crossing_warnings(scene, crossings, &mut warnings)?;
    Ok(warnings.into_iter().collect())
}

/// A target's levels in pieces or without poses, and whether it has no pose.
fn target_warnings<S: SceneRead>(
    scene: &S,
    target: NodeId,
    warnings: &mut BTreeSet<MapWarning>,
) -> Result<()> {
    let levels = scene.children(Scope::Within(target)).map_err(scene_error)?;
    let mut poses_in_target = 0;
    for level in levels {
        let poses = scene.children(Scope::Within(level)).map_err(scene_error)?;
        if poses.is_empty() {
            warnings.insert(MapWarning::LevelWithoutPoses { level, target });
            continue;
        }
        poses_in_target += poses.len();
        let graph = scene
            .local_graph(Scope::Within(level), TaskMode::PathFinding)
            .map_err(scene_error)?;
        let pieces = pieces(&poses, &graph);
        if pieces > 1 {
            warnings.insert(MapWarning::LevelInPieces {
                level,
                target,
                pieces,
            });
        }
    }
    if poses_in_target == 0 {
        warnings.insert(MapWarning::TargetWithoutPoses { target });
    }
    Ok(())
}

/// How many pieces `poses` make over the traversable edges of `graph`, statuses ignored (a
/// Blocked edge still joins: pieces are the map's shape, not its state).
fn pieces(poses: &[NodeId], graph: &spade_model::CsrGraph) -> usize {
    let index_of = |node: u64| poses.binary_search(&NodeId(node)).ok();
    let mut parent: Vec<usize> = (0..poses.len()).collect();
    fn root(parent: &mut [usize], mut at: usize) -> usize {
        while let Some(&up) = parent.get(at) {
            if up == at {
                break;
            }
            let grand = parent.get(up).copied().unwrap_or(up);
            if let Some(slot) = parent.get_mut(at) {
                *slot = grand;
            }
            at = grand;
        }
        at
    }
    for (tail_slot, &tail) in graph.node_ids.iter().enumerate() {
        let Some(a) = index_of(tail) else { continue };
        for arc in graph.arcs(tail_slot) {
            let head = graph
                .targets
                .get(arc)
                .and_then(|slot| graph.node_ids.get(*slot as usize))
                .copied();
            let traversable = graph.relations.get(arc) == Some(&RelationKind::Traversable.code());
            if let (Some(b), true) = (head.and_then(index_of), traversable) {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                if let Some(slot) = parent.get_mut(ra.max(rb)) {
                    *slot = ra.min(rb);
                }
            }
        }
    }
    let roots: BTreeSet<usize> = (0..poses.len()).map(|at| root(&mut parent, at)).collect();
    roots.len()
}

/// The target pairs among `crossings` joined by pose crossings but not by a Target-Target edge.
fn crossing_warnings<S: SceneRead>(
    scene: &S,
    crossings: &[Scope],
    warnings: &mut BTreeSet<MapWarning>,
) -> Result<()> {
    if crossings.is_empty() {
        return Ok(());
    }
    let global = scene
        .local_graph(Scope::Global, TaskMode::PathFinding)
        .map_err(scene_error)?;
    let mut target_edges: BTreeMap<(u64, u64), bool> = BTreeMap::new();
    for (tail_slot, &tail) in global.node_ids.iter().enumerate() {
        for arc in global.arcs(tail_slot) {
            if let Some(&head) = global
                .targets
                .get(arc)
                .and_then(|slot| global.node_ids.get(*slot as usize))
            {
                target_edges.insert((tail.min(head), tail.max(head)), true);
            }
        }
    }
    for &scope in crossings {
        let Scope::Between(a, b) = scope else {
            continue;
        };
        if target_edges.contains_key(&(a.0, b.0)) {
            continue;
        }
        let crossing = scene
            .local_graph(scope, TaskMode::PathFinding)
            .map_err(scene_error)?;
        if crossing.arc_count() == 0 {
            continue;
        }
        // Only a crossing between two targets' poses: its ends' levels are those targets'.
        let is_target = |node: NodeId| -> Result<bool> {
            Ok(scene
                .node(node)
                .map_err(scene_error)?
                .is_some_and(|node| node.parent.is_none()))
        };
        if is_target(a)? && is_target(b)? {
            warnings.insert(MapWarning::CrossingWithoutTargetEdge { a, b });
        }
    }
    Ok(())
}
