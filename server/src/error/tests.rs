//! Every error the map can be given, and what it answers: the code, and a message that names the
//! field or id at fault. The `position` functions are exhaustive, without `_`: a new variant of
//! [`RpcError`], of the store's or the planner's error, or of [`WireErrorKind`] does not compile
//! until it is numbered there, and then fails the test until it has a sample in `samples`.

mod samples;

use std::collections::BTreeSet;

use prost::Message;

use super::*;
use samples::{in_plan_request, plan_samples, rpc_samples, store_samples, wire_samples};

/// What one error must answer.
struct Sample<E = RpcError> {
    error: E,
    code: Code,
    /// A fragment of the message: the field, id or bound at fault.
    names: &'static str,
    /// The typed failure's reason in the details, if it carries one.
    reason: Option<v1::FailureReason>,
}

fn of<E>(error: E, code: Code, names: &'static str) -> Sample<E> {
    Sample {
        error,
        code,
        names,
        reason: None,
    }
}

fn sample(error: impl Into<RpcError>, code: Code, names: &'static str) -> Sample {
    of(error.into(), code, names)
}

fn plan(
    error: PlanError,
    code: Code,
    names: &'static str,
    reason: v1::FailureReason,
) -> Sample<PlanError> {
    Sample {
        reason: Some(reason),
        ..of(error, code, names)
    }
}

impl<E> Sample<E> {
    /// The sample of the server error that wraps this one.
    fn wrapped(self, wrap: impl FnOnce(E) -> RpcError) -> Sample {
        Sample {
            error: wrap(self.error),
            code: self.code,
            names: self.names,
            reason: self.reason,
        }
    }
}

/// Answers every sample and lists what differs from what it must answer.
fn mismatches(samples: Vec<Sample>) -> Vec<String> {
    let mut wrong = Vec::new();
    for sample in samples {
        let shown = format!("{:?}", sample.error);
        let status = Status::from(sample.error);
        if status.code() != sample.code {
            wrong.push(format!(
                "{shown}: {:?}, not {:?}",
                status.code(),
                sample.code
            ));
        }
        if !status.message().contains(sample.names) {
            wrong.push(format!(
                "{shown}: {:?} does not name {:?}",
                status.message(),
                sample.names
            ));
        }
        let failure = rpc::Status::decode(status.details())
            .ok()
            .and_then(|details| details.details.into_iter().next())
            .and_then(|any| v1::PlanFailure::decode(any.value.as_slice()).ok());
        let reason = failure.as_ref().map(v1::PlanFailure::reason);
        if reason != sample.reason {
            wrong.push(format!(
                "{shown}: failure {reason:?}, not {:?}",
                sample.reason
            ));
        }
        if let Some(failure) = failure
            && failure.message != status.message()
        {
            wrong.push(format!(
                "{shown}: the failure's message differs from the status's"
            ));
        }
    }
    wrong
}

/// The positions of `samples` that `position` gives, and whether they are `0..count`.
fn covers<T>(samples: &[T], position: impl Fn(&T) -> usize, count: usize) -> Result<(), String> {
    let seen: BTreeSet<usize> = samples.iter().map(position).collect();
    let missing: Vec<usize> = (0..count).filter(|at| !seen.contains(at)).collect();
    if missing.is_empty() && seen.len() == count {
        Ok(())
    } else {
        Err(format!(
            "variants without a sample: {missing:?} (seen {seen:?} of {count})"
        ))
    }
}

const RPC_VARIANTS: usize = 21;

fn rpc_position(error: &RpcError) -> usize {
    match error {
        RpcError::Wire { .. } => 0,
        RpcError::Invalid { .. } => 1,
        RpcError::Geometry { .. } => 2,
        RpcError::NameNotFound { .. } => 3,
        RpcError::RevisionNotFound { .. } => 4,
        RpcError::TooManyOps { .. } => 5,
        RpcError::TooManyPoints { .. } => 6,
        RpcError::ObstacleTooLarge { .. } => 7,
        RpcError::TooManyNavigations { .. } => 8,
        RpcError::Timeout { .. } => 9,
        RpcError::ShuttingDown => 10,
        RpcError::Store(_) => 11,
        RpcError::Plan(_) => 12,
        RpcError::Task(_) => 13,
        RpcError::OverLimit { .. } => 14,
        RpcError::OverBudget { .. } => 15,
        RpcError::NavigationIdle { .. } => 16,
        RpcError::WriteTimeout { .. } => 17,
        RpcError::ImportTooLarge { .. } => 18,
        RpcError::Import(_) => 19,
        RpcError::Stream(_) => 20,
    }
}

const WIRE_VARIANTS: usize = 9;

