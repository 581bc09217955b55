//! Nodes with their layer's fields and typed attributes.

use std::collections::BTreeMap;

use spade_model as m;

use super::enums::{inspection_from_wire, inspection_to_wire};
use super::geometry::{point_to_wire, position_from_wire};
use super::scope::optional_id;
use super::text::{bounded, shown};
use super::{WireError, WireErrorKind, WireResult, join};
use crate::v1;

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

/// A node. Its values are the store's to validate; only the wire's shape and the protos' bounds
/// on its name and class are checked.
pub fn node_from_wire(node: &v1::Node, path: &str) -> WireResult<m::Node> {
    bounded(&node.name, &join(path, "name"))?;
    bounded(&node.semantic_class, &join(path, "semantic_class"))?;
    let Some(fields) = &node.fields else {
        return Err(WireError::new(
            join(path, "fields"),
            WireErrorKind::MissingOneOf {
                options: "target, level, pose, feature",
            },
        ));
    };
    let fields = match fields {
        v1::node::Fields::Target(target) => m::LayerFields::Target {
            inspection: inspection_from_wire(target.inspection, &join(path, "target.inspection"))?,
            transition_level: optional_id(target.transition_level_id),
        },
        v1::node::Fields::Level(level) => m::LayerFields::Level { index: level.index },
        v1::node::Fields::Pose(pose) => m::LayerFields::Pose {
            yaw_rad: pose.yaw_rad,
        },
        v1::node::Fields::Feature(_) => m::LayerFields::Feature,
    };
    let attributes = attributes_from_wire(&node.attributes, path)?;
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
        attributes: attributes_to_wire(&node.attributes),
    }
}

/// A node's or an edge's attributes from the wire; `path` names the node or edge.
pub(crate) fn attributes_from_wire(
    attributes: &std::collections::HashMap<String, v1::AttrValue>,
    path: &str,
) -> WireResult<BTreeMap<String, m::AttrValue>> {
    let mut converted = BTreeMap::new();
    for (key, value) in attributes {
        let value = attr_from_wire(value, &format!("{path}.attributes[{:?}]", shown(key)))?;
        converted.insert(key.clone(), value);
    }
    Ok(converted)
}

/// A node's or an edge's attributes for the wire.
pub(crate) fn attributes_to_wire(
    attributes: &BTreeMap<String, m::AttrValue>,
) -> std::collections::HashMap<String, v1::AttrValue> {
    attributes
        .iter()
        .map(|(key, value)| (key.clone(), attr_to_wire(value)))
        .collect()
}
