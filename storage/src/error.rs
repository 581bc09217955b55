//! The store's errors: one variant per thing that can be wrong, naming the offending id and field.

use spade_model::{EdgeId, Layer, NodeId, RelationKind, Scope};

/// A node or an edge, for errors about either.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Entity {
    /// A node.
    Node(NodeId),
    /// An edge.
    Edge(EdgeId),
    /// The batch itself (its session or reason).
    Batch,
}

impl std::fmt::Display for Entity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Entity::Node(id) => write!(f, "node {id}"),
            Entity::Edge(id) => write!(f, "edge {id}"),
            Entity::Batch => f.write_str("batch"),
        }
    }
}

/// Everything the store can refuse or fail at.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The embedded database failed (I/O, a corrupt file, another process holding the lock);
    /// [`Error::is_data_loss`] tells a corrupt file from the rest.
    #[error("storage engine: {0}")]
    Engine(#[from] sled::Error),
    /// Another process (or another open handle in this one) holds the store.
    #[error("store {} is in use by another process", path.display())]
    Locked {
        /// The store's folder.
        path: std::path::PathBuf,
    },
    /// A sled transaction did not run: a write to a tree the store does not have, or an abort.
    /// What sled itself fails at while it commits (I/O, a corrupt file) is an [`Error::Engine`].
    #[error("transaction failed: {reason}")]
    Transaction {
        /// What sled said.
        reason: String,
    },
    /// A stored value does not decode (rkyv validation fails, a key, counter or stamp has the
    /// wrong length): the store is corrupt.
    #[error("corrupt store: {what}: {reason}")]
    Corrupt {
        /// Which value.
        what: String,
        /// Why it does not decode.
        reason: String,
    },
    /// A value could not be encoded.
    #[error("cannot encode value: {reason}")]
    Encode {
        /// What rkyv said.
        reason: String,
    },
    /// The disk holding the store has less free space than the store keeps in reserve, with
    /// the batch counted: nothing was written.
    #[error(
        "the disk holding {} has {free_bytes} bytes free: less than the {reserve_bytes} bytes this \
         server keeps free (limits.min_free_disk_bytes) and the batch's {batch_bytes}; nothing was \
         written: free space on the disk and retry",
        path.display()
    )]
    DiskFull {
        /// The store's folder.
        path: std::path::PathBuf,
        /// Bytes free on its file system.
        free_bytes: u64,
        /// Bytes the store keeps free.
        reserve_bytes: u64,
        /// What the batch may take on disk, bytes.
        batch_bytes: u64,
    },
    /// The store was written by newer code.
    #[error(
        "store schema version {found} is newer than this build supports ({supported}): upgrade spade"
    )]
    SchemaTooNew {
        /// The store's version.
        found: u32,
        /// The newest this build knows.
        supported: u32,
    },
    /// The store must be migrated before this code can use it.
    #[error(
        "store schema version {found} is older than {current}: open it through spade_migrations::open to migrate it"
    )]
    SchemaOutdated {
        /// The store's version.
        found: u32,
        /// This build's version.
        current: u32,
    },
    /// The store's values are in another rkyv format than this build's.
    #[error("store value format {found:?} differs from this build's {expected:?}")]
    FormatMismatch {
        /// The store's format.
        found: String,
        /// This build's format.
        expected: String,
    },
    /// Node and edge id 0 is reserved.
    #[error("{entity}: id 0 is reserved")]
    ReservedId {
        /// The entity with id 0.
        entity: Entity,
    },
    /// A real-valued field is NaN or infinite.
    #[error("{entity}: field {field} is not finite")]
    NonFinite {
        /// The entity.
        entity: Entity,
        /// The field, e.g. `position[2]` or `attributes.height`.
        field: String,
    },
    /// A cost or distance is negative.
    #[error("edge {edge_id}: field {field} is negative ({value})")]
    Negative {
        /// The edge.
        edge_id: EdgeId,
        /// `cost` or `distance`.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A confidence outside `[0, 1]`.
    #[error("edge {edge_id}: field confidence is {value}, outside [0, 1]")]
    ConfidenceOutOfRange {
        /// The edge.
        edge_id: EdgeId,
        /// The value.
        value: f64,
    },
    /// A node with an empty name.
    #[error("node {node_id}: field name is empty")]
    EmptyName {
        /// The node.
        node_id: NodeId,
    },
    /// A text field longer than the store takes.
    #[error("{entity}: field {field} is {len} bytes long, more than {max}")]
    TooLong {
        /// The entity.
        entity: Entity,
        /// The field.
        field: String,
        /// Its length in bytes.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A Level, Pose or Feature without a parent, or whose parent does not exist.
    #[error("node {node_id}: field parent {}", match parent_id { Some(id) => format!("names node {id}, which does not exist"), None => "is missing".to_owned() })]
    MissingParent {
        /// The node.
        node_id: NodeId,
        /// The parent it names, if any.
        parent_id: Option<NodeId>,
    },
    /// A Target with a parent.
    #[error("node {node_id}: field parent is {parent_id}, but targets have no parent")]
    UnexpectedParent {
        /// The target.
        node_id: NodeId,
        /// The parent it names.
        parent_id: NodeId,
    },
    /// The parent is in another layer than the one above the node's.
    #[error(
        "node {node_id}: field parent {parent_id} is a {found}, but a {layer}'s parent must be a {expected}"
    )]
    ParentWrongLayer {
        /// The node.
        node_id: NodeId,
        /// Its layer.
        layer: Layer,
        /// The parent.
        parent_id: NodeId,
        /// The layer the parent must be in.
        expected: Layer,
        /// The layer it is in.
        found: Layer,
    },
    /// An update that moves a node to another parent.
    #[error(
        "node {node_id}: field parent cannot change ({before:?} -> {after:?}); delete the node and insert it under a new id"
    )]
    ParentChanged {
        /// The node.
        node_id: NodeId,
        /// The stored parent.
        before: Option<NodeId>,
        /// The requested parent.
        after: Option<NodeId>,
    },
    /// An update that changes a node's layer.
    #[error("node {node_id}: layer cannot change ({before} -> {after})")]
    LayerChanged {
        /// The node.
        node_id: NodeId,
        /// The stored layer.
        before: Layer,
        /// The requested layer.
        after: Layer,
    },
    /// Two siblings with one name.
    #[error("node {node_id}: field name {name:?} is already taken by node {other_id} in {scope}")]
    DuplicateSiblingName {
        /// The node.
        node_id: NodeId,
        /// The name.
        name: String,
        /// The sibling that has it.
        other_id: NodeId,
        /// The local graph both are in.
        scope: Scope,
    },
    /// A Target's transition level is not one of its Levels.
    #[error("node {target_id}: field transition_level {level_id} is not a level of this target")]
    InvalidTransitionLevel {
        /// The target.
        target_id: NodeId,
        /// The level it names.
        level_id: NodeId,
    },
    /// Deleting the Level a Target names as its transition level.
    #[error(
        "node {level_id}: cannot delete the transition level of target {target_id}; update the target first"
    )]
    TransitionLevelDeleted {
        /// The target.
        target_id: NodeId,
        /// The level.
        level_id: NodeId,
    },
    /// An edge end that does not exist.
    #[error("edge {edge_id}: field {end} names node {node_id}, which does not exist")]
    DanglingEndpoint {
        /// The edge.
        edge_id: EdgeId,
        /// `src` or `dst`.
        end: &'static str,
        /// The missing node.
        node_id: NodeId,
    },
    /// An edge from a node to itself.
    #[error("edge {edge_id}: fields src and dst are both node {node_id}")]
    SelfLoop {
        /// The edge.
        edge_id: EdgeId,
        /// The node.
        node_id: NodeId,
    },
    /// A relation not allowed between the layers of the edge's ends.
    #[error(
        "edge {edge_id}: field relation {relation} is not allowed between a {src_layer} and a {dst_layer}"
    )]
    RelationNotAllowed {
        /// The edge.
        edge_id: EdgeId,
        /// The relation.
        relation: RelationKind,
        /// Layer of `src`.
        src_layer: Layer,
        /// Layer of `dst`.
        dst_layer: Layer,
    },
    /// Deleting a node that still has children, without cascade.
    #[error(
        "node {node_id}: cannot delete, node {child_id} is still its child (delete with cascade to remove the subtree)"
    )]
    NodeHasChildren {
        /// The node.
        node_id: NodeId,
        /// A child.
        child_id: NodeId,
    },
    /// Deleting a node that still has edges, without cascade.
    #[error(
        "node {node_id}: cannot delete, edge {edge_id} still joins it (delete with cascade to remove its edges)"
    )]
    NodeHasEdges {
        /// The node.
        node_id: NodeId,
        /// An edge.
        edge_id: EdgeId,
    },
    /// A node that does not exist.
    #[error("node {node_id} not found")]
    NodeNotFound {
        /// The node.
        node_id: NodeId,
    },
    /// An edge that does not exist.
    #[error("edge {edge_id} not found")]
    EdgeNotFound {
        /// The edge.
        edge_id: EdgeId,
    },
    /// A traversal status set on an edge of another relation.
    #[error("edge {edge_id}: is a {relation} edge, only traversable edges have a status")]
    NotTraversable {
        /// The edge.
        edge_id: EdgeId,
        /// Its relation.
        relation: RelationKind,
    },
}

impl Error {
    /// Whether the error is about the request (bad input), not about the store or the disk.
    pub fn is_invalid_input(&self) -> bool {
        !matches!(
            self,
            Error::Engine(_)
                | Error::Locked { .. }
                | Error::Transaction { .. }
                | Error::Corrupt { .. }
                | Error::Encode { .. }
                | Error::SchemaTooNew { .. }
                | Error::SchemaOutdated { .. }
                | Error::FormatMismatch { .. }
        )
    }

    /// Whether a stored record is damaged: sled found its files corrupt ([`Error::Engine`]
    /// holding `sled::Error::Corruption`), or a stored value or index entry does not decode
    /// ([`Error::Corrupt`]). What was written is then lost or unreadable, not only out of reach
    /// for now: a service reports it as data loss, apart from an I/O failure (any other
    /// [`Error::Engine`]) or a held lock ([`Error::Locked`]), which may pass.
    pub fn is_data_loss(&self) -> bool {
        matches!(
            self,
            Error::Corrupt { .. } | Error::Engine(sled::Error::Corruption { .. })
        )
    }
}

/// The store's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
