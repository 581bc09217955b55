//! What a user of a generated city relies on: determinism, a valid 3DLSG, connected targets,
//! crossings for every summary edge, and exactly `K` extra edges per traversable edge.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::time::Instant;

use proptest::prelude::*;
use spade_model::{
    InspectionStatus, Layer, LayerFields, Node, NodeId, Relation, RelationKind, Scope,
    SymbolicKind, TraversalStatus,
};
use spade_sim::{City, CityConfig};

fn city(targets: usize, seed: u64, extra_edges: u32) -> City {
    City::generate(&CityConfig {
        targets,
        seed,
        extra_edges,
    })
}

fn node_by_id(city: &City, id: NodeId) -> &Node {
    let index = usize::try_from(id.0).unwrap_or(usize::MAX).wrapping_sub(1);
    let node = city
        .nodes
        .get(index)
        .unwrap_or_else(|| panic!("no node {id}"));
    assert_eq!(node.id, id, "node {id} is not at index {index}");
    node
}

/// The node itself first, its Target last.
fn ancestry(city: &City, id: NodeId) -> Vec<NodeId> {
    let mut path = vec![id];
    let mut current = node_by_id(city, id);
    while let Some(parent) = current.parent {
        path.push(parent);
        current = node_by_id(city, parent);
    }
    path
}

fn scope_of(city: &City, a: NodeId, b: NodeId) -> Scope {
    Scope::of_edge(&ancestry(city, a), &ancestry(city, b))
        .unwrap_or_else(|| panic!("edge {a}-{b} has no scope"))
}

fn is_parent_child(relation: &Relation) -> bool {
    matches!(
        relation,
        Relation::Symbolic {
            kind: SymbolicKind::ParentChild
        }
    )
}

/// Every structural and per-edge rule of a city; panics on the first broken one.
fn assert_valid(city: &City) {
    let mut names = HashSet::new();
    for (index, node) in city.nodes.iter().enumerate() {
        assert_eq!(
            node.id.0,
            index as u64 + 1,
            "node ids are sequential from 1"
        );
        assert!(node.position.iter().all(|c| c.is_finite()), "{node:?}");
        assert!(
            names.insert((node.parent, node.name.clone())),
            "sibling names unique: {node:?}"
        );
        match (node.parent, node.layer().parent_layer()) {
            (None, None) => {}
            (Some(parent), Some(layer)) => {
                assert!(parent < node.id, "parent before child: {node:?}");
                assert_eq!(node_layer(city, parent), layer, "{node:?}");
            }
            (parent, layer) => panic!("{node:?} has parent {parent:?}, wants {layer:?}"),
        }
        match &node.fields {
            LayerFields::Target {
                inspection,
                transition_level,
            } => {
                assert_eq!(*inspection, InspectionStatus::Pending);
                assert_eq!(node.position[2], 0.0);
                let level = node_by_id(city, transition_level.unwrap_or(NodeId(0)));
                assert_eq!(level.parent, Some(node.id), "transition level is a child");
                assert_eq!(level.fields, LayerFields::Level { index: 0 });
            }
            LayerFields::Level { index } => {
                assert!(*index >= 0);
                assert_eq!(node.name, format!("level-{index}"));
            }
            LayerFields::Pose { yaw_rad } => {
                assert!(yaw_rad.is_finite());
                assert!(node.name.starts_with("pose-"), "{node:?}");
            }
            LayerFields::Feature => {
                assert!(
                    node.name.starts_with(&format!("{}-", node.class)),
                    "{node:?}"
                );
            }
        }
    }

    let mut parent_child = HashMap::new();
    let mut observed_from = HashMap::new();
    let mut traversable_pairs = HashSet::new();
    let mut crossings = Vec::new();
    for (index, edge) in city.edges.iter().enumerate() {
        assert_eq!(
            edge.id.0,
            index as u64 + 1,
            "edge ids are sequential from 1"
        );
        assert_ne!(edge.src, edge.dst, "no self-loops: {edge:?}");
        let (src_layer, dst_layer) = (node_layer(city, edge.src), node_layer(city, edge.dst));
        assert!(
            edge.relation.kind().allows(src_layer, dst_layer),
            "{edge:?} joins {src_layer} and {dst_layer}"
        );
        let scope = scope_of(city, edge.src, edge.dst);
        match &edge.relation {
            Relation::Symbolic { kind } => match kind {
                SymbolicKind::ParentChild => {
                    assert_eq!(
                        node_by_id(city, edge.dst).parent,
                        Some(edge.src),
                        "{edge:?}"
                    );
                    *parent_child.entry(edge.dst).or_insert(0) += 1;
                }
                SymbolicKind::Adjacent | SymbolicKind::SameClass => {}
                SymbolicKind::PartOf | SymbolicKind::Custom(_) => panic!("unexpected {edge:?}"),
            },
            Relation::Traversable { cost, status } => {
                assert!(cost.is_finite() && *cost >= 0.0, "{edge:?}");
                assert_eq!(*status, TraversalStatus::Traversable);
                match scope {
                    Scope::Global | Scope::Within(_) => {
                        traversable_pairs.insert(Scope::between(edge.src, edge.dst));
                    }
                    Scope::Between(a, b) => crossings.push((a, b)),
                }
            }
            Relation::Observational {
                confidence,
                distance,
            } => {
                assert!((0.0..=1.0).contains(confidence), "{edge:?}");
                assert!(distance.is_finite() && *distance >= 0.0, "{edge:?}");
                if dst_layer == Layer::Feature {
                    assert_eq!(
                        node_by_id(city, edge.dst).parent,
                        Some(edge.src),
                        "{edge:?}"
                    );
                    assert!(*confidence >= 0.5, "{edge:?}");
                    *observed_from.entry(edge.dst).or_insert(0) += 1;
                }
            }
        }
    }
    for node in &city.nodes {
        let structural = usize::from(node.parent.is_some());
        assert_eq!(parent_child.get(&node.id).copied().unwrap_or(0), structural);
        let observed = usize::from(node.layer() == Layer::Feature);
        assert_eq!(observed_from.get(&node.id).copied().unwrap_or(0), observed);
    }
    // A crossing realises a Level-Level or Target-Target edge, and each of those is realised.
    let crossed: HashSet<Scope> = crossings
        .iter()
        .map(|&(a, b)| Scope::between(a, b))
        .collect();
    for pair in &crossed {
        assert!(
            traversable_pairs.contains(pair),
            "crossing {pair} realises no edge"
        );
    }
    for edge in &city.edges {
        let summary = matches!(edge.relation, Relation::Traversable { .. })
            && matches!(node_layer(city, edge.src), Layer::Target | Layer::Level);
        if summary {
            let pair = Scope::between(edge.src, edge.dst);
            assert!(crossed.contains(&pair), "{edge:?} has no pose crossing");
        }
    }
}

