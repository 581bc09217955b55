//! Every error the map can be given, and what it answers: the code, and a message that names the
//! field or id at fault. The `position` functions are exhaustive, without `_`: a new variant of
//! [`RpcError`], of the store's or the planner's error, or of [`WireErrorKind`] does not compile
//! until it is numbered there, and then fails the test until it has a sample here.

use std::collections::BTreeSet;
use std::time::Duration;

use prost::Message;
use spade_model::{EdgeId, Layer, RelationKind, Scope};
use spade_planner::{Destination, NameKind, NoPathReason, NotPlannableReason};
use spade_storage::Entity;

use super::*;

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

const RPC_VARIANTS: usize = 18;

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

const STORE_VARIANTS: usize = 30;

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

fn wire(field: &str, kind: WireErrorKind) -> WireError {
    WireError::new(field, kind)
}

fn in_plan_request(source: WireError) -> RpcError {
    RpcError::Wire {
        message: "PlanRequest",
        source,
    }
}

/// One error of every kind a request can fail to convert with.
fn wire_samples() -> Vec<Sample<WireError>> {
    let invalid = Code::InvalidArgument;
    vec![
        of(
            wire("start", WireErrorKind::Missing),
            invalid,
            "spade.v1.PlanRequest.start: required",
        ),
        of(
            wire(
                "ops[2]",
                WireErrorKind::MissingOneOf {
                    options: "upsert_node, upsert_edge",
                },
            ),
            invalid,
            "ops[2]: required: one of upsert_node",
        ),
        of(
            wire(
                "symbolic.custom",
                WireErrorKind::RequiredWhen {
                    condition: "kind is CUSTOM",
                },
            ),
            invalid,
            "symbolic.custom: required when kind is CUSTOM",
        ),
        of(
            wire(
                "start.position.x",
                WireErrorKind::NotFinite { value: f64::NAN },
            ),
            invalid,
            "spade.v1.PlanRequest.start.position.x: not finite (NaN)",
        ),
        of(
            wire("planner", WireErrorKind::UnknownValue { value: 42 }),
            invalid,
            "planner: unknown value 42",
        ),
        of(
            wire("scope.within_id", WireErrorKind::ZeroId),
            invalid,
            "scope.within_id: must be > 0",
        ),
        of(
            wire(
                "box.min.y",
                WireErrorKind::InvertedBox {
                    axis: "y",
                    min: 2.0,
                    max: 1.0,
                },
            ),
            invalid,
            "box.min.y: greater than max.y (2 > 1)",
        ),
        of(
            wire(
                "symbolic.custom",
                WireErrorKind::AllowedOnlyWhen {
                    condition: "kind is CUSTOM",
                },
            ),
            invalid,
            "symbolic.custom: must be empty unless kind is CUSTOM",
        ),
        of(
            wire(
                "session",
                WireErrorKind::TooLong {
                    len: 2000,
                    max: 1024,
                },
            ),
            invalid,
            "session: 2000 bytes, at most 1024",
        ),
    ]
}

