//! Resolving a [`Goal`] against a map: its terminal Target, Level and Pose.

use std::fmt;

use spade_model::read::SceneRead;
use spade_model::{Layer, NodeId, Scope};

use crate::index::{PoseIndex, distance_sq};
use crate::{
    Goal, MAX_SHOWN_NAME_CHARS, NotPlannableReason, PlanError, Result, scene_error, shown,
};

/// How many closest names an unknown-name error lists.
const CANDIDATES: usize = 5;

/// The terminal nodes of a goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Terminal {
    /// The terminal target.
    pub target: NodeId,
    /// The terminal level of that target.
    pub level: NodeId,
    /// The terminal pose of that level; `None` for `GoTo <target>`, which ends at the first
    /// pose of the target's transition level the route reaches (where it enters the target).
    pub pose: Option<NodeId>,
    /// The feature to inspect, for `Inspect` goals that named one.
    pub feature: Option<NodeId>,
}

/// What kind of name did not resolve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NameKind {
    /// A target name.
    Target,
    /// A level name within a target.
    Level,
    /// A feature name or class within a level.
    Feature,
    /// A semantic class.
    Class,
}

impl NameKind {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            NameKind::Target => "target",
            NameKind::Level => "level",
            NameKind::Feature => "feature",
            NameKind::Class => "class",
        }
    }
}

impl fmt::Display for NameKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Up to [`CANDIDATES`] of `names` closest to `name` by edit distance, closest first; none for
/// a name longer than [`MAX_SHOWN_NAME_CHARS`] characters (an edit distance costs the product
/// of the lengths, once per name of the map, and nothing that long is close to a map name).
pub(crate) fn closest<'a>(name: &str, names: impl IntoIterator<Item = &'a str>) -> Vec<String> {
    if name.chars().nth(MAX_SHOWN_NAME_CHARS).is_some() {
        return Vec::new();
    }
    let mut scored: Vec<(usize, &str)> = names
        .into_iter()
        .map(|candidate| (strsim::levenshtein(name, candidate), candidate))
        .collect();
    scored.sort_unstable();
    scored.dedup();
    scored
        .into_iter()
        .take(CANDIDATES)
        .map(|(_, candidate)| candidate.to_owned())
        .collect()
}

/// The transition level of a target, or an error naming the target.
pub(crate) fn transition_level(index: &PoseIndex, target: NodeId) -> Result<NodeId> {
    index
        .target(target)
        .and_then(|entry| entry.transition_level)
        .ok_or(PlanError::NotPlannable {
            node_id: target,
            reason: NotPlannableReason::TargetWithoutLevels,
        })
}

fn level_transition_pose(index: &PoseIndex, level: NodeId) -> Result<NodeId> {
    index
        .level(level)
        .and_then(|entry| entry.transition_pose)
        .ok_or(PlanError::NotPlannable {
            node_id: level,
            reason: NotPlannableReason::LevelWithoutPoses,
        })
}

fn resolve_target(index: &PoseIndex, name: &str) -> Result<NodeId> {
    match index.targets_named(name) {
        [target] => Ok(*target),
        [] => Err(PlanError::UnknownName {
            kind: NameKind::Target,
            name: shown(name),
            within: None,
            candidates: closest(name, index.target_names()),
        }),
        many => Err(PlanError::AmbiguousName {
            kind: NameKind::Target,
            name: shown(name),
            candidates: many.iter().map(|id| format!("#{id}")).collect(),
        }),
    }
}

fn resolve_level(index: &PoseIndex, target: NodeId, name: &str) -> Result<NodeId> {
    let Some(entry) = index.target(target) else {
        return Err(PlanError::UnknownNode { node_id: target });
    };
    let levels: Vec<_> = entry
        .levels
        .iter()
        .filter_map(|id| index.level(*id))
        .collect();
    let named: Vec<NodeId> = levels
        .iter()
        .filter(|level| level.name == name)
        .map(|level| level.id)
        .collect();
    match named.as_slice() {
        [level] => Ok(*level),
        [] => Err(PlanError::UnknownName {
            kind: NameKind::Level,
            name: shown(name),
            within: Some(entry.name.clone()),
            candidates: closest(name, levels.iter().map(|level| level.name.as_str())),
        }),
        many => Err(PlanError::AmbiguousName {
            kind: NameKind::Level,
            name: shown(name),
            candidates: many.iter().map(|id| format!("#{id}")).collect(),
        }),
    }
}

