//! The store behaves like a plain in-memory model, across random batches and reopens, and
//! every index equals one recomputed from the primary data.

use std::collections::{BTreeMap, BTreeSet};

use proptest::prelude::*;
use spade_model::{
    Edge, EdgeId, InspectionStatus, Layer, LayerFields, Node, NodeId, Relation, RelationKind,
    Scope, SymbolicKind, TaskMode, TraversalStatus,
};
use spade_storage::{Op, Store, WriteBatch};

/// Node ids by layer: a small id space, so that batches collide.
const TARGETS: std::ops::RangeInclusive<u64> = 1..=3;
const LEVELS: std::ops::RangeInclusive<u64> = 4..=8;
const POSES: std::ops::RangeInclusive<u64> = 9..=16;
const FEATURES: std::ops::RangeInclusive<u64> = 17..=21;
const EDGES: std::ops::RangeInclusive<u64> = 1..=24;

fn layer_of(id: u64) -> Layer {
    if TARGETS.contains(&id) {
        Layer::Target
    } else if LEVELS.contains(&id) {
        Layer::Level
    } else if POSES.contains(&id) {
        Layer::Pose
    } else {
        Layer::Feature
    }
}

fn parent_range(layer: Layer) -> Option<std::ops::RangeInclusive<u64>> {
    match layer {
        Layer::Target => None,
        Layer::Level => Some(TARGETS),
        Layer::Pose => Some(LEVELS),
        Layer::Feature => Some(POSES),
    }
}

/// The parent a node of id `id` normally has: spread round-robin over the layer above.
fn usual_parent(id: u64) -> Option<NodeId> {
    let range = parent_range(layer_of(id))?;
    let span = range.end() - range.start() + 1;
    Some(NodeId(range.start() + id % span))
}

fn fields_of(id: u64, transition: Option<NodeId>) -> LayerFields {
    match layer_of(id) {
        Layer::Target => LayerFields::Target {
            inspection: InspectionStatus::Pending,
            transition_level: transition,
        },
        Layer::Level => LayerFields::Level { index: 0 },
        Layer::Pose => LayerFields::Pose { yaw_rad: 0.5 },
        Layer::Feature => LayerFields::Feature,
    }
}

/// A well-formed node: the usual parent and a name of its own.
fn usual_node(id: u64) -> Node {
    Node::with_fields(
        NodeId(id),
        usual_parent(id),
        &format!("n{id}"),
        ["building", "car", "window"][(id % 3) as usize],
        [id as f64, 0.0, 0.0],
        fields_of(id, None),
    )
}

/// Upserts of every node, parents first: the batch each case starts from.
fn seed_batch() -> Vec<Op> {
    (1..=*FEATURES.end())
        .map(|id| Op::UpsertNode(usual_node(id)))
        .collect()
}

fn node_strategy() -> impl Strategy<Value = Node> {
    (
        1u64..=*FEATURES.end(),
        prop_oneof![12 => Just(None), 1 => (0u64..=*FEATURES.end()).prop_map(Some)],
        prop_oneof![12 => Just(None), 1 => prop::sample::select(vec!["a", "b"]).prop_map(Some)],
        prop::sample::select(vec!["building", "car", "window"]),
        prop_oneof![40 => -50.0..50.0f64, 1 => Just(f64::NAN)],
        prop::option::weighted(0.2, 0u64..3),
    )
        .prop_map(|(id, odd_parent, odd_name, class, x, transition)| {
            let mut node = usual_node(id);
            if let Some(parent) = odd_parent {
                node.parent = Some(NodeId(parent)).filter(|_| node.layer() != Layer::Target);
            }
            if let Some(name) = odd_name {
                node.name = name.to_owned();
            }
            node.class = class.to_owned();
            node.position[0] = x;
            // a level of this target, usually: levels 4..=8 go round-robin over targets 1..=3
            let transition = transition.map(|k| NodeId(*LEVELS.start() + (id + 2) % 3 + 3 * k));
            node.fields = fields_of(id, transition);
            node
        })
}

