//! The planner's index of a map revision: a k-d tree over the pose positions for localisation,
//! one per level for the transition-pose search, and the small hierarchy tables (targets,
//! levels, feature positions by class) that localisation and goal resolution need.

use std::collections::BTreeMap;
use std::num::NonZero;
use std::sync::Arc;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
// Ids are not attacker-chosen keys here, and at 1M nodes the index's maps are a good part of
// building it: the Fx hash rather than SipHash.
use rustc_hash::FxHashMap as HashMap;
use spade_model::read::SceneRead;
use spade_model::{Layer, NodeId};

mod delta;
mod features;
mod parts;

pub use parts::{
    ArchivedPoseIndexParts, FeatureClassPart, FeaturePart, LevelPart, POSE_INDEX_PARTS_VERSION,
    PoseIndexParts, PosePart, TargetPart,
};

use crate::{PlanError, Result};
use features::features_by_class;

/// The attribute of a Level node that designates its transition pose (an `Int` pose id).
pub const TRANSITION_POSE_ATTRIBUTE: &str = "transition_pose";
/// The name of the pose that is a level's transition pose when none is designated.
pub const DEFAULT_TRANSITION_POSE_NAME: &str = "pose-0";

/// Where a robot is in the 3DLSG: the answer of [`PoseIndex::localize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Localized {
    /// The pose nearest the robot.
    pub pose: NodeId,
    /// That pose's level.
    pub level: NodeId,
    /// That level's target.
    pub target: NodeId,
    /// The robot's distance to the pose, metres.
    pub distance_m: f64,
    /// The robot's position as given, metres, map frame.
    pub position: [f64; 3],
}

/// One view pose of the index.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEntry {
    /// Pose id.
    pub id: NodeId,
    /// Its level.
    pub level: NodeId,
    /// Its level's target.
    pub target: NodeId,
    /// Position, metres, map frame.
    pub position: [f64; 3],
    /// Heading, radians.
    pub yaw_rad: f64,
    /// Whether it is named [`DEFAULT_TRANSITION_POSE_NAME`].
    pub default_name: bool,
}

/// One level of the index.
#[derive(Debug)]
pub struct LevelEntry {
    /// Level id.
    pub id: NodeId,
    /// Its target.
    pub target: NodeId,
    /// Name, unique within the target.
    pub name: String,
    /// Level index (0 = ground).
    pub index: i32,
    /// Position, metres, map frame.
    pub position: [f64; 3],
    /// The level's transition pose: the one designated by [`TRANSITION_POSE_ATTRIBUTE`], else
    /// the pose named [`DEFAULT_TRANSITION_POSE_NAME`], else the pose of lowest id.
    pub transition_pose: Option<NodeId>,
    /// Its poses, by id.
    pub poses: Vec<NodeId>,
    /// The pose its [`TRANSITION_POSE_ATTRIBUTE`] designates, if any.
    designated_pose: Option<NodeId>,
    tree: Option<ImmutableKdTree<f64, 3>>,
}

/// One target of the index.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetEntry {
    /// Target id.
    pub id: NodeId,
    /// Name, unique among the targets.
    pub name: String,
    /// Semantic class.
    pub class: String,
    /// Position, metres, map frame.
    pub position: [f64; 3],
    /// The transition level (Level-0 in the paper): the target's designated one if it is a level
    /// of this target, else its level of index 0, else its lowest level.
    pub transition_level: Option<NodeId>,
    /// Its levels, by id.
    pub levels: Vec<NodeId>,
}

/// A feature position, by class.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureEntry {
    /// Feature id.
    pub id: NodeId,
    /// The pose that observes it (its parent).
    pub pose: NodeId,
    /// Position, metres, map frame.
    pub position: [f64; 3],
}

/// The planner's index of one map revision. Build it with [`PoseIndex::build`] (or
/// [`PoseIndex::from_parts`] from a stored [`PoseIndexParts`]); after a batch that changed only
/// poses and features, [`PoseIndex::with_node_changes`] gives the next one; after a level or
/// target change, build it again (edge status changes do not touch it).
#[derive(Clone, Debug)]
pub struct PoseIndex {
    /// Everything but the features: shared by the indexes that differ only in their features
    /// ([`PoseIndex::with_node_changes`]).
    places: Arc<Places>,
    /// The features, by class; each class's list shared until a change touches it.
    features_by_class: BTreeMap<String, Arc<Vec<FeatureEntry>>>,
    /// The poses added, moved or removed since `places` was built, and the levels they changed.
    delta: Arc<delta::PoseDelta>,
}

