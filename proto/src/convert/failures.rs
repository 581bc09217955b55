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
        p::PlanError::Parse(_) | p::PlanError::NotPlannable { .. } => {
            failure.field = "goal".to_owned();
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
        p::PlanError::NoPath { .. } => R::NoValidPath,
        p::PlanError::Inconsistent { .. } | p::PlanError::Scene { .. } => R::Internal,
    };
    failure.reason = reason.into();
    failure
}

/// The wire name of the planner's start field (`x` is `position.x`, `yaw` is `yaw_rad`).
fn wire_start_field(field: &str) -> String {
    match field {
        "yaw" => "yaw_rad".to_owned(),
        axis => format!("position.{axis}"),
    }
}