/// Two distinct ids of `range`.
fn distinct_pair(range: std::ops::RangeInclusive<u64>) -> impl Strategy<Value = (u64, u64)> {
    let span = range.end() - range.start() + 1;
    (range, 1..span).prop_map(move |(src, step)| (src, src + step))
}

fn edge_strategy() -> impl Strategy<Value = Edge> {
    let wrap = |range: std::ops::RangeInclusive<u64>| {
        let (low, span) = (*range.start(), range.end() - range.start() + 1);
        distinct_pair(range).prop_map(move |(src, dst)| (src, low + (dst - low) % span))
    };
    let same_layer = prop_oneof![wrap(TARGETS), wrap(LEVELS), wrap(POSES)];
    let weight = prop_oneof![60 => 0.0..20.0f64, 1 => Just(-1.0)];
    let traversable = (same_layer, weight.clone(), prop::bool::weighted(0.2)).prop_map(
        |((src, dst), cost, blocked)| {
            let status = if blocked {
                TraversalStatus::Blocked
            } else {
                TraversalStatus::Traversable
            };
            (src, dst, Relation::Traversable { cost, status })
        },
    );
    let symbolic = wrap(1..=*FEATURES.end()).prop_map(|(src, dst)| {
        let kind = SymbolicKind::Adjacent;
        (src, dst, Relation::Symbolic { kind })
    });
    let observational = (prop_oneof![(POSES, FEATURES), wrap(TARGETS)], weight).prop_map(
        |((src, dst), distance)| {
            let relation = Relation::Observational {
                confidence: 0.5,
                distance,
            };
            (src, dst, relation)
        },
    );
    // now and then anything at all, mostly refused
    let anything = (1u64..=*FEATURES.end(), 1u64..=*FEATURES.end())
        .prop_map(|(src, dst)| (src, dst, Relation::traversable(1.0)));
    (
        EDGES,
        prop_oneof![8 => traversable, 4 => symbolic, 4 => observational, 1 => anything],
    )
        .prop_map(|(id, (src, dst, relation))| {
            Edge::new(EdgeId(id), NodeId(src), NodeId(dst), relation)
        })
}

fn op_strategy() -> impl Strategy<Value = Op> {
    prop_oneof![
        6 => node_strategy().prop_map(Op::UpsertNode),
        6 => edge_strategy().prop_map(Op::UpsertEdge),
        1 => (1u64..=*FEATURES.end(), any::<bool>())
            .prop_map(|(id, cascade)| Op::DeleteNode { node_id: NodeId(id), cascade }),
        2 => EDGES.prop_map(|id| Op::DeleteEdge { edge_id: EdgeId(id) }),
    ]
}

/// The in-memory model: two maps, and the rules written as plainly as possible.
#[derive(Clone, Default, Debug)]
struct Model {
    nodes: BTreeMap<NodeId, Node>,
    edges: BTreeMap<EdgeId, Edge>,
}

impl Model {
    /// The state after `ops`, or `None` if the store must refuse them.
    fn apply(&self, ops: &[Op]) -> Option<Model> {
        let mut next = self.clone();
        for op in ops {
            match op {
                Op::UpsertNode(node) => {
                    let finite = node.position.iter().all(|value| value.is_finite());
                    let right_parent = node.parent.is_some() == (node.layer() != Layer::Target);
                    if !finite || !right_parent {
                        return None;
                    }
                    next.nodes.insert(node.id, node.clone());
                }
                Op::DeleteNode { node_id, cascade } => {
                    if !next.nodes.contains_key(node_id) {
                        // deleting again what this batch deleted is a no-op
                        self.nodes.get(node_id)?;
                        continue;
                    }
                    if *cascade {
                        next.delete_subtree(*node_id);
                    } else {
                        next.nodes.remove(node_id);
                    }
                }
                Op::UpsertEdge(edge) => {
                    let weight_ok = match &edge.relation {
                        Relation::Symbolic { .. } => true,
                        Relation::Traversable { cost, .. } => *cost >= 0.0,
                        Relation::Observational { distance, .. } => *distance >= 0.0,
                    };
                    if !weight_ok || edge.src == edge.dst {
                        return None;
                    }
                    next.edges.insert(edge.id, edge.clone());
                }
                Op::DeleteEdge { edge_id } => {
                    if next.edges.remove(edge_id).is_none() {
                        self.edges.get(edge_id)?;
                    }
                }
            }
        }
        next.is_valid_after(self).then_some(next)
    }