/// The poses (and their k-d trees), levels and targets of an index.
#[derive(Debug)]
struct Places {
    tree: Option<ImmutableKdTree<f64, 3>>,
    /// The pose slot of each tree item.
    tree_slots: Vec<usize>,
    /// Every pose, by id.
    poses: Vec<PoseEntry>,
    pose_slot: HashMap<NodeId, usize>,
    levels: HashMap<NodeId, LevelEntry>,
    targets: BTreeMap<NodeId, TargetEntry>,
    target_names: BTreeMap<String, Vec<NodeId>>,
    targets_by_class: BTreeMap<String, Vec<NodeId>>,
}

/// How many poses the localisation looks at to break a distance tie by heading.
const LOCALIZE_CANDIDATES: usize = 8;
/// Distances closer than this count as a tie (metres).
const TIE_M: f64 = 1e-9;

pub(crate) fn finite(position: [f64; 3]) -> bool {
    position.iter().all(|value| value.is_finite())
}

/// Squared Euclidean distance.
pub(crate) fn distance_sq(a: [f64; 3], b: [f64; 3]) -> f64 {
    let [dx, dy, dz] = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    dx * dx + dy * dy + dz * dz
}

/// The absolute difference of two headings, in `[0, pi]`.
fn heading_gap(a: f64, b: f64) -> f64 {
    let gap = (a - b).rem_euclid(std::f64::consts::TAU);
    gap.min(std::f64::consts::TAU - gap)
}

impl PoseIndex {
    /// Reads every node once and builds the index: [`PoseIndexParts::from_scene`], then
    /// [`PoseIndex::from_parts`].
    ///
    /// # Errors
    /// [`PlanError::Scene`] if the scene cannot be read; [`PlanError::Inconsistent`] if a
    /// pose's level or a level's target is missing.
    pub fn build<S: SceneRead>(scene: &S) -> Result<PoseIndex> {
        PoseIndex::from_parts(PoseIndexParts::from_scene(scene)?)
    }

    /// Builds the index from the node data it needs (read from a scene, or a stored copy of
    /// it): the k-d trees, the transition poses and levels, the name and class tables.
    ///
    /// # Errors
    /// [`PlanError::Inconsistent`] if a pose's level or a level's target is missing (the first
    /// such level, else the first such pose, in the parts' order).
    pub fn from_parts(parts: PoseIndexParts) -> Result<PoseIndex> {
        let PoseIndexParts {
            targets: target_parts,
            levels: level_parts,
            poses: pose_parts,
            features: feature_parts,
        } = parts;
        let features_by_class = features_by_class(feature_parts);
        let mut targets = TargetTables::from_parts(target_parts);
        let mut levels = levels_of(level_parts, &mut targets.entries)?;
        let mut poses = poses_of(pose_parts, &mut levels)?;
        transition_poses(&mut levels, &poses);
        transition_levels(&mut targets, &levels);

        poses.sort_unstable_by_key(|pose| pose.id);
        let pose_slot = poses
            .iter()
            .enumerate()
            .map(|(slot, pose)| (pose.id, slot))
            .collect();
        // Poses without a finite position stay plannable but cannot be localised at.
        let tree_slots: Vec<usize> = (0..poses.len())
            .filter(|slot| poses.get(*slot).is_some_and(|pose| finite(pose.position)))
            .collect();
        let points: Vec<[f64; 3]> = tree_slots
            .iter()
            .filter_map(|slot| poses.get(*slot).map(|pose| pose.position))
            .collect();
        let tree = (!points.is_empty()).then(|| ImmutableKdTree::new_from_slice(&points));

        Ok(PoseIndex {
            places: Arc::new(Places {
                tree,
                tree_slots,
                poses,
                pose_slot,
                levels,
                targets: targets.entries,
                target_names: targets.names,
                targets_by_class: targets.by_class,
            }),
            features_by_class,
            delta: Arc::default(),
        })
    }

    /// Number of poses indexed.
    pub fn pose_count(&self) -> usize {
        self.places.poses.len() - self.delta.stale.len() + self.delta.entries.len()
    }

