//! What the writers send: batches of one target, its level and a chain of poses with their
//! edges, whose ids name the batch, and the operations on them.
//!
//! A batch's ids are `key * IDS_PER_BATCH + index`, and its key is
//! `(writer + 1) * KEYS_PER_WRITER + sequence`: any id read back says which writer's which
//! batch it belongs to.

use std::collections::BTreeMap;
use std::fmt;

use rand::Rng;
use spade_client::v1;

/// Ids of one batch's nodes, and of its edges, each from `key * IDS_PER_BATCH + 1`.
pub const IDS_PER_BATCH: u64 = 10_000;

/// Batch keys of one writer.
const KEYS_PER_WRITER: u64 = 100_000_000;

/// The session every harness batch is recorded under.
const SESSION: &str = "crash-harness";

/// Node indexes of a batch: its target, its level, then its poses.
const TARGET_INDEX: u64 = 1;
const LEVEL_INDEX: u64 = 2;
const FIRST_POSE_INDEX: u64 = 3;

/// Which writer's which batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct BatchKey(u64);

impl BatchKey {
    /// The `sequence`-th batch of writer `writer`.
    pub fn new(writer: usize, sequence: u64) -> BatchKey {
        BatchKey((writer as u64 + 1) * KEYS_PER_WRITER + sequence)
    }

    /// The batch an id of its belongs to.
    pub fn of_id(id: u64) -> BatchKey {
        BatchKey(id / IDS_PER_BATCH)
    }

    fn node_id(self, index: u64) -> u64 {
        self.0 * IDS_PER_BATCH + index
    }

    fn edge_id(self, index: u64) -> u64 {
        self.0 * IDS_PER_BATCH + index
    }

    /// The batch's target, which a cascade delete removes with everything of the batch.
    pub fn target_id(self) -> u64 {
        self.node_id(TARGET_INDEX)
    }
}

impl fmt::Display for BatchKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let writer = self.0 / KEYS_PER_WRITER - 1;
        let sequence = self.0 % KEYS_PER_WRITER;
        write!(f, "writer {writer} batch {sequence}")
    }
}

/// The ids a batch of `poses` poses may write: what is read back to find what of it is stored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Universe {
    pub node_ids: Vec<u64>,
    pub edge_ids: Vec<u64>,
}

/// Edges of a batch of `poses` poses: a traversable chain, an observation of every third pose
/// by the target, a symbolic part-of of every fourth pose to the target.
fn edge_count(poses: u64) -> u64 {
    poses.saturating_sub(1) + poses.div_ceil(3) + poses.div_ceil(4)
}

impl Universe {
    /// Every id a batch of `key` with `poses` poses writes, and one more edge id for the edge
    /// a refused batch adds.
    pub fn of(key: BatchKey, poses: u64) -> Universe {
        Universe {
            node_ids: (TARGET_INDEX..FIRST_POSE_INDEX + poses)
                .map(|index| key.node_id(index))
                .collect(),
            edge_ids: (1..=edge_count(poses) + 1)
                .map(|index| key.edge_id(index))
                .collect(),
        }
    }
}

/// What of one batch is stored: its nodes and edges by id, as the wire carries them. Empty: the
/// batch is absent.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    pub nodes: BTreeMap<u64, v1::Node>,
    pub edges: BTreeMap<u64, v1::Edge>,
}

impl Snapshot {
    /// Nothing of the batch.
    pub fn is_absent(&self) -> bool {
        self.nodes.is_empty() && self.edges.is_empty()
    }

