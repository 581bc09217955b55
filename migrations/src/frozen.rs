//! Frozen copies of the value types as earlier schema versions wrote them. A step reads old
//! values only through these, so that later changes to the model cannot break it. Never edit a
//! frozen type: add a new module for a new version.

use rkyv::api::high::{HighSerializer, HighValidator};
use rkyv::bytecheck::CheckBytes;
use rkyv::de::Pool;
use rkyv::rancor::{self, Strategy};
use rkyv::ser::allocator::ArenaHandle;
use rkyv::util::AlignedVec;

/// `bytes` as a `T` when they are exactly one: decoded and encoded again they give the same
/// bytes, so that a value of another version, which might happen to validate, is never taken
/// for one.
pub fn exactly<T>(bytes: &[u8]) -> Option<T>
where
    T: rkyv::Archive
        + for<'a> rkyv::Serialize<HighSerializer<AlignedVec, ArenaHandle<'a>, rancor::Error>>,
    T::Archived: for<'a> CheckBytes<HighValidator<'a, rancor::Error>>
        + rkyv::Deserialize<T, Strategy<Pool, rancor::Error>>,
{
    let value = spade_storage::codec::decode::<T>(bytes, &String::new).ok()?;
    let again = spade_storage::codec::encode(&value).ok()?;
    (again.as_slice() == bytes).then_some(value)
}

/// The value types of schema version 1 (unchanged in version 2). Only what steps read.
pub mod v1 {
    use rkyv::rancor;
    use rkyv::{Archive, Deserialize, Serialize};
    use spade_model::RelationKind;

    /// `NodeId` of version 1.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
    pub struct NodeId(pub u64);

    /// `EdgeId` of version 1.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
    pub struct EdgeId(pub u64);

    /// `TraversalStatus` of version 1.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
    pub enum TraversalStatus {
        /// Passable.
        Traversable,
        /// Obstructed.
        Blocked,
        /// Not observed.
        Unknown,
    }

    /// `SymbolicKind` of version 1.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub enum SymbolicKind {
        /// Parent-child.
        ParentChild,
        /// Part of.
        PartOf,
        /// Same class.
        SameClass,
        /// Adjacent.
        Adjacent,
        /// Named by the mapper.
        Custom(String),
    }

    /// `Relation` of version 1.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub enum Relation {
        /// Symbolic.
        Symbolic {
            /// Kind.
            kind: SymbolicKind,
        },
        /// Traversable.
        Traversable {
            /// Cost.
            cost: f64,
            /// Status.
            status: TraversalStatus,
        },
        /// Observational.
        Observational {
            /// Confidence.
            confidence: f64,
            /// Distance.
            distance: f64,
        },
    }

    /// `Edge` of version 1.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub struct Edge {
        /// Id.
        pub id: EdgeId,
        /// One end.
        pub src: NodeId,
        /// Other end.
        pub dst: NodeId,
        /// Relation.
        pub relation: Relation,
    }

    /// The parts of a version-1 edge that the steps use.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct EdgeEnds {
        /// Edge id.
        pub id: u64,
        /// One end.
        pub src: spade_model::NodeId,
        /// Other end.
        pub dst: spade_model::NodeId,
        relation: RelationKind,
    }

    impl EdgeEnds {
        /// The relation kind, as today's model names it.
        pub fn relation_kind(&self) -> RelationKind {
            self.relation
        }
    }

    /// Reads a version-1 edge from bytes at any alignment.
    ///
    /// # Errors
    /// Why the bytes are not a version-1 edge.
    pub fn decode_edge(bytes: &[u8]) -> Result<EdgeEnds, String> {
        let mut buffer = rkyv::util::AlignedVec::<16>::with_capacity(bytes.len());
        buffer.extend_from_slice(bytes);
        let edge = rkyv::access::<ArchivedEdge, rancor::Error>(&buffer)
            .map_err(|error| error.to_string())?;
        let relation = match &edge.relation {
            ArchivedRelation::Symbolic { .. } => RelationKind::Symbolic,
            ArchivedRelation::Traversable { .. } => RelationKind::Traversable,
            ArchivedRelation::Observational { .. } => RelationKind::Observational,
        };
        Ok(EdgeEnds {
            id: edge.id.0.to_native(),
            src: spade_model::NodeId(edge.src.0.to_native()),
            dst: spade_model::NodeId(edge.dst.0.to_native()),
            relation,
        })
    }
}