fn wire_position(kind: &WireErrorKind) -> usize {
    match kind {
        WireErrorKind::Missing => 0,
        WireErrorKind::MissingOneOf { .. } => 1,
        WireErrorKind::RequiredWhen { .. } => 2,
        WireErrorKind::NotFinite { .. } => 3,
        WireErrorKind::UnknownValue { .. } => 4,
        WireErrorKind::ZeroId => 5,
        WireErrorKind::InvertedBox { .. } => 6,
        WireErrorKind::AllowedOnlyWhen { .. } => 7,
        WireErrorKind::TooLong { .. } => 8,
    }
}

const STORE_VARIANTS: usize = 31;

fn store_position(error: &StoreError) -> usize {
    match error {
        StoreError::Engine(_) => 0,
        StoreError::Locked { .. } => 1,
        StoreError::Transaction { .. } => 2,
        StoreError::Corrupt { .. } => 3,
        StoreError::Encode { .. } => 4,
        StoreError::SchemaTooNew { .. } => 5,
        StoreError::SchemaOutdated { .. } => 6,
        StoreError::FormatMismatch { .. } => 7,
        StoreError::ReservedId { .. } => 8,
        StoreError::NonFinite { .. } => 9,
        StoreError::Negative { .. } => 10,
        StoreError::ConfidenceOutOfRange { .. } => 11,
        StoreError::EmptyName { .. } => 12,
        StoreError::TooLong { .. } => 13,
        StoreError::MissingParent { .. } => 14,
        StoreError::UnexpectedParent { .. } => 15,
        StoreError::ParentWrongLayer { .. } => 16,
        StoreError::ParentChanged { .. } => 17,
        StoreError::LayerChanged { .. } => 18,
        StoreError::DuplicateSiblingName { .. } => 19,
        StoreError::InvalidTransitionLevel { .. } => 20,
        StoreError::TransitionLevelDeleted { .. } => 21,
        StoreError::DanglingEndpoint { .. } => 22,
        StoreError::SelfLoop { .. } => 23,
        StoreError::RelationNotAllowed { .. } => 24,
        StoreError::NodeHasChildren { .. } => 25,
        StoreError::NodeHasEdges { .. } => 26,
        StoreError::NodeNotFound { .. } => 27,
        StoreError::EdgeNotFound { .. } => 28,
        StoreError::NotTraversable { .. } => 29,
        StoreError::DiskFull { .. } => 30,
    }
}

const PLAN_VARIANTS: usize = 12;

fn plan_position(error: &PlanError) -> usize {
    match error {
        PlanError::EmptyMap => 0,
        PlanError::NonFiniteStart { .. } => 1,
        PlanError::InvalidOption { .. } => 2,
        PlanError::TooFarFromMap { .. } => 3,
        PlanError::Parse(_) => 4,
        PlanError::UnknownName { .. } => 5,
        PlanError::AmbiguousName { .. } => 6,
        PlanError::UnknownNode { .. } => 7,
        PlanError::NotPlannable { .. } => 8,
        PlanError::NoPath { .. } => 9,
        PlanError::Inconsistent { .. } => 10,
        PlanError::Scene { .. } => 11,
    }
}

/// Checks that `samples` cover every variant `position` numbers below `count`, and that each,
/// wrapped as the server error it travels in, answers what it must.
fn check_all<E>(
    samples: Vec<Sample<E>>,
    position: impl Fn(&E) -> usize,
    count: usize,
    wrap: impl Fn(E) -> RpcError,
) {
    covers(&samples, |sample| position(&sample.error), count).expect("a sample of every variant");
    let wrapped = samples.into_iter().map(|sample| sample.wrapped(&wrap));
    let wrong = mismatches(wrapped.collect());
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[tokio::test]
async fn every_error_the_server_answers_has_its_code_and_names_what_is_wrong() {
    check_all(rpc_samples().await, rpc_position, RPC_VARIANTS, |error| {
        error
    });
}

#[test]
fn every_wire_error_is_invalid_argument_naming_the_message_and_field() {
    let position = |error: &WireError| wire_position(&error.kind);
    check_all(wire_samples(), position, WIRE_VARIANTS, in_plan_request);
}

#[test]
fn every_store_error_has_its_code_and_a_damaged_record_is_data_loss() {
    check_all(
        store_samples(),
        store_position,
        STORE_VARIANTS,
        RpcError::Store,
    );
}

#[test]
fn every_plan_error_has_its_code_and_typed_reason() {
    check_all(plan_samples(), plan_position, PLAN_VARIANTS, RpcError::Plan);
}

#[test]
fn a_plan_failure_names_the_request_field_at_fault() {
    let status = Status::from(RpcError::Plan(PlanError::NonFiniteStart { field: "yaw" }));
    let details = rpc::Status::decode(status.details()).expect("a google.rpc.Status");
    let any = details.details.first().expect("one detail");
    assert_eq!(any.type_url, "type.googleapis.com/spade.v1.PlanFailure");
    let failure = v1::PlanFailure::decode(any.value.as_slice()).expect("a PlanFailure");
    assert_eq!(failure.field, "start.yaw_rad");
    assert_eq!(details.code, Code::InvalidArgument as i32);
}