    /// A batch of `key` with `poses` poses, positions drawn from `rng`.
    pub fn generate(key: BatchKey, poses: u64, rng: &mut impl Rng) -> Snapshot {
        let mut snapshot = Snapshot::default();
        let origin = [
            rng.random_range(-500.0..500.0),
            rng.random_range(-500.0..500.0),
        ];
        let target = key.target_id();
        let level = key.node_id(LEVEL_INDEX);
        snapshot.add_node(v1::Node {
            id: target,
            name: format!("crash-{}", key.0),
            semantic_class: "crash-target".to_owned(),
            position: Some(vec3(origin[0], origin[1], 0.0)),
            fields: Some(v1::node::Fields::Target(v1::TargetFields {
                inspection: v1::InspectionStatus::Pending.into(),
                transition_level_id: 0,
            })),
            ..v1::Node::default()
        });
        snapshot.add_node(v1::Node {
            id: level,
            parent_id: target,
            name: "level-0".to_owned(),
            semantic_class: "level".to_owned(),
            position: Some(vec3(origin[0], origin[1], 0.0)),
            fields: Some(v1::node::Fields::Level(v1::LevelFields { index: 0 })),
            ..v1::Node::default()
        });
        let pose_ids: Vec<u64> = (0..poses)
            .map(|pose| key.node_id(FIRST_POSE_INDEX + pose))
            .collect();
        for (pose, &id) in pose_ids.iter().enumerate() {
            snapshot.add_node(v1::Node {
                id,
                parent_id: level,
                name: format!("pose-{pose}"),
                semantic_class: "pose".to_owned(),
                position: Some(vec3(
                    origin[0] + pose as f64 * 0.5,
                    origin[1] + rng.random_range(-1.0..1.0),
                    0.0,
                )),
                fields: Some(v1::node::Fields::Pose(v1::PoseFields {
                    yaw_rad: rng.random_range(-3.0..3.0),
                })),
                attributes: [(
                    "batch".to_owned(),
                    v1::AttrValue {
                        value: Some(v1::attr_value::Value::IntValue(key.0 as i64)),
                    },
                )]
                .into(),
            });
        }
        let mut edge_index = 0;
        let mut next_edge_id = || {
            edge_index += 1;
            key.edge_id(edge_index)
        };
        for pair in pose_ids.windows(2) {
            let relation =
                traversable(rng.random_range(0.5..2.0), v1::TraversalStatus::Traversable);
            snapshot.add_edge(next_edge_id(), pair[0], pair[1], relation);
        }
        for &pose in pose_ids.iter().step_by(3) {
            let relation = v1::edge::Relation::Observational(v1::Observational {
                confidence: rng.random_range(0.0..=1.0),
                distance_m: rng.random_range(0.0..20.0),
            });
            snapshot.add_edge(next_edge_id(), target, pose, relation);
        }
        for &pose in pose_ids.iter().step_by(4) {
            let relation = v1::edge::Relation::Symbolic(v1::Symbolic {
                kind: v1::SymbolicKind::PartOf.into(),
                custom: String::new(),
            });
            snapshot.add_edge(next_edge_id(), pose, target, relation);
        }
        debug_assert_eq!(snapshot.edges.len() as u64, edge_count(poses));
        snapshot
    }

    fn add_node(&mut self, node: v1::Node) {
        self.nodes.insert(node.id, node);
    }

    fn add_edge(&mut self, id: u64, src_id: u64, dst_id: u64, relation: v1::edge::Relation) {
        let edge = v1::Edge {
            id,
            src_id,
            dst_id,
            relation: Some(relation),
            ..Default::default()
        };
        self.edges.insert(id, edge);
    }

    /// The same batch with every node moved and every traversable edge's cost changed: an
    /// update whose half, stored, would be told from either whole.
    pub fn moved(&self, rng: &mut impl Rng) -> Snapshot {
        let mut moved = self.clone();
        let shift = rng.random_range(0.1..1.0);
        for node in moved.nodes.values_mut() {
            if let Some(position) = &mut node.position {
                position.z += shift;
            }
        }
        for edge in moved.edges.values_mut() {
            if let Some(v1::edge::Relation::Traversable(traversable)) = &mut edge.relation {
                traversable.cost += shift;
            }
        }
        moved
    }

    /// The ids of the batch's traversable edges, sorted.
    pub fn traversable_edge_ids(&self) -> Vec<u64> {
        self.edges
            .values()
            .filter(|edge| matches!(edge.relation, Some(v1::edge::Relation::Traversable(_))))
            .map(|edge| edge.id)
            .collect()
    }