/// The value types of schema version 2, as far as step 3 reads them: change records (which
/// gained a `reason` in version 3) and the nodes and edges inside them.
pub mod v2 {
    use std::collections::BTreeMap;

    use rkyv::{Archive, Deserialize, Serialize};

    pub use super::v1::{Edge, EdgeId, NodeId, Relation, SymbolicKind, TraversalStatus};

    /// `InspectionStatus` of version 2.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
    pub enum InspectionStatus {
        /// Pending.
        Pending,
        /// In progress.
        InProgress,
        /// Inspected.
        Inspected,
    }

    /// `LayerFields` of version 2.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub enum LayerFields {
        /// Target.
        Target {
            /// Inspection.
            inspection: InspectionStatus,
            /// Transition level.
            transition_level: Option<NodeId>,
        },
        /// Level.
        Level {
            /// Index.
            index: i32,
        },
        /// Pose.
        Pose {
            /// Heading.
            yaw_rad: f64,
        },
        /// Feature.
        Feature,
    }

    /// `AttrValue` of version 2.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub enum AttrValue {
        /// Bool.
        Bool(bool),
        /// Int.
        Int(i64),
        /// Float.
        Float(f64),
        /// Text.
        Text(String),
        /// Vector.
        Vector(Vec<f64>),
    }

    /// `Node` of version 2.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub struct Node {
        /// Id.
        pub id: NodeId,
        /// Parent.
        pub parent: Option<NodeId>,
        /// Name.
        pub name: String,
        /// Class.
        pub class: String,
        /// Position.
        pub position: [f64; 3],
        /// Layer fields.
        pub fields: LayerFields,
        /// Attributes.
        pub attributes: BTreeMap<String, AttrValue>,
    }

    /// `NodeChange` of version 2.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub struct NodeChange {
        /// Node.
        pub node_id: NodeId,
        /// Before.
        pub before: Option<Node>,
        /// After.
        pub after: Option<Node>,
    }

    /// `EdgeChange` of version 2.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub struct EdgeChange {
        /// Edge.
        pub edge_id: EdgeId,
        /// Before.
        pub before: Option<Edge>,
        /// After.
        pub after: Option<Edge>,
    }

    /// `ChangeRecord` of version 2: no `reason`.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub struct ChangeRecord {
        /// Revision.
        pub revision: u64,
        /// Session.
        pub session: String,
        /// Commit time, ms since the epoch.
        pub wall_time_ms: u64,
        /// Node changes.
        pub nodes: Vec<NodeChange>,
        /// Edge changes.
        pub edges: Vec<EdgeChange>,
    }

    /// Reads a version-2 change record from bytes at any alignment.
    ///
    /// # Errors
    /// Why the bytes are not one.
    pub fn decode_change(bytes: &[u8]) -> Result<ChangeRecord, String> {
        let mut buffer = rkyv::util::AlignedVec::<16>::with_capacity(bytes.len());
        buffer.extend_from_slice(bytes);
        rkyv::from_bytes::<ChangeRecord, rkyv::rancor::Error>(&buffer)
            .map_err(|error| error.to_string())
    }

    mod convert {
        //! Version 2 <-> today's model, field by field.

        use spade_model as model;

        use super::{
            AttrValue, ChangeRecord, Edge, EdgeChange, EdgeId, InspectionStatus, LayerFields, Node,
            NodeChange, NodeId, Relation, SymbolicKind, TraversalStatus,
        };

        impl From<NodeId> for model::NodeId {
            fn from(id: NodeId) -> model::NodeId {
                model::NodeId(id.0)
            }
        }

        impl From<model::NodeId> for NodeId {
            fn from(id: model::NodeId) -> NodeId {
                NodeId(id.0)
            }
        }

        impl From<InspectionStatus> for model::InspectionStatus {
            fn from(status: InspectionStatus) -> model::InspectionStatus {
                match status {
                    InspectionStatus::Pending => model::InspectionStatus::Pending,
                    InspectionStatus::InProgress => model::InspectionStatus::InProgress,
                    InspectionStatus::Inspected => model::InspectionStatus::Inspected,
                }
            }
        }

        impl From<model::InspectionStatus> for InspectionStatus {
            fn from(status: model::InspectionStatus) -> InspectionStatus {
                match status {
                    model::InspectionStatus::Pending => InspectionStatus::Pending,
                    model::InspectionStatus::InProgress => InspectionStatus::InProgress,
                    model::InspectionStatus::Inspected => InspectionStatus::Inspected,
                }
            }
        }

        impl From<LayerFields> for model::LayerFields {
            fn from(fields: LayerFields) -> model::LayerFields {
                match fields {
                    LayerFields::Target {
                        inspection,
                        transition_level,
                    } => model::LayerFields::Target {
                        inspection: inspection.into(),
                        transition_level: transition_level.map(Into::into),
                    },
                    LayerFields::Level { index } => model::LayerFields::Level { index },
                    LayerFields::Pose { yaw_rad } => model::LayerFields::Pose { yaw_rad },
                    LayerFields::Feature => model::LayerFields::Feature,
                }
            }
        }

        impl From<model::LayerFields> for LayerFields {
            fn from(fields: model::LayerFields) -> LayerFields {
                match fields {
                    model::LayerFields::Target {
                        inspection,
                        transition_level,
                    } => LayerFields::Target {
                        inspection: inspection.into(),
                        transition_level: transition_level.map(Into::into),
                    },
                    model::LayerFields::Level { index } => LayerFields::Level { index },
                    model::LayerFields::Pose { yaw_rad } => LayerFields::Pose { yaw_rad },
                    model::LayerFields::Feature => LayerFields::Feature,
                }
            }
        }

        impl From<AttrValue> for model::AttrValue {
            fn from(value: AttrValue) -> model::AttrValue {
                match value {
                    AttrValue::Bool(v) => model::AttrValue::Bool(v),
                    AttrValue::Int(v) => model::AttrValue::Int(v),
                    AttrValue::Float(v) => model::AttrValue::Float(v),
                    AttrValue::Text(v) => model::AttrValue::Text(v),
                    AttrValue::Vector(v) => model::AttrValue::Vector(v),
                }
            }
        }

        impl From<model::AttrValue> for AttrValue {
            fn from(value: model::AttrValue) -> AttrValue {
                match value {
                    model::AttrValue::Bool(v) => AttrValue::Bool(v),
                    model::AttrValue::Int(v) => AttrValue::Int(v),
                    model::AttrValue::Float(v) => AttrValue::Float(v),
                    model::AttrValue::Text(v) => AttrValue::Text(v),
                    model::AttrValue::Vector(v) => AttrValue::Vector(v),
                }
            }
        }

        impl From<Node> for model::Node {
            fn from(node: Node) -> model::Node {
                model::Node {
                    id: node.id.into(),
                    parent: node.parent.map(Into::into),
                    name: node.name,
                    class: node.class,
                    position: node.position,
                    fields: node.fields.into(),
                    attributes: node
                        .attributes
                        .into_iter()
                        .map(|(key, value)| (key, value.into()))
                        .collect(),
                }
            }
        }

        impl From<model::Node> for Node {
            fn from(node: model::Node) -> Node {
                Node {
                    id: node.id.into(),
                    parent: node.parent.map(Into::into),
                    name: node.name,
                    class: node.class,
                    position: node.position,
                    fields: node.fields.into(),
                    attributes: node
                        .attributes
                        .into_iter()
                        .map(|(key, value)| (key, value.into()))
                        .collect(),
                }
            }
        }

        impl From<TraversalStatus> for model::TraversalStatus {
            fn from(status: TraversalStatus) -> model::TraversalStatus {
                match status {
                    TraversalStatus::Traversable => model::TraversalStatus::Traversable,
                    TraversalStatus::Blocked => model::TraversalStatus::Blocked,
                    TraversalStatus::Unknown => model::TraversalStatus::Unknown,
                }
            }
        }

        impl From<model::TraversalStatus> for TraversalStatus {
            fn from(status: model::TraversalStatus) -> TraversalStatus {
                match status {
                    model::TraversalStatus::Traversable => TraversalStatus::Traversable,
                    model::TraversalStatus::Blocked => TraversalStatus::Blocked,
                    model::TraversalStatus::Unknown => TraversalStatus::Unknown,
                }
            }
        }

        impl From<SymbolicKind> for model::SymbolicKind {
            fn from(kind: SymbolicKind) -> model::SymbolicKind {
                match kind {
                    SymbolicKind::ParentChild => model::SymbolicKind::ParentChild,
                    SymbolicKind::PartOf => model::SymbolicKind::PartOf,
                    SymbolicKind::SameClass => model::SymbolicKind::SameClass,
                    SymbolicKind::Adjacent => model::SymbolicKind::Adjacent,
                    SymbolicKind::Custom(name) => model::SymbolicKind::Custom(name),
                }
            }
        }

        impl From<model::SymbolicKind> for SymbolicKind {
            fn from(kind: model::SymbolicKind) -> SymbolicKind {
                match kind {
                    model::SymbolicKind::ParentChild => SymbolicKind::ParentChild,
                    model::SymbolicKind::PartOf => SymbolicKind::PartOf,
                    model::SymbolicKind::SameClass => SymbolicKind::SameClass,
                    model::SymbolicKind::Adjacent => SymbolicKind::Adjacent,
                    model::SymbolicKind::Custom(name) => SymbolicKind::Custom(name),
                }
            }
        }

        impl From<Relation> for model::Relation {
            fn from(relation: Relation) -> model::Relation {
                match relation {
                    Relation::Symbolic { kind } => model::Relation::Symbolic { kind: kind.into() },
                    Relation::Traversable { cost, status } => model::Relation::Traversable {
                        cost,
                        status: status.into(),
                    },
                    Relation::Observational {
                        confidence,
                        distance,
                    } => model::Relation::Observational {
                        confidence,
                        distance,
                    },
                }
            }
        }

        impl From<model::Relation> for Relation {
            fn from(relation: model::Relation) -> Relation {
                match relation {
                    model::Relation::Symbolic { kind } => Relation::Symbolic { kind: kind.into() },
                    model::Relation::Traversable { cost, status } => Relation::Traversable {
                        cost,
                        status: status.into(),
                    },
                    model::Relation::Observational {
                        confidence,
                        distance,
                    } => Relation::Observational {
                        confidence,
                        distance,
                    },
                }
            }
        }

        impl From<Edge> for model::Edge {
            fn from(edge: Edge) -> model::Edge {
                model::Edge::new(
                    model::EdgeId(edge.id.0),
                    edge.src.into(),
                    edge.dst.into(),
                    edge.relation.into(),
                )
            }
        }

        impl From<model::Edge> for Edge {
            fn from(edge: model::Edge) -> Edge {
                Edge {
                    id: EdgeId(edge.id.0),
                    src: edge.src.into(),
                    dst: edge.dst.into(),
                    relation: edge.relation.into(),
                }
            }
        }

        impl ChangeRecord {
            /// Today's record of the same revision, without a reason (version 2 had none).
            pub fn into_current(self) -> spade_storage::ChangeRecord {
                spade_storage::ChangeRecord {
                    revision: self.revision,
                    session: self.session,
                    reason: None,
                    wall_time_ms: self.wall_time_ms,
                    nodes: self
                        .nodes
                        .into_iter()
                        .map(|change| spade_storage::NodeChange {
                            node_id: change.node_id.into(),
                            before: change.before.map(Into::into),
                            after: change.after.map(Into::into),
                        })
                        .collect(),
                    edges: self
                        .edges
                        .into_iter()
                        .map(|change| spade_storage::EdgeChange {
                            edge_id: model::EdgeId(change.edge_id.0),
                            before: change.before.map(Into::into),
                            after: change.after.map(Into::into),
                        })
                        .collect(),
                }
            }

            /// The version-2 record of today's (dropping its reason): what a version-2 store
            /// held, for tests that build one.
            pub fn from_current(record: spade_storage::ChangeRecord) -> ChangeRecord {
                ChangeRecord {
                    revision: record.revision,
                    session: record.session,
                    wall_time_ms: record.wall_time_ms,
                    nodes: record
                        .nodes
                        .into_iter()
                        .map(|change| NodeChange {
                            node_id: change.node_id.into(),
                            before: change.before.map(Into::into),
                            after: change.after.map(Into::into),
                        })
                        .collect(),
                    edges: record
                        .edges
                        .into_iter()
                        .map(|change| EdgeChange {
                            edge_id: EdgeId(change.edge_id.0),
                            before: change.before.map(Into::into),
                            after: change.after.map(Into::into),
                        })
                        .collect(),
                }
            }
        }
    }
}

