//! Wire -> model conversions (`spade_proto::convert`): protobuf messages built from generated
//! fields (oneofs unset, enum values out of range, zero ids, non-finite and inverted
//! coordinates, empty `custom` kinds), encoded with prost, then corrupted (bit flips,
//! truncations, splices) before they are decoded and converted, as a server receives them.
//!
//! Each case asserts: bytes that do not decode are a `prost::DecodeError`; a message that does
//! not convert is a `WireError` naming a field under the request's path; one that converts
//! reads back the same through model -> wire -> model.

use proptest::prelude::*;
use prost::Message;
use spade_fuzz::{Corruption, DEFAULT_CASES, cases, coordinate, corrupted, corruption, run, text};
use spade_proto::convert::{
    aabb_from_wire, edge_from_wire, edge_to_wire, node_from_wire, node_to_wire,
    obstruction_from_wire, robot_pose_from_wire, scope_from_wire, scope_to_wire,
};
use spade_proto::v1;
use spade_proto::{WireError, WireResult};

fn enum_value() -> impl Strategy<Value = i32> {
    prop_oneof![8 => 0i32..6, 1 => any::<i32>()]
}

fn id() -> impl Strategy<Value = u64> {
    prop_oneof![8 => 0u64..20, 1 => any::<u64>()]
}

fn vec3() -> impl Strategy<Value = v1::Vec3> {
    (coordinate(), coordinate(), coordinate()).prop_map(|(x, y, z)| v1::Vec3 { x, y, z })
}

fn attr_value() -> BoxedStrategy<v1::AttrValue> {
    use v1::attr_value::Value;
    let value = prop_oneof![
        any::<bool>().prop_map(Value::BoolValue),
        any::<i64>().prop_map(Value::IntValue),
        coordinate().prop_map(Value::FloatValue),
        text().prop_map(Value::TextValue),
        proptest::collection::vec(coordinate(), 0..4)
            .prop_map(|values| Value::VectorValue(v1::DoubleList { values })),
    ];
    proptest::option::weighted(0.9, value)
        .prop_map(|value| v1::AttrValue { value })
        .boxed()
}

fn node() -> BoxedStrategy<v1::Node> {
    use v1::node::Fields;
    let fields = prop_oneof![
        (enum_value(), id()).prop_map(|(inspection, transition_level_id)| Fields::Target(
            v1::TargetFields {
                inspection,
                transition_level_id
            }
        )),
        any::<i32>().prop_map(|index| Fields::Level(v1::LevelFields { index })),
        coordinate().prop_map(|yaw_rad| Fields::Pose(v1::PoseFields { yaw_rad })),
        Just(Fields::Feature(v1::FeatureFields {})),
    ];
    (
        (id(), id(), text(), text()),
        proptest::option::weighted(0.9, vec3()),
        proptest::collection::hash_map(text(), attr_value(), 0..3),
        proptest::option::weighted(0.9, fields),
    )
        .prop_map(
            |((id, parent_id, name, semantic_class), position, attributes, fields)| v1::Node {
                id,
                parent_id,
                name,
                semantic_class,
                position,
                attributes,
                fields,
            },
        )
        .boxed()
}

fn edge() -> BoxedStrategy<v1::Edge> {
    use v1::edge::Relation;
    let relation = prop_oneof![
        (enum_value(), prop_oneof![Just(String::new()), text()])
            .prop_map(|(kind, custom)| Relation::Symbolic(v1::Symbolic { kind, custom })),
        (coordinate(), enum_value())
            .prop_map(|(cost, status)| Relation::Traversable(v1::Traversable { cost, status })),
        (coordinate(), coordinate()).prop_map(|(confidence, distance_m)| {
            Relation::Observational(v1::Observational {
                confidence,
                distance_m,
            })
        }),
    ];
    (id(), id(), id(), proptest::option::weighted(0.9, relation))
        .prop_map(|(id, src_id, dst_id, relation)| v1::Edge {
            id,
            src_id,
            dst_id,
            relation,
            ..Default::default()
        })
        .boxed()
}

fn batch() -> BoxedStrategy<v1::ApplyBatchRequest> {
    use v1::batch_op::Op;
    let op = prop_oneof![
        4 => node().prop_map(Op::UpsertNode),
        4 => edge().prop_map(Op::UpsertEdge),
        1 => id().prop_map(Op::DeleteNodeId),
        1 => id().prop_map(Op::DeleteNodeCascadeId),
        1 => id().prop_map(Op::DeleteEdgeId),
    ];
    (
        text(),
        text(),
        proptest::collection::vec(proptest::option::weighted(0.95, op), 0..6),
    )
        .prop_map(|(session, reason, ops)| v1::ApplyBatchRequest {
            session,
            reason,
            ops: ops.into_iter().map(|op| v1::BatchOp { op }).collect(),
        })
        .boxed()
}

fn aabb() -> BoxedStrategy<v1::Aabb> {
    (
        proptest::option::weighted(0.9, vec3()),
        proptest::option::weighted(0.9, vec3()),
    )
        .prop_map(|(min, max)| v1::Aabb { min, max })
        .boxed()
}

