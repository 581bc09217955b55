//! Wire <-> model conversions. Wire to model is fallible and names the field at fault with its
//! full path from the request (`ops[3].upsert_node.fields`); model to wire always succeeds.
//!
//! Only what the wire cannot express is checked here (a missing `oneof`, an enum value out of
//! range, a field that must be set); the model's own rules (finite positions, costs >= 0,
//! relations allowed between layers) are the store's and the planner's to check, so that there is
//! one place each rule lives.

/// A wire message that does not convert: the field's path and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct WireError {
    /// The field's path from the request message (`start.position`, `ops[2].upsert_edge`).
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

/// The result of a conversion.
pub type WireResult<T> = Result<T, WireError>;

impl WireError {
    /// The error of `field`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> WireError {
        WireError {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// A required field (or `oneof`) that is not set.
    pub fn missing(field: impl Into<String>) -> WireError {
        WireError::new(field, "required")
    }
}

/// `path.field` (or `field` at the root).
pub fn join(path: &str, field: &str) -> String {
    if path.is_empty() {
        field.to_owned()
    } else {
        format!("{path}.{field}")
    }
}

#[cfg(feature = "model")]
pub use model::*;

#[cfg(feature = "model")]
mod model {
    use std::collections::BTreeMap;

    use spade_model as m;
    use spade_navigation as nav;
    use spade_planner as p;

    use super::{WireError, WireResult, join};
    use crate::v1;

