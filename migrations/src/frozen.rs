//! Frozen copies of the value types as earlier schema versions wrote them. A step reads old
//! values only through these, so that later changes to the model cannot break it. Never edit a
//! frozen type: add a new module for a new version.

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
