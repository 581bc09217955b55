//! Errors as gRPC statuses. Each mapping is exhaustive, without a `_` arm, so that a new error
//! variant must be given its status deliberately.

use prost::Message;
use spade_planner::PlanError;
use spade_proto::convert::{WireError, plan_failure};
use spade_proto::{rpc, v1};
use spade_storage::Error as StoreError;
use tonic::{Code, Status};

/// A request that does not convert: INVALID_ARGUMENT naming the message and field
/// (`spade.v1.PlanRequest.start.position.x: not finite (NaN)`).
pub(crate) fn wire(message: &str, error: WireError) -> Status {
    Status::invalid_argument(format!("spade.v1.{message}.{error}"))
}

/// A request field out of bounds.
pub(crate) fn invalid(message: &str, field: &str, reason: impl std::fmt::Display) -> Status {
    Status::invalid_argument(format!("spade.v1.{message}.{field}: {reason}"))
}

/// The store's errors: bad input is INVALID_ARGUMENT (naming the id and field), missing things
/// NOT_FOUND, a state that forbids the operation FAILED_PRECONDITION, the disk's and the
/// engine's failures INTERNAL or UNAVAILABLE.
pub(crate) fn store(error: StoreError) -> Status {
    let code = match &error {
        StoreError::Engine(_)
        | StoreError::Transaction { .. }
        | StoreError::Corrupt { .. }
        | StoreError::Encode { .. } => Code::Internal,
        StoreError::Locked { .. } => Code::Unavailable,
        StoreError::SchemaTooNew { .. }
        | StoreError::SchemaOutdated { .. }
        | StoreError::FormatMismatch { .. } => Code::FailedPrecondition,
        StoreError::ReservedId { .. }
        | StoreError::NonFinite { .. }
        | StoreError::Negative { .. }
        | StoreError::ConfidenceOutOfRange { .. }
        | StoreError::EmptyName { .. }
        | StoreError::TooLong { .. }
        | StoreError::MissingParent { .. }
        | StoreError::UnexpectedParent { .. }
        | StoreError::ParentWrongLayer { .. }
        | StoreError::ParentChanged { .. }
        | StoreError::LayerChanged { .. }
        | StoreError::DuplicateSiblingName { .. }
        | StoreError::InvalidTransitionLevel { .. }
        | StoreError::TransitionLevelDeleted { .. }
        | StoreError::DanglingEndpoint { .. }
        | StoreError::SelfLoop { .. }
        | StoreError::RelationNotAllowed { .. } => Code::InvalidArgument,
        StoreError::NodeHasChildren { .. }
        | StoreError::NodeHasEdges { .. }
        | StoreError::NotTraversable { .. } => Code::FailedPrecondition,
        StoreError::NodeNotFound { .. } | StoreError::EdgeNotFound { .. } => Code::NotFound,
    };
    if code == Code::Internal {
        tracing::error!(error = %error, "store failure");
    }
    Status::new(code, error.to_string())
}

/// A planning error: its code, its message, and a `google.rpc.Status` in the details whose one
/// detail is the typed [`v1::PlanFailure`].
pub(crate) fn plan(error: &PlanError) -> Status {
    let (code, failure) = plan_failure(error);
    if code == Code::Internal {
        tracing::error!(error = %error, "planning failure");
    }
    with_failure(code, failure)
}

/// A status whose details carry `failure`.
pub(crate) fn with_failure(code: Code, failure: v1::PlanFailure) -> Status {
    let message = failure.message.clone();
    let details = rpc::Status {
        code: code as i32,
        message: message.clone(),
        details: vec![prost_types::Any {
            type_url: "type.googleapis.com/spade.v1.PlanFailure".to_owned(),
            value: failure.encode_to_vec(),
        }],
    };
    Status::with_details(code, message, details.encode_to_vec().into())
}

/// A blocking task that did not finish (it panicked or the runtime is shutting down).
pub(crate) fn join(error: tokio::task::JoinError) -> Status {
    tracing::error!(error = %error, "a blocking task failed");
    Status::internal(format!("the server failed while answering: {error}"))
}
