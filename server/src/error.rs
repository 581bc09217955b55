//! The server's errors: [`ServerError`], what serving can fail at, and [`RpcError`], what a call
//! answers instead of its response, with the one map from it to a gRPC status.
//!
//! Every handler returns [`RpcError`] with `?`; `From<RpcError> for Status` decides the code, the
//! message and the typed details (a `spade.v1.PlanFailure` for planning failures). Its matches,
//! and those over the errors it wraps, have no `_` arm, so that a new variant of any of them must
//! be given its status deliberately. The protos' comments list what this map produces per rpc.

use std::time::Duration;

use prost::Message;
use spade_geometry::GeometryError;
use spade_model::{EdgeId, NodeId, Scope};
use spade_planner::PlanError;
use spade_proto::convert::{WireErrorKind, plan_failure, shown};
use spade_proto::{WireError, WireResult, rpc, v1};
use spade_storage::Error as StoreError;
use tonic::{Code, Status};

/// What serving can fail at.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The configuration is unusable.
    #[error("config: {reason}")]
    Config {
        /// What is wrong, naming the field.
        reason: String,
    },
    /// The listener could not be bound.
    #[error("cannot listen")]
    Bind(#[source] std::io::Error),
    /// The store could not be opened, migrated, read or flushed.
    #[error("store")]
    Store(#[from] StoreError),
    /// The planner's index of the map could not be built.
    #[error("building the planner's index")]
    Index(#[from] PlanError),
    /// Server reflection could not be set up from the descriptors.
    #[error("server reflection")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The transport failed.
    #[error("transport")]
    Transport(#[from] tonic::transport::Error),
    /// A blocking task of the server failed.
    #[error("a server task failed")]
    Task(#[from] tokio::task::JoinError),
}

/// The server's result type.
pub type Result<T, E = ServerError> = std::result::Result<T, E>;

/// What a call answers instead of its response. Each message names the request message and field
/// (`spade.v1.PlanRequest.start.position.x: not finite (NaN)`) or the id at fault.
#[derive(Debug, thiserror::Error)]
pub(crate) enum RpcError {
    /// A request that does not convert (the wire crate's error): INVALID_ARGUMENT.
    #[error("spade.v1.{message}.{source}")]
    Wire {
        /// The request message, `PlanRequest`.
        message: &'static str,
        /// The field and what is wrong with it.
        source: WireError,
    },
    /// A request field out of the bounds the server sets: INVALID_ARGUMENT.
    #[error("spade.v1.{message}.{field}: {reason}")]
    Invalid {
        /// The request message.
        message: &'static str,
        /// The field's path in it.
        field: String,
        /// The bound it breaks and the value given.
        reason: String,
    },
    /// A shape the geometric layer refuses (a robot radius, an obstacle): INVALID_ARGUMENT.
    #[error("spade.v1.{message}.{field}: {source}")]
    Geometry {
        /// The request message.
        message: &'static str,
        /// The field.
        field: &'static str,
        /// What the geometric layer said.
        source: GeometryError,
    },
    /// No child of the scope has the name: NOT_FOUND. The message shows at most a prefix of it.
    #[error("no node named `{}` in {scope}", shown(name))]
    NameNotFound {
        /// The name asked for.
        name: String,
        /// Where it was looked up.
        scope: Scope,
    },
    /// A revision that is not in the store (0, or after the current one): NOT_FOUND.
    #[error("no revision {revision} in the store")]
    RevisionNotFound {
        /// The revision asked for.
        revision: u64,
    },
    /// A batch of more operations than the server takes: RESOURCE_EXHAUSTED.
    #[error(
        "spade.v1.ApplyBatchRequest.ops: {count} operations, more than this server's limit of \
         {limit} per batch (limits.max_batch_ops); split the batch"
    )]
    TooManyOps {
        /// Operations in the batch.
        count: usize,
        /// [`crate::Limits::max_batch_ops`].
        limit: usize,
    },
    /// A point cloud of more points than the server takes: RESOURCE_EXHAUSTED.
    #[error(
        "spade.v1.{message}.{field}: {count} points, more than this server's limit of {limit} \
         (limits.max_points_per_report)"
    )]
    TooManyPoints {
        /// The request message.
        message: &'static str,
        /// The field.
        field: &'static str,
        /// Points in the cloud.
        count: usize,
        /// [`crate::Limits::max_points_per_report`].
        limit: usize,
    },
    /// An obstacle or region larger than the server takes: RESOURCE_EXHAUSTED.
    #[error(
        "spade.v1.{message}.{field}: {extent_m} m along {axis}, more than this server's limit \
         of {limit_m} m (limits.max_obstacle_extent_m): report it in parts"
    )]
    ObstacleTooLarge {
        /// The request message.
        message: &'static str,
        /// The field.
        field: &'static str,
        /// `x`, `y` or `z`.
        axis: &'static str,
        /// Its extent along that axis, metres.
        extent_m: f64,
        /// [`crate::Limits::max_obstacle_extent_m`].
        limit_m: f64,
    },
    /// Every navigation slot is taken: RESOURCE_EXHAUSTED.
    #[error(
        "{limit} navigation streams are open, this server's limit (limits.max_navigations): close \
         one first"
    )]
    TooManyNavigations {
        /// [`crate::Limits::max_navigations`].
        limit: usize,
    },
    /// A request that would cost more than a limit of the server allows (voxels, Yen's work,
    /// radius results, nodes scanned): RESOURCE_EXHAUSTED, naming the limit and its value.
    #[error(
        "spade.v1.{message}.{field}: {cost}, more than this server's limits.{limit} of {value}"
    )]
    OverLimit {
        /// The request message.
        message: &'static str,
        /// The field the cost follows from.
        field: &'static str,
        /// What the request would cost, in the limit's unit (`20250000 voxels`).
        cost: String,
        /// The limit's name in [`crate::Limits`].
        limit: &'static str,
        /// Its value.
        value: u64,
    },
    /// A request that does not fit in the memory budget for requests in flight, alone or
    /// before its deadline: RESOURCE_EXHAUSTED, naming the budget.
    #[error(
        "spade.v1.{message}: {bytes} bytes do not fit in this server's limits.max_inflight_bytes \
         of {budget} {why}"
    )]
    OverBudget {
        /// The request message.
        message: &'static str,
        /// Its encoded size.
        bytes: usize,
        /// [`crate::Limits::max_inflight_bytes`].
        budget: usize,
        /// `alone`, or `before the deadline with the requests in flight`.
        why: &'static str,
    },
    /// A navigation stream whose client sent nothing for too long: RESOURCE_EXHAUSTED.
    #[error(
        "no message on this navigation stream for {idle_ms} ms, this server's \
         limits.navigation_idle_timeout_ms: the stream is closed and its slot freed"
    )]
    NavigationIdle {
        /// [`crate::Limits::navigation_idle_timeout_ms`].
        idle_ms: u64,
    },
    /// A write whose deadline passed before it was committed: DEADLINE_EXCEEDED; nothing was
    /// written.
    #[error("spade.v1.{message}: not committed, the deadline of {limit:?} passed first")]
    WriteTimeout {
        /// The request message.
        message: &'static str,
        /// The deadline.
        limit: Duration,
    },
    /// A plan that did not finish within the call's deadline: DEADLINE_EXCEEDED, with a
    /// `PlanFailure` of reason TIMEOUT.
    #[error("the plan did not finish within the deadline of {limit:?}")]
    Timeout {
        /// The deadline.
        limit: Duration,
    },
    /// A file to import larger than the server takes: RESOURCE_EXHAUSTED.
    #[error(
        "spade.v1.ImportChunk.data: more than {limit} bytes (limits.max_import_bytes; {received} \
         received so far): nothing was written"
    )]
    ImportTooLarge {
        /// Bytes received when the limit was passed.
        received: u64,
        /// [`crate::Limits::max_import_bytes`].
        limit: u64,
    },
    /// A file that could not be imported ([`import_code`]); nothing was written.
    #[error("spade.v1.ImportChunk.data: {0}")]
    Import(spade_interop::ImportError),
    /// The client's stream failed: its status, as the transport gave it.
    #[error("the request stream failed: {}", .0.message())]
    Stream(Status),
    /// The server is shutting down (a navigation stream ends): UNAVAILABLE.
    #[error("the server is shutting down")]
    ShuttingDown,
    /// The store refused or failed: its code ([`store_code`]).
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Planning failed: its code ([`plan_code`]), with the typed `PlanFailure`.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// A blocking task did not finish (it panicked, or the runtime is shutting down): INTERNAL.
    #[error("the server failed while answering: {0}")]
    Task(#[from] tokio::task::JoinError),
}