/// One error of every kind the server refuses a call with itself.
async fn rpc_samples() -> Vec<Sample> {
    let geometry = GeometryError::NotPositive {
        field: "radius_m".to_owned(),
        value: -1.0,
    };
    let cancelled = tokio::spawn(std::future::pending::<()>());
    cancelled.abort();
    let Err(join) = cancelled.await else {
        unreachable!("a pending task ends only by its abort");
    };
    vec![
        sample(
            in_plan_request(wire("goal", WireErrorKind::Missing)),
            Code::InvalidArgument,
            "PlanRequest.goal",
        ),
        sample(
            RpcError::invalid("FindByClassRequest", "limit", "at most 10000, got 20000"),
            Code::InvalidArgument,
            "spade.v1.FindByClassRequest.limit: at most 10000, got 20000",
        ),
        sample(
            RpcError::Geometry {
                message: "ReportObstacleRequest",
                field: "robot_radius_m",
                source: geometry,
            },
            Code::InvalidArgument,
            "spade.v1.ReportObstacleRequest.robot_radius_m: radius_m: must be positive",
        ),
        sample(
            RpcError::node_not_found(NodeId(77)),
            Code::NotFound,
            "node 77",
        ),
        sample(
            RpcError::edge_not_found(EdgeId(78)),
            Code::NotFound,
            "edge 78",
        ),
        sample(
            RpcError::NameNotFound {
                name: "kiosk-9".to_owned(),
                scope: Scope::Within(NodeId(3)),
            },
            Code::NotFound,
            "`kiosk-9` in within:3",
        ),
        sample(
            RpcError::RevisionNotFound { revision: 12 },
            Code::NotFound,
            "revision 12",
        ),
        sample(
            RpcError::TooManyOps {
                count: 11,
                limit: 10,
            },
            Code::ResourceExhausted,
            "ApplyBatchRequest.ops: 11 operations, more than this server's limit of 10",
        ),
        sample(
            RpcError::TooManyPoints {
                message: "ReportObstacleRequest",
                field: "points",
                count: 5,
                limit: 4,
            },
            Code::ResourceExhausted,
            "ReportObstacleRequest.points: 5 points, more than this server's limit of 4",
        ),
        sample(
            RpcError::ObstacleTooLarge {
                message: "ClearRegionRequest",
                field: "region",
                axis: "x",
                extent_m: 40.0,
                limit_m: 30.0,
            },
            Code::ResourceExhausted,
            "ClearRegionRequest.region: 40 m along x, more than this server's limit of 30 m",
        ),
        sample(
            RpcError::TooManyNavigations { limit: 2 },
            Code::ResourceExhausted,
            "2 navigation streams are open, this server's limit (limits.max_navigations)",
        ),
        sample(
            RpcError::OverLimit {
                message: "ReportObstacleRequest",
                field: "robot_radius_m",
                cost: "27000000 voxels".to_owned(),
                limit: "max_obstacle_voxels",
                value: 20_000_000,
            },
            Code::ResourceExhausted,
            "ReportObstacleRequest.robot_radius_m: 27000000 voxels, more than this server's \
             limits.max_obstacle_voxels of 20000000",
        ),
        sample(
            RpcError::OverBudget {
                message: "ApplyBatchRequest",
                bytes: 300,
                budget: 200,
                why: "alone",
            },
            Code::ResourceExhausted,
            "300 bytes do not fit in this server's limits.max_inflight_bytes of 200 alone",
        ),
        sample(
            RpcError::NavigationIdle { idle_ms: 50 },
            Code::ResourceExhausted,
            "for 50 ms, this server's limits.navigation_idle_timeout_ms",
        ),
        sample(
            RpcError::WriteTimeout {
                message: "ApplyBatchRequest",
                limit: Duration::from_millis(7),
            },
            Code::DeadlineExceeded,
            "ApplyBatchRequest: not committed, the deadline of 7ms passed first",
        ),
        Sample {
            reason: Some(v1::FailureReason::Timeout),
            ..sample(
                RpcError::Timeout {
                    limit: Duration::from_millis(5),
                },
                Code::DeadlineExceeded,
                "deadline of 5ms",
            )
        },
        sample(RpcError::ShuttingDown, Code::Unavailable, "shutting down"),
        sample(
            StoreError::NodeNotFound {
                node_id: NodeId(79),
            },
            Code::NotFound,
            "node 79",
        ),
        plan(
            PlanError::EmptyMap,
            Code::FailedPrecondition,
            "no pose",
            v1::FailureReason::MapEmpty,
        )
        .wrapped(RpcError::Plan),
        sample(join, Code::Internal, "the server failed while answering"),
    ]
}