    fn delete_subtree(&mut self, root: NodeId) {
        let mut doomed = BTreeSet::from([root]);
        loop {
            let more: Vec<NodeId> = self
                .nodes
                .values()
                .filter(|node| node.parent.is_some_and(|p| doomed.contains(&p)))
                .map(|node| node.id)
                .filter(|id| !doomed.contains(id))
                .collect();
            if more.is_empty() {
                break;
            }
            doomed.extend(more);
        }
        self.nodes.retain(|id, _| !doomed.contains(id));
        self.edges
            .retain(|_, edge| !doomed.contains(&edge.src) && !doomed.contains(&edge.dst));
    }

    fn is_valid_after(&self, before: &Model) -> bool {
        let mut names = BTreeSet::new();
        for node in self.nodes.values() {
            if let Some(old) = before.nodes.get(&node.id)
                && old.parent != node.parent
            {
                return false;
            }
            if let Some(parent) = node.parent {
                match self.nodes.get(&parent) {
                    Some(parent) if Some(parent.layer()) == node.layer().parent_layer() => {}
                    _ => return false,
                }
            }
            if !names.insert((node.parent, node.name.clone())) {
                return false;
            }
            if let LayerFields::Target {
                transition_level: Some(level),
                ..
            } = node.fields
            {
                match self.nodes.get(&level) {
                    Some(level) if level.parent == Some(node.id) => {}
                    _ => return false,
                }
            }
        }
        self.edges.values().all(|edge| {
            match (self.nodes.get(&edge.src), self.nodes.get(&edge.dst)) {
                (Some(src), Some(dst)) => edge.relation.kind().allows(src.layer(), dst.layer()),
                _ => false,
            }
        })
    }

    fn ancestry(&self, node: NodeId) -> Vec<NodeId> {
        let mut chain = vec![node];
        while let Some(parent) = chain.last().and_then(|last| self.nodes.get(last)?.parent) {
            chain.push(parent);
        }
        chain
    }

    fn projection(&self, scope: Scope, mode: TaskMode) -> Vec<Edge> {
        let mut edges: Vec<Edge> = self
            .edges
            .values()
            .filter(|edge| mode.relations().contains(&edge.relation.kind()))
            .filter(|edge| {
                Scope::of_edge(&self.ancestry(edge.src), &self.ancestry(edge.dst)) == Some(scope)
            })
            .cloned()
            .collect();
        edges.sort_by_key(|edge| (edge.relation.kind().code(), edge.id));
        edges
    }

    fn scopes(&self) -> BTreeSet<Scope> {
        let mut scopes: BTreeSet<Scope> = self
            .edges
            .values()
            .filter_map(|edge| Scope::of_edge(&self.ancestry(edge.src), &self.ancestry(edge.dst)))
            .collect();
        scopes.insert(Scope::Global);
        scopes.extend(self.nodes.keys().map(|id| Scope::Within(*id)));
        scopes
    }
}