/// The value types of schema version 6, as far as step 7 reads them (versions 3 to 6 wrote the
/// same): edges without attributes, and change records with a reason whose edges have none.
pub mod v6 {
    use rkyv::{Archive, Deserialize, Serialize, rancor};

    pub use super::v2::{Edge, EdgeChange, NodeChange};

    /// `ChangeRecord` of versions 3 to 6.
    #[derive(Archive, Serialize, Deserialize, Debug, Clone, PartialEq)]
    pub struct ChangeRecord {
        /// Revision.
        pub revision: u64,
        /// Session.
        pub session: String,
        /// Reason.
        pub reason: Option<String>,
        /// Commit time, ms since the epoch.
        pub wall_time_ms: u64,
        /// Node changes.
        pub nodes: Vec<NodeChange>,
        /// Edge changes.
        pub edges: Vec<EdgeChange>,
    }

    /// Reads a version-6 edge, if `bytes` are exactly one ([`super::exactly`]).
    pub fn decode_edge(bytes: &[u8]) -> Option<Edge> {
        super::exactly(bytes)
    }

    /// Reads a version-6 change record, if `bytes` are exactly one ([`super::exactly`]).
    pub fn decode_change(bytes: &[u8]) -> Option<ChangeRecord> {
        super::exactly(bytes)
    }