/// One error of every kind the store refuses or fails with, naming the id or field at fault.
fn store_samples() -> Vec<Sample<StoreError>> {
    use Code::{DataLoss, FailedPrecondition, Internal, InvalidArgument, NotFound, Unavailable};
    let (node, other, edge) = (NodeId(7), NodeId(8), EdgeId(9));
    let io = sled::Error::Io(std::io::Error::other("disk gone"));
    vec![
        of(StoreError::Engine(io), Unavailable, "disk gone"),
        of(
            StoreError::Locked {
                path: "/maps/city".into(),
            },
            Unavailable,
            "/maps/city",
        ),
        of(
            StoreError::Transaction {
                reason: "conflict".to_owned(),
            },
            Unavailable,
            "conflict",
        ),
        of(
            StoreError::Corrupt {
                what: "node 7".to_owned(),
                reason: "bad bytes".to_owned(),
            },
            DataLoss,
            "corrupt store: node 7",
        ),
        of(
            StoreError::Encode {
                reason: "too big".to_owned(),
            },
            Internal,
            "too big",
        ),
        of(
            StoreError::SchemaTooNew {
                found: 9,
                supported: 3,
            },
            FailedPrecondition,
            "version 9",
        ),
        of(
            StoreError::SchemaOutdated {
                found: 1,
                current: 3,
            },
            FailedPrecondition,
            "version 1",
        ),
        of(
            StoreError::FormatMismatch {
                found: "le".to_owned(),
                expected: "be".to_owned(),
            },
            FailedPrecondition,
            "\"le\"",
        ),
        of(
            StoreError::ReservedId {
                entity: Entity::Node(NodeId(0)),
            },
            InvalidArgument,
            "node 0",
        ),
        of(
            StoreError::NonFinite {
                entity: Entity::Node(node),
                field: "position[2]".to_owned(),
            },
            InvalidArgument,
            "node 7: field position[2]",
        ),
        of(
            StoreError::Negative {
                edge_id: edge,
                field: "cost",
                value: -1.0,
            },
            InvalidArgument,
            "edge 9: field cost",
        ),
        of(
            StoreError::ConfidenceOutOfRange {
                edge_id: edge,
                value: 2.0,
            },
            InvalidArgument,
            "edge 9: field confidence",
        ),
        of(
            StoreError::EmptyName { node_id: node },
            InvalidArgument,
            "node 7: field name",
        ),
        of(
            StoreError::TooLong {
                entity: Entity::Batch,
                field: "session".to_owned(),
                len: 2000,
                max: 1024,
            },
            InvalidArgument,
            "batch: field session",
        ),
        of(
            StoreError::MissingParent {
                node_id: node,
                parent_id: Some(other),
            },
            InvalidArgument,
            "node 7: field parent names node 8",
        ),
        of(
            StoreError::UnexpectedParent {
                node_id: node,
                parent_id: other,
            },
            InvalidArgument,
            "node 7: field parent is 8",
        ),
        of(
            StoreError::ParentWrongLayer {
                node_id: node,
                layer: Layer::Pose,
                parent_id: other,
                expected: Layer::Level,
                found: Layer::Target,
            },
            InvalidArgument,
            "node 7: field parent 8",
        ),
        of(
            StoreError::ParentChanged {
                node_id: node,
                before: Some(other),
                after: None,
            },
            InvalidArgument,
            "node 7: field parent cannot change",
        ),
        of(
            StoreError::LayerChanged {
                node_id: node,
                before: Layer::Pose,
                after: Layer::Level,
            },
            InvalidArgument,
            "node 7: layer cannot change",
        ),
        of(
            StoreError::DuplicateSiblingName {
                node_id: node,
                name: "pose-0".to_owned(),
                other_id: other,
                scope: Scope::Within(NodeId(2)),
            },
            InvalidArgument,
            "node 7: field name \"pose-0\" is already taken by node 8",
        ),
        of(
            StoreError::InvalidTransitionLevel {
                target_id: node,
                level_id: other,
            },
            InvalidArgument,
            "node 7: field transition_level 8",
        ),
        of(
            StoreError::TransitionLevelDeleted {
                target_id: node,
                level_id: other,
            },
            InvalidArgument,
            "node 8: cannot delete the transition level of target 7",
        ),
        of(
            StoreError::DanglingEndpoint {
                edge_id: edge,
                end: "dst",
                node_id: other,
            },
            InvalidArgument,
            "edge 9: field dst names node 8",
        ),
        of(
            StoreError::SelfLoop {
                edge_id: edge,
                node_id: node,
            },
            InvalidArgument,
            "edge 9",
        ),
        of(
            StoreError::RelationNotAllowed {
                edge_id: edge,
                relation: RelationKind::Traversable,
                src_layer: Layer::Target,
                dst_layer: Layer::Pose,
            },
            InvalidArgument,
            "edge 9: field relation",
        ),
        of(
            StoreError::NodeHasChildren {
                node_id: node,
                child_id: other,
            },
            FailedPrecondition,
            "node 7: cannot delete, node 8",
        ),
        of(
            StoreError::NodeHasEdges {
                node_id: node,
                edge_id: edge,
            },
            FailedPrecondition,
            "node 7: cannot delete, edge 9",
        ),
        of(
            StoreError::NodeNotFound { node_id: node },
            NotFound,
            "node 7 not found",
        ),
        of(
            StoreError::EdgeNotFound { edge_id: edge },
            NotFound,
            "edge 9 not found",
        ),
        of(
            StoreError::NotTraversable {
                edge_id: edge,
                relation: RelationKind::Symbolic,
            },
            FailedPrecondition,
            "edge 9: is a symbolic edge",
        ),
    ]
}

