//! Validation: the checks of each item by itself, as it is staged, and of the state the whole
//! batch leaves behind, before anything is written.

use std::collections::{BTreeMap, HashMap};

use spade_model::{AttrValue, Edge, EdgeId, Layer, LayerFields, Node, NodeId, Relation, Scope};

use super::stage::Stage;
use super::{MAX_TEXT_BYTES, WriteBatch};
use crate::error::Entity;
use crate::{Error, Result};

impl Stage<'_> {
    /// Checks the state the batch leaves behind, touched item by touched item, in id order.
    pub(super) fn validate(&mut self) -> Result<()> {
        let mut node_ids: Vec<NodeId> = self.after_nodes.keys().copied().collect();
        node_ids.sort_unstable();
        let mut edge_ids: Vec<EdgeId> = self.after_edges.keys().copied().collect();
        edge_ids.sort_unstable();

        let mut staged_names: HashMap<(Scope, String), NodeId> = HashMap::new();
        for &node_id in &node_ids {
            match self.after_nodes.get(&node_id).cloned().flatten() {
                Some(node) => self.validate_present_node(&node, &mut staged_names)?,
                None => self.validate_deleted_node(node_id)?,
            }
        }
        for &edge_id in &edge_ids {
            if let Some(edge) = self.after_edges.get(&edge_id).cloned().flatten() {
                self.validate_present_edge(&edge)?;
            }
        }
        Ok(())
    }

    fn validate_present_node(
        &mut self,
        node: &Node,
        staged_names: &mut HashMap<(Scope, String), NodeId>,
    ) -> Result<()> {
        if let Some(before) = self.before_nodes.get(&node.id).and_then(Option::as_ref) {
            if before.layer() != node.layer() {
                return Err(Error::LayerChanged {
                    node_id: node.id,
                    before: before.layer(),
                    after: node.layer(),
                });
            }
            if before.parent != node.parent {
                return Err(Error::ParentChanged {
                    node_id: node.id,
                    before: before.parent,
                    after: node.parent,
                });
            }
        }
        if let (Some(parent_id), Some(expected)) = (node.parent, node.layer().parent_layer()) {
            self.load_node(parent_id)?;
            let Some(parent) = self.node(parent_id) else {
                return Err(Error::MissingParent {
                    node_id: node.id,
                    parent_id: Some(parent_id),
                });
            };
            if parent.layer() != expected {
                return Err(Error::ParentWrongLayer {
                    node_id: node.id,
                    layer: node.layer(),
                    parent_id,
                    expected,
                    found: parent.layer(),
                });
            }
        }

        let scope = node.member_of();
        if let Some(&other_id) = staged_names.get(&(scope, node.name.clone())) {
            return Err(Error::DuplicateSiblingName {
                node_id: node.id,
                name: node.name.clone(),
                other_id,
                scope,
            });
        }
        staged_names.insert((scope, node.name.clone()), node.id);
        if let Some(owner) = self.store.child_by_name(scope, &node.name)?
            && owner != node.id
        {
            self.load_node(owner)?;
            let still_named = self
                .node(owner)
                .is_some_and(|other| other.name == node.name);
            if still_named {
                return Err(Error::DuplicateSiblingName {
                    node_id: node.id,
                    name: node.name.clone(),
                    other_id: owner,
                    scope,
                });
            }
        }

        if let LayerFields::Target {
            transition_level: Some(level_id),
            ..
        } = node.fields
        {
            self.load_node(level_id)?;
            let valid = self.node(level_id).is_some_and(|level| {
                level.layer() == Layer::Level && level.parent == Some(node.id)
            });
            if !valid {
                return Err(Error::InvalidTransitionLevel {
                    target_id: node.id,
                    level_id,
                });
            }
        }
        Ok(())
    }

    fn validate_deleted_node(&mut self, node_id: NodeId) -> Result<()> {
        let Some(before) = self.before_nodes.get(&node_id).cloned().flatten() else {
            // Inserted and deleted again in the same batch.
            return Ok(());
        };
        if let Some(&child_id) = self.children(node_id)?.first() {
            return Err(Error::NodeHasChildren { node_id, child_id });
        }
        if let Some(&edge_id) = self.incident_edges(node_id)?.first() {
            return Err(Error::NodeHasEdges { node_id, edge_id });
        }
        if let (Layer::Level, Some(target_id)) = (before.layer(), before.parent) {
            self.load_node(target_id)?;
            if let Some(LayerFields::Target {
                transition_level: Some(level_id),
                ..
            }) = self.node(target_id).map(|target| &target.fields)
                && *level_id == node_id
            {
                return Err(Error::TransitionLevelDeleted {
                    target_id,
                    level_id: node_id,
                });
            }
        }
        Ok(())
    }

    fn validate_present_edge(&mut self, edge: &Edge) -> Result<()> {
        let mut layers = [Layer::Target; 2];
        for (slot, (end, node_id)) in layers
            .iter_mut()
            .zip([("src", edge.src), ("dst", edge.dst)])
        {
            self.load_node(node_id)?;
            let Some(node) = self.node(node_id) else {
                return Err(Error::DanglingEndpoint {
                    edge_id: edge.id,
                    end,
                    node_id,
                });
            };
            *slot = node.layer();
        }
        let relation = edge.relation.kind();
        if !relation.allows(layers[0], layers[1]) {
            return Err(Error::RelationNotAllowed {
                edge_id: edge.id,
                relation,
                src_layer: layers[0],
                dst_layer: layers[1],
            });
        }
        Ok(())
    }
}