    /// The batch with edge `edge_id` set to `status`.
    pub fn with_status(&self, edge_id: u64, status: v1::TraversalStatus) -> Snapshot {
        let mut changed = self.clone();
        if let Some(edge) = changed.edges.get_mut(&edge_id)
            && let Some(v1::edge::Relation::Traversable(traversable)) = &mut edge.relation
        {
            traversable.status = status.into();
        }
        changed
    }

    /// The upserts of every node and edge, nodes first (parents before children).
    pub fn upserts(&self) -> Vec<v1::BatchOp> {
        let nodes = self
            .nodes
            .values()
            .map(|node| v1::batch_op::Op::UpsertNode(node.clone()));
        let edges = self
            .edges
            .values()
            .map(|edge| v1::batch_op::Op::UpsertEdge(edge.clone()));
        nodes
            .chain(edges)
            .map(|op| v1::BatchOp { op: Some(op) })
            .collect()
    }
}

fn vec3(x: f64, y: f64, z: f64) -> v1::Vec3 {
    v1::Vec3 { x, y, z }
}

fn traversable(cost: f64, status: v1::TraversalStatus) -> v1::edge::Relation {
    v1::edge::Relation::Traversable(v1::Traversable {
        cost,
        status: status.into(),
    })
}

/// One batch: its key, the ids it may write, and its content.
#[derive(Clone, Debug)]
pub struct Batch {
    pub key: BatchKey,
    pub universe: Universe,
    pub content: Snapshot,
}

impl Batch {
    /// Batch `sequence` of writer 0, of `poses` poses, its values drawn from `sequence`.
    pub fn numbered(sequence: u64, poses: u64) -> Batch {
        use rand::SeedableRng;
        let key = BatchKey::new(0, sequence);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(sequence);
        Batch {
            key,
            universe: Universe::of(key, poses),
            content: Snapshot::generate(key, poses, &mut rng),
        }
    }

    /// The request that inserts it.
    pub fn request(&self) -> v1::ApplyBatchRequest {
        batch_request(self.content.upserts(), "insert")
    }
}

/// A batch request of `ops`.
pub fn batch_request(ops: Vec<v1::BatchOp>, reason: &str) -> v1::ApplyBatchRequest {
    v1::ApplyBatchRequest {
        session: SESSION.to_owned(),
        reason: reason.to_owned(),
        ops,
    }
}

/// The upserts of `content` and, last, an edge to a node that does not exist: a batch the
/// store refuses whole.
pub fn refused_ops(key: BatchKey, content: &Snapshot) -> Vec<v1::BatchOp> {
    let mut ops = content.upserts();
    let dangling = v1::Edge {
        id: key.edge_id(content.edges.len() as u64 + 1),
        src_id: key.target_id(),
        dst_id: key.node_id(IDS_PER_BATCH - 1),
        relation: Some(v1::edge::Relation::Symbolic(v1::Symbolic {
            kind: v1::SymbolicKind::Adjacent.into(),
            custom: String::new(),
        })),
        ..Default::default()
    };
    ops.push(v1::BatchOp {
        op: Some(v1::batch_op::Op::UpsertEdge(dangling)),
    });
    ops
}

/// A cascade delete of the batch's target: the whole batch.
pub fn delete_ops(key: BatchKey) -> Vec<v1::BatchOp> {
    vec![v1::BatchOp {
        op: Some(v1::batch_op::Op::DeleteNodeCascadeId(key.target_id())),
    }]
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn a_batch_writes_only_ids_of_its_universe_and_names_its_writer() {
        let key = BatchKey::new(2, 17);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let snapshot = Snapshot::generate(key, 10, &mut rng);
        let universe = Universe::of(key, 10);
        assert!(
            snapshot
                .nodes
                .keys()
                .all(|id| universe.node_ids.contains(id))
        );
        assert!(
            snapshot
                .edges
                .keys()
                .all(|id| universe.edge_ids.contains(id))
        );
        assert_eq!(universe.node_ids.len(), 12);
        assert!(
            snapshot
                .nodes
                .keys()
                .chain(snapshot.edges.keys())
                .all(|&id| BatchKey::of_id(id) == key)
        );
        assert_eq!(key.to_string(), "writer 2 batch 17");
    }
}