fn node_layer(city: &City, id: NodeId) -> Layer {
    node_by_id(city, id).layer()
}

/// Per scope: (traversable, symbolic but not parent-child, observational) edges.
fn per_scope(city: &City) -> BTreeMap<Scope, [usize; 3]> {
    let mut counts: BTreeMap<Scope, [usize; 3]> = BTreeMap::new();
    for edge in &city.edges {
        let slot = match &edge.relation {
            Relation::Traversable { .. } => 0,
            Relation::Symbolic { .. } if is_parent_child(&edge.relation) => continue,
            Relation::Symbolic { .. } => 1,
            Relation::Observational { .. } => 2,
        };
        counts
            .entry(scope_of(city, edge.src, edge.dst))
            .or_default()[slot] += 1;
    }
    counts
}

/// Each traversable edge brings exactly `K` extras in its own scope: Observational in the
/// target graph, Symbolic elsewhere; everything else is the same as in the city without extras.
fn assert_extras(city: &City) {
    let k = city.config.extra_edges as usize;
    let base = City::generate(&CityConfig {
        extra_edges: 0,
        ..city.config
    });
    assert_eq!(base.nodes, city.nodes, "geometry does not depend on K");
    let traversable = |city: &City| -> Vec<_> {
        city.edges
            .iter()
            .filter(|edge| edge.relation.kind() == RelationKind::Traversable)
            .map(|edge| (edge.src, edge.dst, edge.relation.clone()))
            .collect()
    };
    assert_eq!(traversable(&base), traversable(city));

    let (with, without) = (per_scope(city), per_scope(&base));
    let scopes: HashSet<&Scope> = with.keys().chain(without.keys()).collect();
    for scope in scopes {
        let [trav, sym, obs] = with.get(scope).copied().unwrap_or_default();
        let [base_trav, base_sym, base_obs] = without.get(scope).copied().unwrap_or_default();
        assert_eq!(trav, base_trav);
        assert_eq!(base_sym, 0, "no extras without K");
        if *scope == Scope::Global {
            assert_eq!((sym, obs), (0, base_obs + k * trav), "{scope}");
        } else {
            assert_eq!((sym, obs), (k * trav, base_obs), "{scope}");
        }
    }
    let (counts, base_counts) = (city.counts(), base.counts());
    let extra_edges = counts.total_edges() - base_counts.total_edges();
    assert_eq!(extra_edges, k * counts.edges_of(RelationKind::Traversable));
}

fn assert_targets_connected(city: &City) {
    let targets: Vec<NodeId> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Target)
        .map(|node| node.id)
        .collect();
    let mut root: HashMap<NodeId, NodeId> = targets.iter().map(|&id| (id, id)).collect();
    fn find(root: &mut HashMap<NodeId, NodeId>, mut id: NodeId) -> NodeId {
        while root[&id] != id {
            id = root[&id];
        }
        id
    }
    for edge in &city.edges {
        if edge.relation.kind() == RelationKind::Traversable
            && node_layer(city, edge.src) == Layer::Target
        {
            let (a, b) = (find(&mut root, edge.src), find(&mut root, edge.dst));
            root.insert(a, b);
        }
    }
    let components: HashSet<NodeId> = targets.iter().map(|&id| find(&mut root, id)).collect();
    assert!(components.len() <= 1, "{} components", components.len());
}