/// The checks of the batch's own fields: its session and reason.
pub(super) fn check_batch_fields(batch: &WriteBatch) -> Result<()> {
    check_text(Entity::Batch, "session", &batch.session)?;
    if let Some(reason) = &batch.reason {
        check_text(Entity::Batch, "reason", reason)?;
    }
    Ok(())
}

fn check_finite(entity: Entity, field: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::NonFinite {
            entity,
            field: field.to_owned(),
        })
    }
}

fn check_text(entity: Entity, field: &str, text: &str) -> Result<()> {
    if text.len() > MAX_TEXT_BYTES {
        return Err(Error::TooLong {
            entity,
            field: field.to_owned(),
            len: text.len(),
            max: MAX_TEXT_BYTES,
        });
    }
    Ok(())
}

/// The checks of a node that need nothing but the node.
pub(super) fn check_node_fields(node: &Node) -> Result<()> {
    let entity = Entity::Node(node.id);
    if node.id.0 == 0 {
        return Err(Error::ReservedId { entity });
    }
    if node.name.is_empty() {
        return Err(Error::EmptyName { node_id: node.id });
    }
    check_text(entity, "name", &node.name)?;
    check_text(entity, "class", &node.class)?;
    for (axis, value) in node.position.iter().enumerate() {
        check_finite(entity, &format!("position[{axis}]"), *value)?;
    }
    if let LayerFields::Pose { yaw_rad } = node.fields {
        check_finite(entity, "yaw_rad", yaw_rad)?;
    }
    check_attributes(entity, &node.attributes)?;
    match (node.layer(), node.parent) {
        (Layer::Target, Some(parent_id)) => Err(Error::UnexpectedParent {
            node_id: node.id,
            parent_id,
        }),
        (Layer::Level | Layer::Pose | Layer::Feature, None) => Err(Error::MissingParent {
            node_id: node.id,
            parent_id: None,
        }),
        (Layer::Target, None) | (Layer::Level | Layer::Pose | Layer::Feature, Some(_)) => Ok(()),
    }
}

/// The checks of a node's or an edge's attributes: keys and texts within the length limit,
/// reals finite.
fn check_attributes(entity: Entity, attributes: &BTreeMap<String, AttrValue>) -> Result<()> {
    for (key, value) in attributes {
        check_text(entity, "attributes key", key)?;
        match value {
            AttrValue::Float(value) => check_finite(entity, &format!("attributes.{key}"), *value)?,
            AttrValue::Vector(values) => {
                for (index, value) in values.iter().enumerate() {
                    check_finite(entity, &format!("attributes.{key}[{index}]"), *value)?;
                }
            }
            AttrValue::Text(text) => check_text(entity, &format!("attributes.{key}"), text)?,
            AttrValue::Bool(_) | AttrValue::Int(_) => {}
        }
    }
    Ok(())
}

/// The checks of an edge that need nothing but the edge.
pub(super) fn check_edge_fields(edge: &Edge) -> Result<()> {
    let entity = Entity::Edge(edge.id);
    if edge.id.0 == 0 {
        return Err(Error::ReservedId { entity });
    }
    if edge.src == edge.dst {
        return Err(Error::SelfLoop {
            edge_id: edge.id,
            node_id: edge.src,
        });
    }
    check_attributes(entity, &edge.attributes)?;
    let non_negative = |field: &'static str, value: f64| -> Result<()> {
        check_finite(entity, field, value)?;
        if value < 0.0 {
            return Err(Error::Negative {
                edge_id: edge.id,
                field,
                value,
            });
        }
        Ok(())
    };
    match &edge.relation {
        Relation::Symbolic { kind } => {
            if let spade_model::SymbolicKind::Custom(name) = kind {
                check_text(entity, "kind", name)?;
            }
            Ok(())
        }
        Relation::Traversable { cost, .. } => non_negative("cost", *cost),
        Relation::Observational {
            confidence,
            distance,
        } => {
            check_finite(entity, "confidence", *confidence)?;
            if !(0.0..=1.0).contains(confidence) {
                return Err(Error::ConfidenceOutOfRange {
                    edge_id: edge.id,
                    value: *confidence,
                });
            }
            non_negative("distance", *distance)
        }
    }
}
