//! What the index needs of the map's nodes, as plain data ([`PoseIndexParts`]): read from a
//! scene once, and archived with rkyv so that a store can keep a copy.

use std::collections::BTreeMap;

use rkyv::{Archive, Deserialize, Serialize};
use spade_model::read::SceneRead;
use spade_model::{AttrValue, LayerFields, Node, NodeId};

use super::{DEFAULT_TRANSITION_POSE_NAME, TRANSITION_POSE_ATTRIBUTE};
use crate::{Result, scene_error};

/// What [`PoseIndex`](crate::PoseIndex) needs of the map's nodes, as plain data: read from a scene by
/// [`PoseIndexParts::from_scene`] and turned into the index by [`PoseIndex::from_parts`](crate::PoseIndex::from_parts).
/// Reading it is what costs at 1M nodes (every node decoded); it archives with rkyv, so a store
/// can keep a copy stamped with the revision it reflects and a process can skip the read.
///
/// Each list is in the scene's node order (by id). Bump [`POSE_INDEX_PARTS_VERSION`] whenever
/// a field changes, so that an archive of the old layout is never read as the new one.
#[derive(Archive, Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
pub struct PoseIndexParts {
    /// Every Target node.
    pub targets: Vec<TargetPart>,
    /// Every Level node.
    pub levels: Vec<LevelPart>,
    /// Every Pose node.
    pub poses: Vec<PosePart>,
    /// Every Feature node that has a parent pose, grouped by class (sorted by class): a city
    /// has several features per pose, and one class string per group rather than per feature
    /// keeps the archive small and its reading free of a string allocation per feature.
    pub features: Vec<FeatureClassPart>,
}

/// The layout version of [`PoseIndexParts`]: part of the name a stored copy is kept under.
pub const POSE_INDEX_PARTS_VERSION: u32 = 2;

/// What the index keeps of a Target node.
#[derive(Archive, Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct TargetPart {
    /// Target id.
    pub id: NodeId,
    /// Name.
    pub name: String,
    /// Semantic class.
    pub class: String,
    /// Position, metres, map frame.
    pub position: [f64; 3],
    /// The designated transition level (`LayerFields::Target::transition_level`).
    pub transition_level: Option<NodeId>,
}

/// What the index keeps of a Level node.
#[derive(Archive, Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct LevelPart {
    /// Level id.
    pub id: NodeId,
    /// Its target (the node's parent).
    pub target: Option<NodeId>,
    /// Name.
    pub name: String,
    /// Level index (0 = ground).
    pub index: i32,
    /// Position, metres, map frame.
    pub position: [f64; 3],
    /// The pose its [`TRANSITION_POSE_ATTRIBUTE`] designates, if that is a non-negative `Int`.
    pub designated_pose: Option<NodeId>,
}

/// What the index keeps of a Pose node.
#[derive(Archive, Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct PosePart {
    /// Pose id.
    pub id: NodeId,
    /// Its level (the node's parent).
    pub level: Option<NodeId>,
    /// Position, metres, map frame.
    pub position: [f64; 3],
    /// Heading, radians.
    pub yaw_rad: f64,
    /// Whether it is named [`DEFAULT_TRANSITION_POSE_NAME`].
    pub default_name: bool,
}

/// The Feature nodes of one semantic class, in the scene's node order.
#[derive(Archive, Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct FeatureClassPart {
    /// Semantic class.
    pub class: String,
    /// Its features.
    pub features: Vec<FeaturePart>,
}

/// What the index keeps of a Feature node (its class is its group's).
#[derive(Archive, Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct FeaturePart {
    /// Feature id.
    pub id: NodeId,
    /// The pose that observes it (its parent).
    pub pose: NodeId,
    /// Position, metres, map frame.
    pub position: [f64; 3],
}

impl PoseIndexParts {
    /// Reads every node of `scene` once and keeps what the index needs.
    ///
    /// # Errors
    /// [`PlanError::Scene`](crate::PlanError::Scene) if the scene cannot be read.
    pub fn from_scene<S: SceneRead>(scene: &S) -> Result<PoseIndexParts> {
        let mut parts = PoseIndexParts::default();
        let mut features: BTreeMap<String, Vec<FeaturePart>> = BTreeMap::new();
        scene
            .for_each_node(&mut |node| match &node.fields {
                LayerFields::Target {
                    transition_level, ..
                } => parts.targets.push(TargetPart {
                    id: node.id,
                    name: node.name.clone(),
                    class: node.class.clone(),
                    position: node.position,
                    transition_level: *transition_level,
                }),
                LayerFields::Level { index } => parts.levels.push(LevelPart {
                    id: node.id,
                    target: node.parent,
                    name: node.name.clone(),
                    index: *index,
                    position: node.position,
                    designated_pose: designated_pose(node),
                }),
                LayerFields::Pose { yaw_rad } => parts.poses.push(PosePart {
                    id: node.id,
                    level: node.parent,
                    position: node.position,
                    yaw_rad: *yaw_rad,
                    default_name: node.name == DEFAULT_TRANSITION_POSE_NAME,
                }),
                LayerFields::Feature => {
                    let Some(pose) = node.parent else {
                        return;
                    };
                    let feature = FeaturePart {
                        id: node.id,
                        pose,
                        position: node.position,
                    };
                    match features.get_mut(node.class.as_str()) {
                        Some(group) => group.push(feature),
                        None => {
                            features.insert(node.class.clone(), vec![feature]);
                        }
                    }
                }
            })
            .map_err(scene_error)?;
        parts.features = features
            .into_iter()
            .map(|(class, features)| FeatureClassPart { class, features })
            .collect();
        Ok(parts)
    }
}

/// The pose a level's [`TRANSITION_POSE_ATTRIBUTE`] designates.
fn designated_pose(node: &Node) -> Option<NodeId> {
    match node.attributes.get(TRANSITION_POSE_ATTRIBUTE) {
        Some(AttrValue::Int(id)) => u64::try_from(*id).ok().map(NodeId),
        Some(
            AttrValue::Bool(_) | AttrValue::Float(_) | AttrValue::Text(_) | AttrValue::Vector(_),
        )
        | None => None,
    }
}