/// Terminal nodes for a pose.
fn at_pose(index: &PoseIndex, pose: NodeId, feature: Option<NodeId>) -> Result<Terminal> {
    let entry = index.pose(pose).ok_or(PlanError::Inconsistent {
        node_id: pose,
        reason: "a pose missing from the planner's index (rebuild it for this revision)".to_owned(),
    })?;
    Ok(Terminal {
        target: entry.target,
        level: entry.level,
        pose: Some(pose),
        feature,
    })
}

fn go_to_target(index: &PoseIndex, target: NodeId) -> Result<Terminal> {
    Ok(Terminal {
        target,
        level: transition_level(index, target)?,
        pose: None,
        feature: None,
    })
}

fn go_to_level(index: &PoseIndex, level: NodeId) -> Result<Terminal> {
    let target = index
        .level(level)
        .map(|entry| entry.target)
        .ok_or(PlanError::UnknownNode { node_id: level })?;
    Ok(Terminal {
        target,
        level,
        pose: Some(level_transition_pose(index, level)?),
        feature: None,
    })
}

/// The terminal nodes of `goal` for a robot at `robot_at`.
///
/// * `GoTo <target>`: the target's transition level; the pose is where the route enters it.
/// * `GoTo <level> of <target>`: that level's transition pose.
/// * `Inspect <feature or class> in <level> of <target>`: a feature class of that level first
///   (its instance nearest the robot), else a feature name (unique in the level); the pose is
///   the one observing the feature (its parent).
/// * `Inspect <class>`: the instance nearest the robot of a feature class, else of a target
///   class (then as `GoTo` that target).
/// * `#<id>`: a target or level as `GoTo`; a pose itself; a feature as `Inspect`.
///
/// Nearest means straight-line distance; ties go to the lowest id.
///
/// # Errors
/// [`PlanError::UnknownName`] (with the closest names) or [`PlanError::AmbiguousName`];
/// [`PlanError::UnknownNode`] for an id not in the map; [`PlanError::NotPlannable`] for a
/// target without levels or a level without poses; [`PlanError::Scene`] if a read fails.
pub fn resolve<S: SceneRead>(
    scene: &S,
    index: &PoseIndex,
    goal: &Goal,
    robot_at: [f64; 3],
) -> Result<Terminal> {
    match goal {
        Goal::GoToTarget { target } => go_to_target(index, resolve_target(index, target)?),
        Goal::GoToLevel { level, target } => {
            let target = resolve_target(index, target)?;
            go_to_level(index, resolve_level(index, target, level)?)
        }
        Goal::InspectIn {
            feature,
            level,
            target,
        } => {
            let target = resolve_target(index, target)?;
            let level = resolve_level(index, target, level)?;
            inspect_in_level(scene, index, level, feature, robot_at)
        }
        Goal::InspectClass { class } => inspect_class(index, class, robot_at),
        Goal::GoToNode { node_id } | Goal::InspectNode { node_id } => {
            by_node(scene, index, *node_id)
        }
    }
}

fn by_node<S: SceneRead>(scene: &S, index: &PoseIndex, node_id: NodeId) -> Result<Terminal> {
    let node = scene
        .node(node_id)
        .map_err(scene_error)?
        .ok_or(PlanError::UnknownNode { node_id })?;
    match node.layer() {
        Layer::Target => go_to_target(index, node_id),
        Layer::Level => go_to_level(index, node_id),
        Layer::Pose => at_pose(index, node_id, None),
        Layer::Feature => {
            let pose = node.parent.ok_or(PlanError::Inconsistent {
                node_id,
                reason: "a feature without a pose".to_owned(),
            })?;
            at_pose(index, pose, Some(node_id))
        }
    }
}