impl RpcError {
    /// A node asked for by id that does not exist: the store's
    /// [`NodeNotFound`](StoreError::NodeNotFound), NOT_FOUND.
    pub(crate) fn node_not_found(node_id: NodeId) -> RpcError {
        RpcError::Store(StoreError::NodeNotFound { node_id })
    }

    /// An edge asked for by id that does not exist: the store's
    /// [`EdgeNotFound`](StoreError::EdgeNotFound), NOT_FOUND.
    pub(crate) fn edge_not_found(edge_id: EdgeId) -> RpcError {
        RpcError::Store(StoreError::EdgeNotFound { edge_id })
    }

    /// [`RpcError::Invalid`].
    pub(crate) fn invalid(
        message: &'static str,
        field: impl Into<String>,
        reason: impl std::fmt::Display,
    ) -> RpcError {
        RpcError::Invalid {
            message,
            field: field.into(),
            reason: reason.to_string(),
        }
    }
}

/// The request message a conversion error is in.
pub(crate) trait InRequest<T> {
    /// The error as [`RpcError::Wire`] of `message`.
    fn in_request(self, message: &'static str) -> Result<T, RpcError>;
}

impl<T> InRequest<T> for WireResult<T> {
    fn in_request(self, message: &'static str) -> Result<T, RpcError> {
        self.map_err(|source| RpcError::Wire { message, source })
    }
}

impl From<RpcError> for Status {
    fn from(error: RpcError) -> Status {
        let (code, failure) = match &error {
            RpcError::Wire { source, .. } => (wire_code(&source.kind), None),
            RpcError::Invalid { .. } | RpcError::Geometry { .. } => (Code::InvalidArgument, None),
            RpcError::NameNotFound { .. } | RpcError::RevisionNotFound { .. } => {
                (Code::NotFound, None)
            }
            RpcError::TooManyOps { .. }
            | RpcError::TooManyPoints { .. }
            | RpcError::ObstacleTooLarge { .. }
            | RpcError::TooManyNavigations { .. }
            | RpcError::OverLimit { .. }
            | RpcError::OverBudget { .. }
            | RpcError::NavigationIdle { .. }
            | RpcError::ImportTooLarge { .. } => (Code::ResourceExhausted, None),
            RpcError::Import(import) => (import_code(import), None),
            RpcError::Stream(status) => (status.code(), None),
            RpcError::WriteTimeout { .. } => (Code::DeadlineExceeded, None),
            RpcError::Timeout { .. } => {
                let failure = v1::PlanFailure {
                    reason: v1::FailureReason::Timeout.into(),
                    message: error.to_string(),
                    ..v1::PlanFailure::default()
                };
                (Code::DeadlineExceeded, Some(failure))
            }
            RpcError::ShuttingDown => (Code::Unavailable, None),
            RpcError::Store(store) => (store_code(store), None),
            RpcError::Plan(plan) => (plan_code(plan), Some(plan_failure(plan))),
            RpcError::Task(_) => (Code::Internal, None),
        };
        if is_server_failure(&error, code) {
            tracing::error!(error = %error, ?code, "a call failed");
        }
        match failure {
            Some(failure) => with_failure(code, failure),
            None => Status::new(code, error.to_string()),
        }
    }
}

/// Whether the error is the server's failure rather than the client's doing: logged once here
/// (the client only sees the status).
fn is_server_failure(error: &RpcError, code: Code) -> bool {
    match code {
        Code::Internal | Code::DataLoss => true,
        Code::Unavailable => !matches!(error, RpcError::ShuttingDown),
        Code::Ok
        | Code::Cancelled
        | Code::Unknown
        | Code::InvalidArgument
        | Code::DeadlineExceeded
        | Code::NotFound
        | Code::AlreadyExists
        | Code::PermissionDenied
        | Code::ResourceExhausted
        | Code::FailedPrecondition
        | Code::Aborted
        | Code::OutOfRange
        | Code::Unimplemented
        | Code::Unauthenticated => false,
    }
}

/// A request that does not convert is the client's to fix, whatever is wrong with it.
fn wire_code(kind: &WireErrorKind) -> Code {
    match kind {
        WireErrorKind::Missing
        | WireErrorKind::MissingOneOf { .. }
        | WireErrorKind::RequiredWhen { .. }
        | WireErrorKind::AllowedOnlyWhen { .. }
        | WireErrorKind::TooLong { .. }
        | WireErrorKind::NotFinite { .. }
        | WireErrorKind::UnknownValue { .. }
        | WireErrorKind::ZeroId
        | WireErrorKind::InvertedBox { .. } => Code::InvalidArgument,
    }
}

/// An import's errors: a malformed file INVALID_ARGUMENT, a conflict with the store
/// FAILED_PRECONDITION, a file that stopped short CANCELLED, the store's own by [`store_code`].
pub(crate) fn import_code(error: &spade_interop::ImportError) -> Code {
    use spade_interop::ImportError;
    match error {
        ImportError::Json { .. }
        | ImportError::Graph { .. }
        | ImportError::Version { .. }
        | ImportError::Binary => Code::InvalidArgument,
        ImportError::Conflict(_) => Code::FailedPrecondition,
        ImportError::Io(_) => Code::Cancelled,
        ImportError::Store(store) => store_code(store),
    }
}

/// The store's errors: bad input is INVALID_ARGUMENT (naming the id and field), missing things
/// NOT_FOUND, a state that forbids the operation FAILED_PRECONDITION, a damaged record DATA_LOSS,
/// the disk's and the engine's failures UNAVAILABLE (they may pass: the call may succeed later),
/// a value this build cannot encode INTERNAL (a bug).
///
/// `Engine` wraps every sled error: the corruption sled detects is DATA_LOSS
/// ([`StoreError::is_data_loss`]), the rest (its I/O failures) UNAVAILABLE.
pub(crate) fn store_code(error: &StoreError) -> Code {
    match error {
        StoreError::Engine(_) if error.is_data_loss() => Code::DataLoss,
        StoreError::Engine(_) | StoreError::Transaction { .. } | StoreError::Locked { .. } => {
            Code::Unavailable
        }
        StoreError::Corrupt { .. } => Code::DataLoss,
        StoreError::DiskFull { .. } => Code::ResourceExhausted,
        StoreError::Encode { .. } => Code::Internal,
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
    }
}

/// The planner's errors: a request the client must fix INVALID_ARGUMENT, a goal naming nothing
/// NOT_FOUND, a map or robot state that does not allow the plan FAILED_PRECONDITION, an
/// inconsistent map INTERNAL, a failed read of the store the store's code.
pub(crate) fn plan_code(error: &PlanError) -> Code {
    match error {
        PlanError::NonFiniteStart { .. }
        | PlanError::InvalidOption { .. }
        | PlanError::Parse(_)
        | PlanError::NotPlannable { .. } => Code::InvalidArgument,
        PlanError::UnknownName { .. } | PlanError::UnknownNode { .. } => Code::NotFound,
        PlanError::EmptyMap
        | PlanError::TooFarFromMap { .. }
        | PlanError::AmbiguousName { .. }
        | PlanError::NoPath { .. } => Code::FailedPrecondition,
        PlanError::Inconsistent { .. } => Code::Internal,
        PlanError::Scene { source } => source
            .downcast_ref::<StoreError>()
            .map_or(Code::Internal, store_code),
    }
}

/// A status whose details (`grpc-status-details-bin`) are a `google.rpc.Status` whose one detail
/// is `failure`; its message is the failure's.
fn with_failure(code: Code, failure: v1::PlanFailure) -> Status {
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

#[cfg(test)]
mod tests;