    /// The nearest pose to the robot at `(x, y, z)` with heading `yaw_rad`, its level and its
    /// target. Among poses at the same distance the one whose heading is closest to the robot's
    /// wins, then the lowest id.
    ///
    /// # Errors
    /// [`PlanError::NonFiniteStart`] for a NaN or infinite input;
    /// [`PlanError::InvalidOption`] for a `max_distance_m` that is not finite and `> 0` (a NaN
    /// would let every distance through); [`PlanError::EmptyMap`] if the map has no pose;
    /// [`PlanError::TooFarFromMap`] if the nearest pose is farther than `max_distance_m`.
    pub fn localize(&self, start: [f64; 4], max_distance_m: f64) -> Result<Localized> {
        for (field, value) in ["x", "y", "z", "yaw"].into_iter().zip(start) {
            if !value.is_finite() {
                return Err(PlanError::NonFiniteStart { field });
            }
        }
        if !(max_distance_m.is_finite() && max_distance_m > 0.0) {
            return Err(PlanError::InvalidOption {
                field: "max_distance_m",
                reason: format!("must be finite and > 0 metres, got {max_distance_m}"),
            });
        }
        let [x, y, z, yaw_rad] = start;
        let position = [x, y, z];
        // The nearest poses of the tree, past those the delta made stale, and every pose of the
        // delta: among them are the nearest of the map as it is.
        let wanted = LOCALIZE_CANDIDATES + self.delta.stale.len();
        let near = match (
            &self.places.tree,
            NonZero::new(wanted.min(self.places.tree_slots.len())),
        ) {
            (Some(tree), Some(count)) => tree.nearest_n::<SquaredEuclidean>(&position, count),
            (Some(_) | None, _) => Vec::new(),
        };
        let best = near
            .iter()
            .filter_map(|hit| self.tree_pose(hit.item))
            .chain(self.delta.localisable())
            .map(|pose| (distance_sq(pose.position, position).sqrt(), pose))
            .min_by(|(da, a), (db, b)| {
                let by_distance = if (da - db).abs() <= TIE_M {
                    std::cmp::Ordering::Equal
                } else {
                    da.total_cmp(db)
                };
                by_distance
                    .then_with(|| {
                        heading_gap(a.yaw_rad, yaw_rad).total_cmp(&heading_gap(b.yaw_rad, yaw_rad))
                    })
                    .then_with(|| a.id.cmp(&b.id))
            });
        let Some((distance_m, pose)) = best else {
            return Err(PlanError::EmptyMap);
        };
        if distance_m > max_distance_m {
            return Err(PlanError::TooFarFromMap {
                distance_m,
                max_distance_m,
                nearest_pose: pose.id,
            });
        }
        Ok(Localized {
            pose: pose.id,
            level: pose.level,
            target: pose.target,
            distance_m,
            position,
        })
    }

    /// A pose by id.
    pub fn pose(&self, pose_id: NodeId) -> Option<&PoseEntry> {
        self.pose_in(&self.delta, pose_id)
    }