    /// The version-6 encoding of today's edge (dropping its attributes): what a version-6
    /// store held, for tests.
    pub fn encode_edge(edge: spade_model::Edge) -> Vec<u8> {
        let old = Edge::from(edge);
        rkyv::to_bytes::<rancor::Error>(&old)
            .map(|bytes| bytes.to_vec())
            .unwrap_or_default()
    }

    impl ChangeRecord {
        /// Today's record of the same revision, its edges without attributes.
        pub fn into_current(self) -> spade_storage::ChangeRecord {
            let reason = self.reason;
            let without_reason = super::v2::ChangeRecord {
                revision: self.revision,
                session: self.session,
                wall_time_ms: self.wall_time_ms,
                nodes: self.nodes,
                edges: self.edges,
            };
            spade_storage::ChangeRecord {
                reason,
                ..without_reason.into_current()
            }
        }

        /// The version-6 record of today's (dropping edge attributes), for tests.
        pub fn from_current(record: spade_storage::ChangeRecord) -> ChangeRecord {
            let reason = record.reason.clone();
            let old = super::v2::ChangeRecord::from_current(record);
            ChangeRecord {
                revision: old.revision,
                session: old.session,
                reason,
                wall_time_ms: old.wall_time_ms,
                nodes: old.nodes,
                edges: old.edges,
            }
        }
    }
}