    fn required<'a, T>(value: &'a Option<T>, path: &str, field: &str) -> WireResult<&'a T> {
        value
            .as_ref()
            .ok_or_else(|| WireError::missing(join(path, field)))
    }

    fn finite(value: f64, path: &str) -> WireResult<f64> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(WireError::new(path, format!("not finite ({value})")))
        }
    }

    /// A node id: 0 means none.
    pub fn optional_id(id: u64) -> Option<m::NodeId> {
        (id != 0).then_some(m::NodeId(id))
    }

    /// An enum field's value, by its generated `TryFrom<i32>`, refusing UNSPECIFIED (0) unless
    /// `unspecified` gives its default.
    fn enum_value<E: TryFrom<i32>>(value: i32, path: &str) -> WireResult<E> {
        E::try_from(value).map_err(|_| WireError::new(path, format!("unknown value {value}")))
    }

    // ---- geometry ---------------------------------------------------------------------------

    /// A point, metres; every coordinate must be finite.
    pub fn point_from_wire(point: &v1::Vec3, path: &str) -> WireResult<[f64; 3]> {
        Ok([
            finite(point.x, &join(path, "x"))?,
            finite(point.y, &join(path, "y"))?,
            finite(point.z, &join(path, "z"))?,
        ])
    }

    /// A required point field.
    pub fn required_point(point: &Option<v1::Vec3>, path: &str) -> WireResult<[f64; 3]> {
        point_from_wire(required(point, "", path)?, path)
    }

    /// The position of a node as given: not checked for finiteness here (the store's
    /// validation names `position[i]` and refuses the batch as a whole).
    fn position_from_wire(point: &Option<v1::Vec3>, path: &str) -> WireResult<[f64; 3]> {
        let point = required(point, path, "position")?;
        Ok([point.x, point.y, point.z])
    }

    /// A wire point.
    pub fn point_to_wire(point: [f64; 3]) -> v1::Vec3 {
        let [x, y, z] = point;
        v1::Vec3 { x, y, z }
    }

    /// A robot pose as the planner takes it: `[x, y, z, yaw]`.
    pub fn robot_pose_from_wire(pose: &Option<v1::RobotPose>, path: &str) -> WireResult<[f64; 4]> {
        let pose = required(pose, "", path)?;
        let [x, y, z] = required_point(&pose.position, &join(path, "position"))?;
        let yaw = finite(pose.yaw_rad, &join(path, "yaw_rad"))?;
        Ok([x, y, z, yaw])
    }

    /// An axis-aligned box: finite corners, min <= max on every axis.
    pub fn aabb_from_wire(aabb: &Option<v1::Aabb>, path: &str) -> WireResult<([f64; 3], [f64; 3])> {
        let aabb = required(aabb, "", path)?;
        let min = required_point(&aabb.min, &join(path, "min"))?;
        let max = required_point(&aabb.max, &join(path, "max"))?;
        for (axis, name) in ["x", "y", "z"].iter().enumerate() {
            if min[axis] > max[axis] {
                return Err(WireError::new(
                    join(path, &format!("min.{name}")),
                    format!("greater than max.{name} ({} > {})", min[axis], max[axis]),
                ));
            }
        }
        Ok((min, max))
    }

    /// A point cloud.
    pub fn points_from_wire(cloud: &v1::PointCloud, path: &str) -> WireResult<Vec<[f64; 3]>> {
        cloud
            .points
            .iter()
            .enumerate()
            .map(|(index, point)| point_from_wire(point, &format!("{path}.points[{index}]")))
            .collect()
    }

    // ---- enums ------------------------------------------------------------------------------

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

    fn status_to_wire(status: &m::TraversalStatus) -> v1::TraversalStatus {
        match status {
            m::TraversalStatus::Traversable => v1::TraversalStatus::Traversable,
            m::TraversalStatus::Blocked => v1::TraversalStatus::Blocked,
            m::TraversalStatus::Unknown => v1::TraversalStatus::Unknown,
        }
    }

    fn inspection_from_wire(status: i32, path: &str) -> WireResult<m::InspectionStatus> {
        match enum_value::<v1::InspectionStatus>(status, path)? {
            v1::InspectionStatus::Unspecified | v1::InspectionStatus::Pending => {
                Ok(m::InspectionStatus::Pending)
            }
            v1::InspectionStatus::InProgress => Ok(m::InspectionStatus::InProgress),
            v1::InspectionStatus::Inspected => Ok(m::InspectionStatus::Inspected),
        }
    }

    fn inspection_to_wire(status: m::InspectionStatus) -> v1::InspectionStatus {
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
            v1::PlannerKind::Flat => Ok(p::PlannerKind::Flat),
            v1::PlannerKind::FlatSubsampled => Ok(p::PlannerKind::FlatSubsampled),
        }
    }

    /// A wire planner kind.
    pub fn planner_to_wire(kind: p::PlannerKind) -> v1::PlannerKind {
        match kind {
            p::PlannerKind::Spade => v1::PlannerKind::Spade,
            p::PlannerKind::Flat => v1::PlannerKind::Flat,
            p::PlannerKind::FlatSubsampled => v1::PlannerKind::FlatSubsampled,
        }
    }

    // ---- scope ------------------------------------------------------------------------------

    /// A scope; required.
    pub fn scope_from_wire(scope: &Option<v1::Scope>, path: &str) -> WireResult<m::Scope> {
        let scope = required(scope, "", path)?;
        let Some(inner) = &scope.scope else {
            return Err(WireError::missing(path));
        };
        let id = |id: u64, field: &str| {
            optional_id(id).ok_or_else(|| WireError::new(join(path, field), "must be > 0"))
        };
        match inner {
            v1::scope::Scope::GlobalGraph(_) => Ok(m::Scope::Global),
            v1::scope::Scope::WithinId(node) => Ok(m::Scope::Within(id(*node, "within_id")?)),
            v1::scope::Scope::Between(between) => Ok(m::Scope::between(
                id(between.a_id, "between.a_id")?,
                id(between.b_id, "between.b_id")?,
            )),
        }
    }

    /// A wire scope.
    pub fn scope_to_wire(scope: m::Scope) -> v1::Scope {
        let inner = match scope {
            m::Scope::Global => v1::scope::Scope::GlobalGraph(v1::Global {}),
            m::Scope::Within(node) => v1::scope::Scope::WithinId(node.0),
            m::Scope::Between(a, b) => v1::scope::Scope::Between(v1::Between {
                a_id: a.0,
                b_id: b.0,
            }),
        };
        v1::Scope { scope: Some(inner) }
    }

    // ---- nodes and edges --------------------------------------------------------------------

    fn attr_from_wire(value: &v1::AttrValue, path: &str) -> WireResult<m::AttrValue> {
        let Some(value) = &value.value else {
            return Err(WireError::missing(path));
        };
        Ok(match value {
            v1::attr_value::Value::BoolValue(flag) => m::AttrValue::Bool(*flag),
            v1::attr_value::Value::IntValue(int) => m::AttrValue::Int(*int),
            v1::attr_value::Value::FloatValue(real) => m::AttrValue::Float(*real),
            v1::attr_value::Value::TextValue(text) => m::AttrValue::Text(text.clone()),
            v1::attr_value::Value::VectorValue(list) => m::AttrValue::Vector(list.values.clone()),
        })
    }

    fn attr_to_wire(value: &m::AttrValue) -> v1::AttrValue {
        let value = match value {
            m::AttrValue::Bool(flag) => v1::attr_value::Value::BoolValue(*flag),
            m::AttrValue::Int(int) => v1::attr_value::Value::IntValue(*int),
            m::AttrValue::Float(real) => v1::attr_value::Value::FloatValue(*real),
            m::AttrValue::Text(text) => v1::attr_value::Value::TextValue(text.clone()),
            m::AttrValue::Vector(values) => v1::attr_value::Value::VectorValue(v1::DoubleList {
                values: values.clone(),
            }),
        };
        v1::AttrValue { value: Some(value) }
    }

    /// A node. Its values are the store's to validate; only the wire's shape is checked.
    pub fn node_from_wire(node: &v1::Node, path: &str) -> WireResult<m::Node> {
        let Some(fields) = &node.fields else {
            return Err(WireError::new(
                join(path, "fields"),
                "required: one of target, level, pose, feature",
            ));
        };
        let fields = match fields {
            v1::node::Fields::Target(target) => m::LayerFields::Target {
                inspection: inspection_from_wire(
                    target.inspection,
                    &join(path, "target.inspection"),
                )?,
                transition_level: optional_id(target.transition_level_id),
            },
            v1::node::Fields::Level(level) => m::LayerFields::Level { index: level.index },
            v1::node::Fields::Pose(pose) => m::LayerFields::Pose {
                yaw_rad: pose.yaw_rad,
            },
            v1::node::Fields::Feature(_) => m::LayerFields::Feature,
        };
        let mut attributes = BTreeMap::new();
        for (key, value) in &node.attributes {
            let value = attr_from_wire(value, &format!("{path}.attributes[{key:?}]"))?;
            attributes.insert(key.clone(), value);
        }
        Ok(m::Node {
            id: m::NodeId(node.id),
            parent: optional_id(node.parent_id),
            name: node.name.clone(),
            class: node.semantic_class.clone(),
            position: position_from_wire(&node.position, path)?,
            fields,
            attributes,
        })
    }

    /// A wire node.
    pub fn node_to_wire(node: &m::Node) -> v1::Node {
        let fields = match &node.fields {
            m::LayerFields::Target {
                inspection,
                transition_level,
            } => v1::node::Fields::Target(v1::TargetFields {
                inspection: inspection_to_wire(*inspection).into(),
                transition_level_id: transition_level.map_or(0, |level| level.0),
            }),
            m::LayerFields::Level { index } => {
                v1::node::Fields::Level(v1::LevelFields { index: *index })
            }
            m::LayerFields::Pose { yaw_rad } => {
                v1::node::Fields::Pose(v1::PoseFields { yaw_rad: *yaw_rad })
            }
            m::LayerFields::Feature => v1::node::Fields::Feature(v1::FeatureFields {}),
        };
        v1::Node {
            id: node.id.0,
            parent_id: node.parent.map_or(0, |parent| parent.0),
            name: node.name.clone(),
            semantic_class: node.class.clone(),
            position: Some(point_to_wire(node.position)),
            fields: Some(fields),
            attributes: node
                .attributes
                .iter()
                .map(|(key, value)| (key.clone(), attr_to_wire(value)))
                .collect(),
        }
    }

    fn symbolic_from_wire(symbolic: &v1::Symbolic, path: &str) -> WireResult<m::SymbolicKind> {
        let kind_path = join(path, "kind");
        let kind = match enum_value::<v1::SymbolicKind>(symbolic.kind, &kind_path)? {
            v1::SymbolicKind::Unspecified => return Err(WireError::missing(kind_path)),
            v1::SymbolicKind::ParentChild => m::SymbolicKind::ParentChild,
            v1::SymbolicKind::PartOf => m::SymbolicKind::PartOf,
            v1::SymbolicKind::SameClass => m::SymbolicKind::SameClass,
            v1::SymbolicKind::Adjacent => m::SymbolicKind::Adjacent,
            v1::SymbolicKind::Custom => {
                if symbolic.custom.is_empty() {
                    return Err(WireError::new(
                        join(path, "custom"),
                        "required when kind is SYMBOLIC_KIND_CUSTOM",
                    ));
                }
                m::SymbolicKind::Custom(symbolic.custom.clone())
            }
        };
        Ok(kind)
    }

    fn symbolic_to_wire(kind: &m::SymbolicKind) -> v1::Symbolic {
        let (kind, custom) = match kind {
            m::SymbolicKind::ParentChild => (v1::SymbolicKind::ParentChild, String::new()),
            m::SymbolicKind::PartOf => (v1::SymbolicKind::PartOf, String::new()),
            m::SymbolicKind::SameClass => (v1::SymbolicKind::SameClass, String::new()),
            m::SymbolicKind::Adjacent => (v1::SymbolicKind::Adjacent, String::new()),
            m::SymbolicKind::Custom(name) => (v1::SymbolicKind::Custom, name.clone()),
        };
        v1::Symbolic {
            kind: kind.into(),
            custom,
        }
    }

    /// An edge. Its values are the store's to validate; only the wire's shape is checked.
    pub fn edge_from_wire(edge: &v1::Edge, path: &str) -> WireResult<m::Edge> {
        let Some(relation) = &edge.relation else {
            return Err(WireError::new(
                join(path, "relation"),
                "required: one of symbolic, traversable, observational",
            ));
        };
        let relation = match relation {
            v1::edge::Relation::Symbolic(symbolic) => m::Relation::Symbolic {
                kind: symbolic_from_wire(symbolic, &join(path, "symbolic"))?,
            },
            v1::edge::Relation::Traversable(traversable) => m::Relation::Traversable {
                cost: traversable.cost,
                status: status_from_wire(
                    traversable.status,
                    &join(path, "traversable.status"),
                    Some(m::TraversalStatus::Traversable),
                )?,
            },
            v1::edge::Relation::Observational(observational) => m::Relation::Observational {
                confidence: observational.confidence,
                distance: observational.distance_m,
            },
        };
        Ok(m::Edge::new(
            m::EdgeId(edge.id),
            m::NodeId(edge.src_id),
            m::NodeId(edge.dst_id),
            relation,
        ))
    }

    /// A wire edge.
    pub fn edge_to_wire(edge: &m::Edge) -> v1::Edge {
        let relation = match &edge.relation {
            m::Relation::Symbolic { kind } => v1::edge::Relation::Symbolic(symbolic_to_wire(kind)),
            m::Relation::Traversable { cost, status } => {
                v1::edge::Relation::Traversable(v1::Traversable {
                    cost: *cost,
                    status: status_to_wire(status).into(),
                })
            }
            m::Relation::Observational {
                confidence,
                distance,
            } => v1::edge::Relation::Observational(v1::Observational {
                confidence: *confidence,
                distance_m: *distance,
            }),
        };
        v1::Edge {
            id: edge.id.0,
            src_id: edge.src.0,
            dst_id: edge.dst.0,
            relation: Some(relation),
        }
    }

    // ---- routes -----------------------------------------------------------------------------

    /// A wire route pose.
    pub fn route_pose_to_wire(pose: &p::RoutePose) -> v1::RoutePose {
        v1::RoutePose {
            pose_id: pose.pose.0,
            level_id: pose.level.0,
            target_id: pose.target.0,
            position: Some(point_to_wire(pose.position)),
            via_edge_id: pose.via_edge.map_or(0, |edge| edge.0),
            edge_cost_m: pose.edge_cost_m,
        }
    }

    /// A wire segment.
    pub fn segment_to_wire(segment: &p::Segment) -> v1::Segment {
        v1::Segment {
            from_target_id: segment.from_target.0,
            to_target_id: segment.to_target.0,
            level_ids: segment.levels.iter().map(|level| level.0).collect(),
            poses: segment.poses.iter().map(route_pose_to_wire).collect(),
        }
    }

    /// A wire global route.
    pub fn global_route_to_wire(targets: &[m::NodeId], cost_m: f64) -> v1::GlobalRoute {
        v1::GlobalRoute {
            target_ids: targets.iter().map(|target| target.0).collect(),
            cost_m,
        }
    }

    /// A wire route.
    pub fn route_to_wire(route: &p::Route) -> v1::Route {
        let touched = route.touched();
        v1::Route {
            planner: planner_to_wire(route.planner).into(),
            start_pose_id: route.start.pose.0,
            start_level_id: route.start.level.0,
            start_target_id: route.start.target.0,
            terminal_target_id: route.terminal.target.0,
            terminal_level_id: route.terminal.level.0,
            terminal_pose_id: route.terminal.pose.map_or(0, |pose| pose.0),
            global_route: Some(global_route_to_wire(&route.targets, route.global_cost_m)),
            alternatives: route
                .alternatives
                .iter()
                .map(|alternative| global_route_to_wire(&alternative.targets, alternative.cost_m))
                .collect(),
            segments: route.segments.iter().map(segment_to_wire).collect(),
            cost_m: route.cost_m,
            stats: Some(v1::PlanStats {
                graphs_loaded: touched.graphs_loaded,
                nodes_settled: touched.nodes_settled,
                edges_relaxed: touched.edges_relaxed,
                edges_exposed: touched.edges_exposed,
                micros: touched.micros,
            }),
        }
    }

    // ---- failures ---------------------------------------------------------------------------

    /// The typed failure of a planning error, and the gRPC code it goes with.
    pub fn plan_failure(error: &p::PlanError) -> (tonic::Code, v1::PlanFailure) {
        use v1::FailureReason as R;
        let mut failure = v1::PlanFailure {
            message: error.to_string(),
            ..v1::PlanFailure::default()
        };
        let (code, reason) = match error {
            p::PlanError::EmptyMap => (tonic::Code::FailedPrecondition, R::MapEmpty),
            p::PlanError::NonFiniteStart { field } => {
                failure.field = format!("start.{}", wire_start_field(field));
                (tonic::Code::InvalidArgument, R::StartNotLocalizable)
            }
            p::PlanError::InvalidOption { field, .. } => {
                failure.field = (*field).to_owned();
                (tonic::Code::InvalidArgument, R::OptionInvalid)
            }
            p::PlanError::TooFarFromMap { distance_m, .. } => {
                failure.field = "start".to_owned();
                failure.distance_m = *distance_m;
                (tonic::Code::FailedPrecondition, R::StartNotLocalizable)
            }
            p::PlanError::Parse(_) => {
                failure.field = "goal".to_owned();
                (tonic::Code::InvalidArgument, R::GoalInvalid)
            }
            p::PlanError::UnknownName { candidates, .. } => {
                failure.field = "goal".to_owned();
                failure.candidates = candidates.clone();
                (tonic::Code::NotFound, R::GoalUnknown)
            }
            p::PlanError::UnknownNode { .. } => {
                failure.field = "goal".to_owned();
                (tonic::Code::NotFound, R::GoalUnknown)
            }
            p::PlanError::AmbiguousName { candidates, .. } => {
                failure.field = "goal".to_owned();
                failure.candidates = candidates.clone();
                (tonic::Code::FailedPrecondition, R::GoalAmbiguous)
            }
            p::PlanError::NotPlannable { .. } => {
                failure.field = "goal".to_owned();
                (tonic::Code::InvalidArgument, R::GoalInvalid)
            }
            p::PlanError::NoPath { .. } => (tonic::Code::FailedPrecondition, R::NoValidPath),
            p::PlanError::Inconsistent { .. } | p::PlanError::Scene { .. } => {
                (tonic::Code::Internal, R::Internal)
            }
        };
        failure.reason = reason.into();
        (code, failure)
    }

    /// The wire name of the planner's start field (`x` is `position.x`, `yaw` is `yaw_rad`).
    fn wire_start_field(field: &str) -> String {
        match field {
            "yaw" => "yaw_rad".to_owned(),
            axis => format!("position.{axis}"),
        }
    }

    // ---- navigation -------------------------------------------------------------------------

    /// A wire navigation event.
    pub fn event_to_wire(event: &nav::Event) -> v1::NavigationEvent {
        let mut wire = v1::NavigationEvent {
            step: event.step,
            edges_exposed: event.edges_exposed,
            micros: event.micros,
            ..v1::NavigationEvent::default()
        };
        let kind = match &event.kind {
            nav::EventKind::Plan {
                from_target,
                to_target,
            } => {
                wire.from_target_id = from_target.0;
                wire.to_target_id = to_target.0;
                v1::EventKind::Plan
            }
            nav::EventKind::GeometricDetour { edge_id, length_m } => {
                wire.pose_edge_id = edge_id.0;
                wire.detour_length_m = *length_m;
                v1::EventKind::GeometricDetour
            }
            nav::EventKind::LocalReplan { blocked_edge } => {
                wire.pose_edge_id = blocked_edge.0;
                v1::EventKind::LocalReplan
            }
            nav::EventKind::GlobalReplan {
                blocked_pose_edge,
                blocked_target_edge,
            } => {
                wire.pose_edge_id = blocked_pose_edge.map_or(0, |edge| edge.0);
                wire.target_edge_id = blocked_target_edge.map_or(0, |edge| edge.0);
                v1::EventKind::GlobalReplan
            }
            nav::EventKind::Reached { .. } => v1::EventKind::Reached,
            nav::EventKind::Unreachable { .. } => v1::EventKind::Unreachable,
        };
        wire.kind = kind.into();
        wire
    }

    /// An obstruction report.
    pub fn obstruction_from_wire(
        report: &v1::ObstructionReport,
        path: &str,
    ) -> WireResult<nav::Obstruction> {
        let Some(obstruction) = &report.obstruction else {
            return Err(WireError::new(
                path,
                "required: one of box, points, edge_id",
            ));
        };
        Ok(match obstruction {
            v1::obstruction_report::Obstruction::Box(aabb) => {
                let (min_m, max_m) = aabb_from_wire(&Some(*aabb), &join(path, "box"))?;
                nav::Obstruction::Box { min_m, max_m }
            }
            v1::obstruction_report::Obstruction::Points(cloud) => {
                nav::Obstruction::Points(points_from_wire(cloud, &join(path, "points"))?)
            }
            v1::obstruction_report::Obstruction::EdgeId(edge) => {
                if *edge == 0 {
                    return Err(WireError::new(join(path, "edge_id"), "must be > 0"));
                }
                nav::Obstruction::Edge(m::EdgeId(*edge))
            }
        })
    }
}