    /// A pose as the index's parts would hold it with `delta` beside them: a changed pose's
    /// new entry, none for one removed, else the parts' own.
    fn pose_in<'a>(
        &'a self,
        delta: &'a delta::PoseDelta,
        pose_id: NodeId,
    ) -> Option<&'a PoseEntry> {
        if let Some(pose) = delta.entries.get(&pose_id) {
            return Some(pose);
        }
        if delta.stale.contains(&pose_id) {
            return None;
        }
        self.base_pose(pose_id)
    }

    /// A pose of `places`, stale or not.
    fn base_pose(&self, pose_id: NodeId) -> Option<&PoseEntry> {
        self.places
            .pose_slot
            .get(&pose_id)
            .and_then(|slot| self.places.poses.get(*slot))
    }

    /// The pose of item `item` of the tree of `places`, unless the delta made it stale.
    fn tree_pose(&self, item: u64) -> Option<&PoseEntry> {
        let slot = *self.places.tree_slots.get(usize::try_from(item).ok()?)?;
        let pose = self.places.poses.get(slot)?;
        (!self.delta.stale.contains(&pose.id)).then_some(pose)
    }

    /// A level by id.
    pub fn level(&self, level_id: NodeId) -> Option<&LevelEntry> {
        match self.delta.levels.get(&level_id) {
            Some(level) => Some(level),
            None => self.places.levels.get(&level_id),
        }
    }

    /// A target by id.
    pub fn target(&self, target_id: NodeId) -> Option<&TargetEntry> {
        self.places.targets.get(&target_id)
    }

    /// The targets of this exact name (one in a well-formed map), by id.
    pub fn targets_named(&self, name: &str) -> &[NodeId] {
        self.places
            .target_names
            .get(name)
            .map(Vec::as_slice)
            .unwrap_or(&[])
    }

    /// Every target name, sorted.
    pub fn target_names(&self) -> impl Iterator<Item = &str> {
        self.places.target_names.keys().map(String::as_str)
    }

    /// The features of a semantic class, by id.
    pub fn features_of_class(&self, class: &str) -> &[FeatureEntry] {
        self.features_by_class
            .get(class)
            .map_or(&[], |features| features.as_slice())
    }

    /// The targets of a semantic class, by id.
    pub fn targets_of_class(&self, class: &str) -> &[NodeId] {
        self.places
            .targets_by_class
            .get(class)
            .map(Vec::as_slice)
            .unwrap_or(&[])
    }

    /// Every feature and target class, sorted, without repeats.
    pub fn classes(&self) -> Vec<&str> {
        let mut classes: Vec<&str> = self
            .features_by_class
            .keys()
            .chain(self.places.targets_by_class.keys())
            .map(String::as_str)
            .collect();
        classes.sort_unstable();
        classes.dedup();
        classes
    }

    /// Every target's id, sorted.
    pub fn target_ids(&self) -> Vec<NodeId> {
        self.places.targets.keys().copied().collect()
    }

    /// The nodes within `radius_m` of `point` (of `layer` only, if given), nearest first, ties
    /// by id, at most `limit`: poses through the k-d tree, the other layers by a scan of their
    /// entries (targets and levels are few; features are scanned per class).
    pub fn nodes_within(
        &self,
        point: [f64; 3],
        radius_m: f64,
        layer: Option<Layer>,
        limit: usize,
    ) -> Vec<(NodeId, f64)> {
        let wants = |candidate: Layer| layer.is_none_or(|layer| layer == candidate);
        let radius_sq = radius_m * radius_m;
        let mut hits: Vec<(f64, NodeId)> = Vec::new();
        if !(finite(point) && radius_m.is_finite()) {
            return Vec::new();
        }
        let mut keep = |position: [f64; 3], node: NodeId| {
            let distance_sq = distance_sq(position, point);
            if distance_sq <= radius_sq {
                hits.push((distance_sq, node));
            }
        };
        if wants(Layer::Target) {
            for target in self.places.targets.values() {
                keep(target.position, target.id);
            }
        }
        if wants(Layer::Level) {
            for level in self.places.levels.values() {
                keep(level.position, level.id);
            }
        }
        if wants(Layer::Feature) {
            for feature in self
                .features_by_class
                .values()
                .flat_map(|features| features.iter())
            {
                keep(feature.position, feature.id);
            }
        }
        if wants(Layer::Pose) {
            for pose in self.delta.localisable() {
                keep(pose.position, pose.id);
            }
            if let Some(tree) = &self.places.tree {
                for hit in tree.within_unsorted::<SquaredEuclidean>(&point, radius_sq) {
                    if let Some(pose) = self.tree_pose(hit.item) {
                        hits.push((hit.distance, pose.id));
                    }
                }
            }
        }
        hits.sort_by(|(da, a), (db, b)| da.total_cmp(db).then(a.cmp(b)));
        hits.truncate(limit);
        hits.into_iter()
            .map(|(distance_sq, node)| (node, distance_sq.sqrt()))
            .collect()
    }

    /// The poses of `level_id` nearest first to `point` (k-d tree over the level's poses), ties
    /// by id.
    pub fn level_poses_by_distance(&self, level_id: NodeId, point: [f64; 3]) -> Vec<NodeId> {
        let Some(level) = self.level(level_id) else {
            return Vec::new();
        };
        let Some(count) = NonZero::new(level.poses.len()) else {
            return Vec::new();
        };
        let mut ranked: Vec<(f64, NodeId)> = match &level.tree {
            Some(tree) if finite(point) => tree
                .nearest_n::<SquaredEuclidean>(&point, count)
                .into_iter()
                .filter_map(|hit| {
                    let pose = *level.poses.get(usize::try_from(hit.item).ok()?)?;
                    Some((hit.distance, pose))
                })
                .collect(),
            Some(_) | None => level
                .poses
                .iter()
                .map(|pose| {
                    let at = self.pose(*pose).map(|entry| entry.position);
                    let distance = at.map_or(f64::INFINITY, |at| distance_sq(at, point));
                    (distance, *pose)
                })
                .collect(),
        };
        ranked.sort_by(|(da, a), (db, b)| da.total_cmp(db).then(a.cmp(b)));
        ranked.into_iter().map(|(_, pose)| pose).collect()
    }
}

/// The targets and their name and class tables, with the transition levels they designate.
struct TargetTables {
    entries: BTreeMap<NodeId, TargetEntry>,
    names: BTreeMap<String, Vec<NodeId>>,
    by_class: BTreeMap<String, Vec<NodeId>>,
    designated: HashMap<NodeId, NodeId>,
}