fn obstruction() -> BoxedStrategy<v1::ObstructionReport> {
    use v1::obstruction_report::Obstruction;
    let obstruction = prop_oneof![
        aabb().prop_map(Obstruction::Box),
        proptest::collection::vec(vec3(), 0..8)
            .prop_map(|points| Obstruction::Points(v1::PointCloud { points })),
        id().prop_map(Obstruction::EdgeId),
    ];
    proptest::option::weighted(0.9, obstruction)
        .prop_map(|obstruction| v1::ObstructionReport { obstruction })
        .boxed()
}

fn scope() -> BoxedStrategy<v1::Scope> {
    use v1::scope::Scope;
    let scope = prop_oneof![
        Just(Scope::GlobalGraph(v1::Global {})),
        id().prop_map(Scope::WithinId),
        (id(), id()).prop_map(|(a_id, b_id)| Scope::Between(v1::Between { a_id, b_id })),
    ];
    proptest::option::weighted(0.9, scope)
        .prop_map(|scope| v1::Scope { scope })
        .boxed()
}

/// One message of each kind a request carries that has a conversion.
#[derive(Debug, Clone)]
enum Wire {
    Batch(v1::ApplyBatchRequest),
    Obstruction(v1::ObstructionReport),
    Pose(v1::RobotPose),
    Box(v1::Aabb),
    Scope(v1::Scope),
}

fn wire() -> BoxedStrategy<Wire> {
    prop_oneof![
        6 => batch().prop_map(Wire::Batch),
        2 => obstruction().prop_map(Wire::Obstruction),
        1 => (proptest::option::weighted(0.9, vec3()), coordinate())
            .prop_map(|(position, yaw_rad)| Wire::Pose(v1::RobotPose { position, yaw_rad })),
        1 => aabb().prop_map(Wire::Box),
        1 => scope().prop_map(Wire::Scope),
    ]
    .boxed()
}

/// A refusal names a field under `path`.
fn check_refusal<T>(result: &WireResult<T>, path: &str) -> Result<(), TestCaseError> {
    if let Err(WireError { field, kind }) = result {
        prop_assert!(
            field.starts_with(path),
            "{field}: {kind} is not under {path}"
        );
    }
    Ok(())
}

/// Debug text compares NaN equal to NaN, which a round trip of a NaN position must.
fn same<T: std::fmt::Debug>(a: &T, b: &T) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

fn convert_batch(request: &v1::ApplyBatchRequest) -> Result<(), TestCaseError> {
    use v1::batch_op::Op;
    for (index, op) in request.ops.iter().enumerate() {
        let path = format!("ops[{index}]");
        match &op.op {
            Some(Op::UpsertNode(node)) => {
                let path = format!("{path}.upsert_node");
                let result = node_from_wire(node, &path);
                check_refusal(&result, &path)?;
                if let Ok(model) = result {
                    let back = node_from_wire(&node_to_wire(&model), &path);
                    prop_assert!(same(&back, &Ok(model)), "{back:?}");
                }
            }
            Some(Op::UpsertEdge(edge)) => {
                let path = format!("{path}.upsert_edge");
                let result = edge_from_wire(edge, &path);
                check_refusal(&result, &path)?;
                if let Ok(model) = result {
                    let back = edge_from_wire(&edge_to_wire(&model), &path);
                    prop_assert!(same(&back, &Ok(model)), "{back:?}");
                }
            }
            Some(Op::DeleteNodeId(_) | Op::DeleteNodeCascadeId(_) | Op::DeleteEdgeId(_)) | None => {
            }
        }
    }
    Ok(())
}

fn convert(message: &Wire, corruption: &Corruption) -> Result<(), TestCaseError> {
    // Decoding answers a prost::DecodeError or a message; only a message goes on.
    fn decode<M: Message + Default>(message: &M, corruption: &Corruption) -> Option<M> {
        M::decode(corrupted(&message.encode_to_vec(), corruption).as_slice()).ok()
    }
    match message {
        Wire::Batch(request) => {
            if let Some(request) = decode(request, corruption) {
                convert_batch(&request)?;
            }
        }
        Wire::Obstruction(report) => {
            if let Some(report) = decode(report, corruption) {
                check_refusal(&obstruction_from_wire(&report, "report"), "report")?;
            }
        }
        Wire::Pose(pose) => {
            if let Some(pose) = decode(pose, corruption) {
                check_refusal(&robot_pose_from_wire(&Some(pose), "start"), "start")?;
            }
        }
        Wire::Box(aabb) => {
            if let Some(aabb) = decode(aabb, corruption) {
                let result = aabb_from_wire(&Some(aabb), "box");
                check_refusal(&result, "box")?;
                if let Ok((min, max)) = result {
                    prop_assert!((0..3).all(|axis| min[axis] <= max[axis]));
                    prop_assert!(min.iter().chain(&max).all(|value| value.is_finite()));
                }
            }
        }
        Wire::Scope(scope) => {
            if let Some(scope) = decode(scope, corruption) {
                let result = scope_from_wire(&Some(scope), "scope");
                check_refusal(&result, "scope")?;
                if let Ok(model) = result {
                    let back = scope_from_wire(&Some(scope_to_wire(model)), "scope");
                    prop_assert_eq!(back, Ok(model));
                }
            }
        }
    }
    Ok(())
}

#[test]
fn wire_conversions_refuse_with_a_field_path() {
    run(
        "wire",
        cases(DEFAULT_CASES),
        (wire(), corruption()),
        |(message, corruption)| convert(&message, &corruption),
    );
}
