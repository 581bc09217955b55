//! The poses added, moved or removed since an index's k-d trees were built, beside them: a
//! mapping session that adds poses does not make the next plan rebuild the index of the whole
//! map. The poses of the delta are searched one by one next to the global tree (those the delta
//! made stale are skipped in it), and each level whose poses changed is built again whole (its
//! own tree is small). Past [`MAX_DELTA`] poses the index is rebuilt instead.

use std::sync::Arc;

use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};
use spade_model::{LayerFields, Node, NodeId};

use super::{DEFAULT_TRANSITION_POSE_NAME, LevelEntry, PoseEntry, PoseIndex, finish_level};

/// The most poses a delta holds (changed and stale together) before the index is rebuilt.
const MAX_DELTA: usize = 4_096;

/// What changed of the poses since `places` was built.
#[derive(Clone, Debug, Default)]
pub(super) struct PoseDelta {
    /// The poses added or changed, as they are now, by id.
    pub(super) entries: HashMap<NodeId, PoseEntry>,
    /// The poses of `places` whose entry there is out of date (removed or changed).
    pub(super) stale: HashSet<NodeId>,
    /// The levels whose poses changed, as they are now.
    pub(super) levels: HashMap<NodeId, Arc<LevelEntry>>,
}

impl PoseDelta {
    /// The poses of the delta a robot can be localised at (finite positions).
    pub(super) fn localisable(&self) -> impl Iterator<Item = &PoseEntry> {
        self.entries
            .values()
            .filter(|pose| super::finite(pose.position))
    }
}

impl PoseIndex {
    /// The delta after the pose changes `changes` (before, after; every node a Pose), in order;
    /// `None` when the index must be rebuilt instead: a pose of a level the index does not have,
    /// or a delta past [`MAX_DELTA`].
    pub(super) fn delta_after(
        &self,
        changes: &[(Option<&Node>, Option<&Node>)],
    ) -> Option<Arc<PoseDelta>> {
        if changes.is_empty() {
            return Some(self.delta.clone());
        }
        let mut delta = (*self.delta).clone();
        let mut changed: HashSet<NodeId> = HashSet::default();
        let mut levels: Vec<NodeId> = Vec::new();
        for (before, after) in changes {
            let Some(id) = before.or(*after).map(|node| node.id) else {
                continue;
            };
            changed.insert(id);
            if self.base_pose(id).is_some() {
                delta.stale.insert(id);
            }
            delta.entries.remove(&id);
            // The level the index holds it in, which a change it already reflects may have
            // moved it to, and the level it leaves.
            levels.extend(self.pose(id).map(|pose| pose.level));
            levels.extend(before.and_then(|node| node.parent));
            let Some(node) = after else {
                continue;
            };
            let level = self.level(node.parent?)?;
            let LayerFields::Pose { yaw_rad } = node.fields else {
                return None;
            };
            levels.push(level.id);
            delta.entries.insert(
                id,
                PoseEntry {
                    id,
                    level: level.id,
                    target: level.target,
                    position: node.position,
                    yaw_rad,
                    default_name: node.name == DEFAULT_TRANSITION_POSE_NAME,
                },
            );
        }
        if delta.entries.len() + delta.stale.len() > MAX_DELTA {
            return None;
        }
        levels.sort_unstable();
        levels.dedup();
        for level_id in levels {
            let level = self.level(level_id)?;
            let mut poses: Vec<NodeId> = level
                .poses
                .iter()
                .copied()
                .filter(|pose| !changed.contains(pose))
                .collect();
            poses.extend(changed.iter().copied().filter(|pose| {
                self.pose_in(&delta, *pose)
                    .is_some_and(|entry| entry.level == level_id)
            }));
            let mut rebuilt = LevelEntry {
                id: level.id,
                target: level.target,
                name: level.name.clone(),
                index: level.index,
                position: level.position,
                transition_pose: None,
                poses,
                designated_pose: level.designated_pose,
                tree: None,
            };
            finish_level(&mut rebuilt, |pose| self.pose_in(&delta, pose));
            delta.levels.insert(level_id, Arc::new(rebuilt));
        }
        Some(Arc::new(delta))
    }
}