/// One error of every kind a plan fails with, and its typed reason.
fn plan_samples() -> Vec<Sample<PlanError>> {
    use Code::{DataLoss, FailedPrecondition, Internal, InvalidArgument, NotFound};
    use v1::FailureReason as R;
    let Err(parse) = spade_planner::parse_goal("Teleport nowhere") else {
        unreachable!("`Teleport` is no verb of the goal grammar");
    };
    let damaged = StoreError::Corrupt {
        what: "edges of within:3".to_owned(),
        reason: "bad bytes".to_owned(),
    };
    vec![
        plan(
            PlanError::EmptyMap,
            FailedPrecondition,
            "no pose",
            R::MapEmpty,
        ),
        plan(
            PlanError::NonFiniteStart { field: "y" },
            InvalidArgument,
            "start.y",
            R::StartNotLocalizable,
        ),
        plan(
            PlanError::InvalidOption {
                field: "alternatives",
                reason: "at most 8, got 99".to_owned(),
            },
            InvalidArgument,
            "alternatives: at most 8, got 99",
            R::OptionInvalid,
        ),
        plan(
            PlanError::TooFarFromMap {
                distance_m: 1e4,
                max_distance_m: 10.0,
                nearest_pose: NodeId(4),
            },
            FailedPrecondition,
            "nearest pose (#4)",
            R::StartNotLocalizable,
        ),
        plan(
            PlanError::Parse(parse),
            InvalidArgument,
            "column",
            R::GoalInvalid,
        ),
        plan(
            PlanError::UnknownName {
                kind: NameKind::Target,
                name: "kiosk-9".to_owned(),
                within: None,
                candidates: vec!["kiosk-1".to_owned()],
            },
            NotFound,
            "unknown target `kiosk-9`",
            R::GoalUnknown,
        ),
        plan(
            PlanError::AmbiguousName {
                kind: NameKind::Class,
                name: "door".to_owned(),
                candidates: vec!["#3".to_owned(), "#5".to_owned()],
            },
            FailedPrecondition,
            "`door`: it names #3, #5",
            R::GoalAmbiguous,
        ),
        plan(
            PlanError::UnknownNode {
                node_id: NodeId(99),
            },
            NotFound,
            "#99",
            R::GoalUnknown,
        ),
        plan(
            PlanError::NotPlannable {
                node_id: NodeId(5),
                reason: NotPlannableReason::LevelWithoutPoses,
            },
            InvalidArgument,
            "#5: the level has no pose",
            R::GoalInvalid,
        ),
        plan(
            PlanError::NotPlannable {
                node_id: NodeId(5),
                reason: NotPlannableReason::TargetWithoutLevels,
            },
            InvalidArgument,
            "#5: the target has no level",
            R::GoalInvalid,
        ),
        plan(
            PlanError::NotPlannable {
                node_id: NodeId(5),
                reason: NotPlannableReason::TransitionLevelWithoutPoses { level: NodeId(6) },
            },
            InvalidArgument,
            "transition level #6 has no pose",
            R::GoalInvalid,
        ),
        plan(
            PlanError::NoPath {
                from: NodeId(1),
                to: Destination::Pose(NodeId(5)),
                reason: NoPathReason::Disconnected,
            },
            FailedPrecondition,
            "from pose #1 to pose #5: they are in different pieces",
            R::NoValidPath,
        ),
        plan(
            PlanError::NoPath {
                from: NodeId(1),
                to: Destination::Level {
                    level: NodeId(6),
                    target: NodeId(5),
                },
                reason: NoPathReason::Blocked {
                    edges: vec![EdgeId(7)],
                },
            },
            FailedPrecondition,
            "blocked at edge #7",
            R::NoValidPath,
        ),
        plan(
            PlanError::NoPath {
                from: NodeId(1),
                to: Destination::Pose(NodeId(5)),
                reason: NoPathReason::WalkGaveUp {
                    scope: Scope::Global,
                },
            },
            FailedPrecondition,
            "although a route exists",
            R::NoValidPath,
        ),
        plan(
            PlanError::NoPath {
                from: NodeId(1),
                to: Destination::Pose(NodeId(5)),
                reason: NoPathReason::NoSegment { into: NodeId(5) },
            },
            FailedPrecondition,
            "no way into target #5",
            R::NoValidPath,
        ),
        plan(
            PlanError::Inconsistent {
                node_id: NodeId(6),
                reason: "no level".to_owned(),
            },
            Internal,
            "#6: no level",
            R::Internal,
        ),
        plan(
            PlanError::Scene {
                source: Box::new(damaged),
            },
            DataLoss,
            "reading the scene",
            R::Internal,
        ),
        plan(
            PlanError::Scene {
                source: Box::new(std::io::Error::other("gone")),
            },
            Internal,
            "reading the scene",
            R::Internal,
        ),
    ]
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