#[test]
fn same_config_gives_the_same_city_and_another_seed_another() {
    let first = city(40, 11, 3);
    let again = city(40, 11, 3);
    assert_eq!(format!("{first:?}"), format!("{again:?}"));
    let other = city(40, 12, 3);
    assert_ne!(first.nodes, other.nodes);
}

#[test]
fn a_city_is_a_valid_3dlsg() {
    for (targets, seed, k) in [(50, 1, 0), (50, 2, 2), (23, 3, 5)] {
        let city = city(targets, seed, k);
        assert_valid(&city);
        assert_targets_connected(&city);
        assert_extras(&city);
        assert_eq!(city.counts().nodes_in(Layer::Target), targets);
    }
}

#[test]
fn every_target_target_edge_has_a_crossing_between_its_ground_poses() {
    let city = city(30, 5, 1);
    let mut checked = 0;
    for edge in &city.edges {
        let Relation::Traversable { cost, .. } = edge.relation else {
            continue;
        };
        if node_layer(&city, edge.src) != Layer::Target {
            continue;
        }
        let crossing = city.edges.iter().find(|other| {
            other.relation.kind() == RelationKind::Traversable
                && scope_of(&city, other.src, other.dst) == Scope::between(edge.src, edge.dst)
        });
        let Some(crossing) = crossing else {
            panic!("{edge:?} has no crossing");
        };
        for end in [crossing.src, crossing.dst] {
            let pose = node_by_id(&city, end);
            let level = node_by_id(&city, pose.parent.unwrap_or(NodeId(0)));
            assert_eq!(pose.layer(), Layer::Pose);
            assert_eq!(level.fields, LayerFields::Level { index: 0 });
        }
        // The summary costs the centre distance; the crossing saves the two ring radii.
        let crossing_cost = crossing.relation.weight();
        assert!(crossing_cost < cost && cost - crossing_cost <= 20.0 + 1e-9);
        checked += 1;
    }
    assert!(
        checked >= 30 - 1,
        "a connected city of 30 targets has >= 29 summaries"
    );
}

#[test]
fn levels_are_stacked_and_joined_through_pose_0() {
    let city = city(20, 8, 0);
    for edge in &city.edges {
        if edge.relation.kind() != RelationKind::Traversable
            || node_layer(&city, edge.src) != Layer::Level
        {
            continue;
        }
        let (below, above) = (node_by_id(&city, edge.src), node_by_id(&city, edge.dst));
        let (LayerFields::Level { index: low }, LayerFields::Level { index: high }) =
            (&below.fields, &above.fields)
        else {
            panic!("{edge:?}");
        };
        assert_eq!(low + 1, *high);
        assert_eq!(above.position[2] - below.position[2], 3.0);
        let crossing = city.edges.iter().find(|other| {
            other.relation == edge.relation
                && scope_of(&city, other.src, other.dst) == Scope::between(below.id, above.id)
        });
        let Some(crossing) = crossing else {
            panic!("{edge:?} has no pose crossing of the same cost");
        };
        assert_eq!(node_by_id(&city, crossing.src).name, "pose-0");
        assert_eq!(node_by_id(&city, crossing.dst).name, "pose-0");
    }
}

#[test]
fn empty_and_single_target_cities() {
    let empty = city(0, 1, 4);
    assert!(empty.nodes.is_empty() && empty.edges.is_empty());
    for seed in 0..5 {
        let single = city(1, seed, 2);
        assert_valid(&single);
        assert_extras(&single);
        assert!(
            single
                .edges
                .iter()
                .all(|edge| node_layer(&single, edge.src) != Layer::Target
                    || edge.relation.kind() == RelationKind::Symbolic)
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn any_small_city_is_valid(targets in 0_usize..30, seed: u64, extra_edges in 0_u32..4) {
        let city = city(targets, seed, extra_edges);
        assert_valid(&city);
        assert_targets_connected(&city);
        assert_extras(&city);
    }
}

/// `cargo test --release -p spade-sim -- --ignored --nocapture`
#[test]
#[ignore = "timing report, run in release"]
fn generation_timing() {
    for targets in [100, 1_000, 10_000] {
        for extra_edges in [0, 2, 8] {
            let start = Instant::now();
            let city = city(targets, 42, extra_edges);
            let seconds = start.elapsed().as_secs_f64();
            println!(
                "targets {targets:>6} K {extra_edges}: {seconds:.3} s, {}",
                city.counts()
            );
        }
    }
}

#[test]
fn ten_thousand_targets_are_about_a_million_nodes() {
    let counts = city(10_000, 42, 0).counts();
    let nodes = counts.total_nodes();
    assert!((950_000..=1_050_000).contains(&nodes), "{counts}");
    for seed in [1, 2, 3] {
        let per_target = city(1_000, seed, 0).counts().total_nodes() as f64 / 1_000.0;
        assert!(
            (95.0..=105.0).contains(&per_target),
            "seed {seed}: {per_target}"
        );
    }
}
