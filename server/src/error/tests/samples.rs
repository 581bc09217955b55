//! The samples of the variant walk: one error of every variant, with the code it must answer
//! and the names its message must hold.

use std::time::Duration;

use spade_model::{EdgeId, Layer, RelationKind, Scope};
use spade_planner::{Destination, NameKind, NoPathReason, NotPlannableReason};
use spade_storage::Entity;

use super::*;

fn wire(field: &str, kind: WireErrorKind) -> WireError {
    WireError::new(field, kind)
}

pub(super) fn in_plan_request(source: WireError) -> RpcError {
    RpcError::Wire {
        message: "PlanRequest",
        source,
    }
}

/// One error of every kind a request can fail to convert with.
pub(super) fn wire_samples() -> Vec<Sample<WireError>> {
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
pub(super) async fn rpc_samples() -> Vec<Sample> {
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
            RpcError::ImportTooLarge {
                received: 2_000,
                limit: 1_024,
            },
            Code::ResourceExhausted,
            "ImportChunk.data: more than 1024 bytes (limits.max_import_bytes",
        ),
        sample(
            RpcError::Import(spade_interop::ImportError::Json {
                path: String::from("nodes[3].id"),
                line: 1,
                column: 912,
                message: String::from("invalid type: floating point"),
            }),
            Code::InvalidArgument,
            "at nodes[3].id (line 1, column 912)",
        ),
        sample(
            RpcError::Import(spade_interop::ImportError::Conflict(String::from(
                "a node 7 named \"B\" in global",
            ))),
            Code::FailedPrecondition,
            "already holds a node 7 named",
        ),
        sample(
            RpcError::Stream(Status::cancelled("the client went away")),
            Code::Cancelled,
            "request stream failed: the client went away",
        ),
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
pub(super) fn store_samples() -> Vec<Sample<StoreError>> {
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
        of(
            StoreError::DiskFull {
                path: std::path::PathBuf::from("/srv/spade"),
                free_bytes: 1_000,
                reserve_bytes: 67_108_864,
                batch_bytes: 300,
            },
            Code::ResourceExhausted,
            "limits.min_free_disk_bytes",
        ),
    ]
}

/// One error of every kind a plan fails with, and its typed reason.
pub(super) fn plan_samples() -> Vec<Sample<PlanError>> {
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
