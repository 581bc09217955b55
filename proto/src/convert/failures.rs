//! A planning error as the typed `spade.v1.PlanFailure` a robot can act on. The gRPC code it
//! answers with is the server's choice.

use spade_planner as p;

use crate::v1;

/// The typed failure of a planning error: its reason, message, and the field, candidates or
/// distance it names.
pub fn plan_failure(error: &p::PlanError) -> v1::PlanFailure {
    use v1::FailureReason as R;
    let mut failure = v1::PlanFailure {
        message: error.to_string(),
        ..v1::PlanFailure::default()
    };
    let reason = match error {
        p::PlanError::EmptyMap => R::MapEmpty,
        p::PlanError::NonFiniteStart { field } => {
            failure.field = format!("start.{}", wire_start_field(field));
            R::StartNotLocalizable
        }
        p::PlanError::InvalidOption { field, .. } => {
            failure.field = (*field).to_owned();
            R::OptionInvalid
        }
        p::PlanError::TooFarFromMap { distance_m, .. } => {
            failure.field = "start".to_owned();
            failure.distance_m = *distance_m;
            R::StartNotLocalizable
        }
        p::PlanError::Parse(_) => {
            failure.field = "goal".to_owned();
            R::GoalInvalid
        }
        p::PlanError::NotPlannable { node_id, .. } => {
            failure.field = "goal".to_owned();
            failure.node_id = node_id.0;
            R::GoalInvalid
        }
        p::PlanError::UnknownName { candidates, .. } => {
            failure.field = "goal".to_owned();
            failure.candidates = candidates.clone();
            R::GoalUnknown
        }
        p::PlanError::UnknownNode { .. } => {
            failure.field = "goal".to_owned();
            R::GoalUnknown
        }
        p::PlanError::AmbiguousName { candidates, .. } => {
            failure.field = "goal".to_owned();
            failure.candidates = candidates.clone();
            R::GoalAmbiguous
        }
        p::PlanError::NoPath { from, reason, .. } => {
            failure.node_id = from.0;
            failure.no_path_reason = no_path_reason_to_wire(reason).into();
            if let p::NoPathReason::Blocked { edges } = reason {
                failure.blocked_edge_ids = edges.iter().map(|edge| edge.0).collect();
            }
            R::NoValidPath
        }
        p::PlanError::Inconsistent { .. } | p::PlanError::Scene { .. } => R::Internal,
    };
    failure.reason = reason.into();
    failure
}

/// The wire reason of a missing route.
fn no_path_reason_to_wire(reason: &p::NoPathReason) -> v1::NoPathReason {
    match reason {
        p::NoPathReason::Disconnected => v1::NoPathReason::Disconnected,
        p::NoPathReason::Blocked { .. } => v1::NoPathReason::Blocked,
        p::NoPathReason::WalkGaveUp { .. } => v1::NoPathReason::WalkGaveUp,
        p::NoPathReason::NoSegment { .. } => v1::NoPathReason::NoSegment,
    }
}

/// The wire name of the planner's start field (`x` is `position.x`, `yaw` is `yaw_rad`).
fn wire_start_field(field: &str) -> String {
    match field {
        "yaw" => "yaw_rad".to_owned(),
        axis => format!("position.{axis}"),
    }
}

/// A wire map warning.
pub fn map_warning_to_wire(warning: &p::MapWarning) -> v1::MapWarning {
    use v1::MapWarningKind as K;
    let (kind, node_id, other_id, pieces) = match warning {
        p::MapWarning::LevelInPieces {
            level,
            target,
            pieces,
        } => (
            K::LevelInPieces,
            level.0,
            target.0,
            u32::try_from(*pieces).unwrap_or(u32::MAX),
        ),
        p::MapWarning::LevelWithoutPoses { level, target } => {
            (K::LevelWithoutPoses, level.0, target.0, 0)
        }
        p::MapWarning::TargetWithoutPoses { target } => (K::TargetWithoutPoses, target.0, 0, 0),
        p::MapWarning::CrossingWithoutTargetEdge { a, b } => {
            (K::CrossingWithoutTargetEdge, a.0, b.0, 0)
        }
    };
    v1::MapWarning {
        kind: kind.into(),
        node_id,
        other_id,
        pieces,
        message: warning.to_string(),
    }
}