fn inspect_class(index: &PoseIndex, class: &str, robot_at: [f64; 3]) -> Result<Terminal> {
    let features = index.features_of_class(class);
    let nearest = features.iter().min_by(|a, b| {
        distance_sq(a.position, robot_at)
            .total_cmp(&distance_sq(b.position, robot_at))
            .then(a.id.cmp(&b.id))
    });
    if let Some(feature) = nearest {
        return at_pose(index, feature.pose, Some(feature.id));
    }
    let nearest_target = index
        .targets_of_class(class)
        .iter()
        .filter_map(|id| index.target(*id))
        .min_by(|a, b| {
            distance_sq(a.position, robot_at)
                .total_cmp(&distance_sq(b.position, robot_at))
                .then(a.id.cmp(&b.id))
        });
    match nearest_target {
        Some(target) => go_to_target(index, target.id),
        None => Err(PlanError::UnknownName {
            kind: NameKind::Class,
            name: shown(class),
            within: None,
            candidates: closest(class, index.classes()),
        }),
    }
}

fn inspect_in_level<S: SceneRead>(
    scene: &S,
    index: &PoseIndex,
    level: NodeId,
    wanted: &str,
    robot_at: [f64; 3],
) -> Result<Terminal> {
    let Some(level_entry) = index.level(level) else {
        return Err(PlanError::UnknownNode { node_id: level });
    };
    // (feature, its pose, name, class, position), read from the level's poses only.
    let mut features = Vec::new();
    for pose in &level_entry.poses {
        for child in scene.children(Scope::Within(*pose)).map_err(scene_error)? {
            let Some(node) = scene.node(child).map_err(scene_error)? else {
                continue;
            };
            if node.layer() == Layer::Feature {
                features.push((node.id, *pose, node.name, node.class, node.position));
            }
        }
    }
    let of_class = features
        .iter()
        .filter(|(_, _, _, class, _)| class == wanted)
        .min_by(|a, b| {
            distance_sq(a.4, robot_at)
                .total_cmp(&distance_sq(b.4, robot_at))
                .then(a.0.cmp(&b.0))
        });
    if let Some((feature, pose, ..)) = of_class {
        return at_pose(index, *pose, Some(*feature));
    }
    let named: Vec<_> = features
        .iter()
        .filter(|(_, _, name, _, _)| name == wanted)
        .collect();
    match named.as_slice() {
        [(feature, pose, ..)] => at_pose(index, *pose, Some(*feature)),
        [] => {
            let target_name = index
                .target(level_entry.target)
                .map_or_else(String::new, |target| target.name.clone());
            let names = features
                .iter()
                .flat_map(|(_, _, name, class, _)| [name.as_str(), class.as_str()]);
            Err(PlanError::UnknownName {
                kind: NameKind::Feature,
                name: shown(wanted),
                within: Some(format!("{} of {target_name}", level_entry.name)),
                candidates: closest(wanted, names),
            })
        }
        many => {
            let pose_name = |pose: NodeId| {
                scene
                    .node(pose)
                    .ok()
                    .flatten()
                    .map_or_else(|| format!("#{pose}"), |node| node.name)
            };
            Err(PlanError::AmbiguousName {
                kind: NameKind::Feature,
                name: shown(wanted),
                candidates: many
                    .iter()
                    .map(|(feature, pose, name, ..)| {
                        format!("{name} seen from {} (#{feature})", pose_name(*pose))
                    })
                    .collect(),
            })
        }
    }
}

/// The poses a route to `terminal` may end at, the same for every planner kind: its pose, else
/// every pose of its level (`GoTo <target>`: the transition level's), by id.
///
/// # Errors
/// [`PlanError::NotPlannable`] for a level without poses (named by its target when it is the
/// target's transition level); [`PlanError::UnknownNode`] for a level not in the index.
pub fn terminal_poses(index: &PoseIndex, terminal: &Terminal) -> Result<Vec<NodeId>> {
    if let Some(pose) = terminal.pose {
        return Ok(vec![pose]);
    }
    let level = index.level(terminal.level).ok_or(PlanError::UnknownNode {
        node_id: terminal.level,
    })?;
    if level.poses.is_empty() {
        return Err(PlanError::NotPlannable {
            node_id: terminal.target,
            reason: NotPlannableReason::TransitionLevelWithoutPoses {
                level: terminal.level,
            },
        });
    }
    Ok(level.poses.clone())
}
