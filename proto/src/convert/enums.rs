//! Enum fields: layers, task modes, traversal and inspection statuses, planner kinds.

use spade_model as m;
use spade_planner as p;

use super::{WireError, WireResult, enum_value};
use crate::v1;

/// A layer; UNSPECIFIED is refused.
pub fn layer_from_wire(layer: i32, path: &str) -> WireResult<m::Layer> {
    match enum_value::<v1::Layer>(layer, path)? {
        v1::Layer::Unspecified => Err(WireError::missing(path)),
        v1::Layer::Target => Ok(m::Layer::Target),
        v1::Layer::Level => Ok(m::Layer::Level),
        v1::Layer::Pose => Ok(m::Layer::Pose),
        v1::Layer::Feature => Ok(m::Layer::Feature),
    }
}

/// A wire layer.
pub fn layer_to_wire(layer: m::Layer) -> v1::Layer {
    match layer {
        m::Layer::Target => v1::Layer::Target,
        m::Layer::Level => v1::Layer::Level,
        m::Layer::Pose => v1::Layer::Pose,
        m::Layer::Feature => v1::Layer::Feature,
    }
}

/// A task mode; UNSPECIFIED is refused.
pub fn mode_from_wire(mode: i32, path: &str) -> WireResult<m::TaskMode> {
    match enum_value::<v1::TaskMode>(mode, path)? {
        v1::TaskMode::Unspecified => Err(WireError::missing(path)),
        v1::TaskMode::PathFinding => Ok(m::TaskMode::PathFinding),
        v1::TaskMode::AnomalyDetection => Ok(m::TaskMode::AnomalyDetection),
        v1::TaskMode::SceneUnderstanding => Ok(m::TaskMode::SceneUnderstanding),
    }
}

/// A wire task mode.
pub fn mode_to_wire(mode: m::TaskMode) -> v1::TaskMode {
    match mode {
        m::TaskMode::PathFinding => v1::TaskMode::PathFinding,
        m::TaskMode::AnomalyDetection => v1::TaskMode::AnomalyDetection,
        m::TaskMode::SceneUnderstanding => v1::TaskMode::SceneUnderstanding,
    }
}

/// A traversal status; UNSPECIFIED reads as `unspecified`.
pub fn status_from_wire(
    status: i32,
    path: &str,
    unspecified: Option<m::TraversalStatus>,
) -> WireResult<m::TraversalStatus> {
    match enum_value::<v1::TraversalStatus>(status, path)? {
        v1::TraversalStatus::Unspecified => unspecified.ok_or_else(|| WireError::missing(path)),
        v1::TraversalStatus::Traversable => Ok(m::TraversalStatus::Traversable),
        v1::TraversalStatus::Blocked => Ok(m::TraversalStatus::Blocked),
        v1::TraversalStatus::Unknown => Ok(m::TraversalStatus::Unknown),
    }
}

pub(super) fn status_to_wire(status: &m::TraversalStatus) -> v1::TraversalStatus {
    match status {
        m::TraversalStatus::Traversable => v1::TraversalStatus::Traversable,
        m::TraversalStatus::Blocked => v1::TraversalStatus::Blocked,
        m::TraversalStatus::Unknown => v1::TraversalStatus::Unknown,
    }
}

pub(super) fn inspection_from_wire(status: i32, path: &str) -> WireResult<m::InspectionStatus> {
    match enum_value::<v1::InspectionStatus>(status, path)? {
        v1::InspectionStatus::Unspecified | v1::InspectionStatus::Pending => {
            Ok(m::InspectionStatus::Pending)
        }
        v1::InspectionStatus::InProgress => Ok(m::InspectionStatus::InProgress),
        v1::InspectionStatus::Inspected => Ok(m::InspectionStatus::Inspected),
    }
}

pub(super) fn inspection_to_wire(status: m::InspectionStatus) -> v1::InspectionStatus {
    match status {
        m::InspectionStatus::Pending => v1::InspectionStatus::Pending,
        m::InspectionStatus::InProgress => v1::InspectionStatus::InProgress,
        m::InspectionStatus::Inspected => v1::InspectionStatus::Inspected,
    }
}

/// A planner kind; UNSPECIFIED is spade.
pub fn planner_from_wire(kind: i32, path: &str) -> WireResult<p::PlannerKind> {
    match enum_value::<v1::PlannerKind>(kind, path)? {
        v1::PlannerKind::Unspecified | v1::PlannerKind::Spade => Ok(p::PlannerKind::Spade),
        v1::PlannerKind::Paper => Ok(p::PlannerKind::Paper),
        v1::PlannerKind::Flat => Ok(p::PlannerKind::Flat),
        v1::PlannerKind::FlatSubsampled => Ok(p::PlannerKind::FlatSubsampled),
    }
}

/// A wire planner kind.
pub fn planner_to_wire(kind: p::PlannerKind) -> v1::PlannerKind {
    match kind {
        p::PlannerKind::Spade => v1::PlannerKind::Spade,
        p::PlannerKind::Paper => v1::PlannerKind::Paper,
        p::PlannerKind::Flat => v1::PlannerKind::Flat,
        p::PlannerKind::FlatSubsampled => v1::PlannerKind::FlatSubsampled,
    }
}