fn assert_store_matches(store: &Store, model: &Model) {
    let nodes: Vec<Node> = store.nodes().collect::<Result<_, _>>().expect("nodes");
    let edges: Vec<Edge> = store.edges().collect::<Result<_, _>>().expect("edges");
    assert_eq!(nodes, model.nodes.values().cloned().collect::<Vec<_>>());
    assert_eq!(edges, model.edges.values().cloned().collect::<Vec<_>>());

    let report = store.check_consistency().expect("check");
    assert!(report.is_consistent(), "{report:#?}");

    for scope in model.scopes() {
        let children: Vec<NodeId> = model
            .nodes
            .values()
            .filter(|node| node.member_of() == scope)
            .map(|node| node.id)
            .collect();
        assert_eq!(
            store.children(scope).expect("children"),
            children,
            "{scope}"
        );
        for mode in TaskMode::ALL {
            assert_eq!(
                store.project(scope, mode).expect("project").edges,
                model.projection(scope, mode),
                "{scope} {mode}"
            );
            let snapshot = store.snapshot(scope, mode).expect("snapshot");
            let arcs = snapshot.graph().expect("valid").targets.len();
            assert_eq!(
                arcs,
                2 * model.projection(scope, mode).len(),
                "{scope} {mode}"
            );
        }
    }
    for node in model.nodes.values() {
        assert_eq!(
            store
                .child_by_name(node.member_of(), &node.name)
                .expect("name"),
            Some(node.id)
        );
    }
    for class in ["building", "car", "window"] {
        let want: Vec<NodeId> = model
            .nodes
            .values()
            .filter(|node| node.class == class)
            .map(|node| node.id)
            .collect();
        assert_eq!(store.nodes_by_class(class).expect("class"), want);
    }
    let counts = store.counts().expect("counts");
    for relation in RelationKind::ALL {
        let want = model
            .edges
            .values()
            .filter(|edge| edge.relation.kind() == relation)
            .count() as u64;
        assert_eq!(counts.edges_of(relation), want);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn store_equals_the_in_memory_model(
        batches in prop::collection::vec(
            (prop::collection::vec(op_strategy(), 1..8), any::<bool>()),
            1..16,
        )
    ) {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut store = spade_migrations::open(dir.path()).expect("open");
        let mut model = Model::default();
        // The revision and the nodes revision the store must report, and a value derived from
        // the nodes (their ids) that is kept as a derived cache: whenever its stamp equals the
        // nodes revision it must be the value of the current nodes.
        let (mut revision, mut nodes_revision) = (0u64, 0u64);
        let mut accepted = 0;
        let seed = (seed_batch(), false);
        for (ops, reopen) in std::iter::once(seed).chain(batches) {
            let mut batch = WriteBatch::new("proptest");
            for op in &ops {
                batch.push(op.clone());
            }
            let expected = model.apply(&ops);
            let result = store.apply(&batch);
            match (&expected, &result) {
                (Some(next), Ok(_)) => {
                    if next.nodes != model.nodes || next.edges != model.edges {
                        revision += 1;
                    }
                    if next.nodes != model.nodes {
                        nodes_revision = revision;
                    }
                    model = next.clone();
                    accepted += 1;
                }
                (None, Err(_)) => {}
                (Some(_), Err(error)) => panic!("store refused a valid batch: {error}\n{ops:#?}"),
                (None, Ok(commit)) => panic!("store took an invalid batch ({commit:?})\n{ops:#?}"),
            }
            if reopen {
                drop(store);
                store = spade_migrations::open(dir.path()).expect("reopen");
            }
            assert_store_matches(&store, &model);
            assert_eq!(store.revision().expect("revision"), revision);
            assert_eq!(store.nodes_revision().expect("nodes revision"), nodes_revision);
            let ids: Vec<u64> = model.nodes.keys().map(|id| id.0).collect();
            match store.get_derived::<Vec<u64>>("node-ids").expect("derived") {
                Some((stamp, stored)) if stamp == nodes_revision => assert_eq!(stored, ids),
                Some(_) | None => store
                    .put_derived("node-ids", nodes_revision, &ids)
                    .expect("put derived"),
            }
        }
        if std::env::var_os("SPADE_PROPTEST_VERBOSE").is_some() {
            eprintln!("accepted {accepted} batches");
        }
    }
}