impl TargetTables {
    fn from_parts(parts: Vec<TargetPart>) -> TargetTables {
        let mut tables = TargetTables {
            entries: BTreeMap::new(),
            names: BTreeMap::new(),
            by_class: BTreeMap::new(),
            designated: HashMap::default(),
        };
        for part in parts {
            if let Some(level) = part.transition_level {
                tables.designated.insert(part.id, level);
            }
            tables
                .names
                .entry(part.name.clone())
                .or_default()
                .push(part.id);
            tables
                .by_class
                .entry(part.class.clone())
                .or_default()
                .push(part.id);
            tables.entries.insert(
                part.id,
                TargetEntry {
                    id: part.id,
                    name: part.name,
                    class: part.class,
                    position: part.position,
                    transition_level: None,
                    levels: Vec::new(),
                },
            );
        }
        tables
    }
}

/// Levels by id.
type Levels = HashMap<NodeId, LevelEntry>;

/// The levels, each listed under its target, with the pose each designates.
fn levels_of(parts: Vec<LevelPart>, targets: &mut BTreeMap<NodeId, TargetEntry>) -> Result<Levels> {
    let mut levels = HashMap::default();
    for part in parts {
        let Some(target) = part.target.and_then(|id| targets.get_mut(&id)) else {
            return Err(PlanError::Inconsistent {
                node_id: part.id,
                reason: "a level whose target is not in the map".to_owned(),
            });
        };
        target.levels.push(part.id);
        levels.insert(
            part.id,
            LevelEntry {
                id: part.id,
                target: target.id,
                name: part.name,
                index: part.index,
                position: part.position,
                transition_pose: None,
                poses: Vec::new(),
                designated_pose: part.designated_pose,
                tree: None,
            },
        );
    }
    Ok(levels)
}

/// The poses, each listed under its level.
fn poses_of(
    parts: Vec<PosePart>,
    levels: &mut HashMap<NodeId, LevelEntry>,
) -> Result<Vec<PoseEntry>> {
    let mut poses = Vec::with_capacity(parts.len());
    for part in parts {
        let Some(level) = part.level.and_then(|id| levels.get_mut(&id)) else {
            return Err(PlanError::Inconsistent {
                node_id: part.id,
                reason: "a pose whose level is not in the map".to_owned(),
            });
        };
        level.poses.push(part.id);
        poses.push(PoseEntry {
            id: part.id,
            level: level.id,
            target: level.target,
            position: part.position,
            yaw_rad: part.yaw_rad,
            default_name: part.default_name,
        });
    }
    Ok(poses)
}

/// Each level's transition pose (designated, else named, else lowest id) and its k-d tree.
fn transition_poses(levels: &mut HashMap<NodeId, LevelEntry>, poses: &[PoseEntry]) {
    let by_id: HashMap<NodeId, &PoseEntry> = poses.iter().map(|pose| (pose.id, pose)).collect();
    for level in levels.values_mut() {
        finish_level(level, |pose| by_id.get(&pose).copied());
    }
}

/// Sorts `level`'s poses and sets its transition pose (designated, else the first named
/// [`DEFAULT_TRANSITION_POSE_NAME`], else the lowest id) and its k-d tree (when every pose has a
/// finite position).
fn finish_level<'p>(level: &mut LevelEntry, pose_of: impl Fn(NodeId) -> Option<&'p PoseEntry>) {
    level.poses.sort_unstable();
    let designated = level
        .designated_pose
        .filter(|pose| level.poses.binary_search(pose).is_ok());
    let by_name = level
        .poses
        .iter()
        .copied()
        .find(|pose| pose_of(*pose).is_some_and(|entry| entry.default_name));
    level.transition_pose = designated
        .or(by_name)
        .or_else(|| level.poses.first().copied());
    let points: Vec<[f64; 3]> = level
        .poses
        .iter()
        .filter_map(|pose| pose_of(*pose).map(|entry| entry.position))
        .filter(|position| finite(*position))
        .collect();
    level.tree = (points.len() == level.poses.len() && !points.is_empty())
        .then(|| ImmutableKdTree::new_from_slice(&points));
}

/// Each target's transition level: its designated one if it is a level of the target, else its
/// level of index 0, else its lowest level.
fn transition_levels(targets: &mut TargetTables, levels: &HashMap<NodeId, LevelEntry>) {
    for target in targets.entries.values_mut() {
        target.levels.sort_unstable();
        let designated = targets
            .designated
            .get(&target.id)
            .copied()
            .filter(|level| target.levels.binary_search(level).is_ok());
        let lowest = target
            .levels
            .iter()
            .filter_map(|id| levels.get(id))
            .min_by_key(|level| (level.index != 0, level.index, level.id))
            .map(|level| level.id);
        target.transition_level = designated.or(lowest);
    }
}
