//! What the irregular cities are for: maps shaped like real ones, with Level-0s in pieces,
//! dead ends, levels and targets without poses, z changes and crossings without a
//! Target-Target edge, and still a valid 3DLSG.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use spade_model::{Layer, NodeId, Relation, Scope};
use spade_sim::{City, IrregularConfig};

fn irregular(targets: usize, seed: u64) -> City {
    City::irregular(&IrregularConfig {
        targets,
        seed,
        extra_edges: 1,
    })
}

/// Union-find root.
fn root(parent: &mut HashMap<NodeId, NodeId>, node: NodeId) -> NodeId {
    let mut at = node;
    while let Some(&up) = parent.get(&at) {
        if up == at {
            break;
        }
        at = up;
    }
    parent.insert(node, at);
    at
}

/// What the city's shape is made of, counted.
#[derive(Debug, Default)]
struct Shape {
    level0_in_pieces: usize,
    targets_without_poses: usize,
    levels_without_poses: usize,
    dead_ends: usize,
    poses_off_the_ground: usize,
    crossing_pairs: usize,
    crossing_pairs_without_target_edge: usize,
}

fn shape(city: &City) -> Shape {
    let by_id: HashMap<NodeId, _> = city.nodes.iter().map(|node| (node.id, node)).collect();
    let parent_of = |id: NodeId| by_id.get(&id).and_then(|node| node.parent);
    let target_of_pose = |pose: NodeId| parent_of(pose).and_then(parent_of);
    let mut shape = Shape::default();
    let mut poses_of_level: BTreeMap<NodeId, Vec<NodeId>> = BTreeMap::new();
    let mut poses_of_target: BTreeMap<NodeId, usize> = BTreeMap::new();
    for node in &city.nodes {
        match node.layer() {
            Layer::Target => {
                poses_of_target.entry(node.id).or_default();
            }
            Layer::Level => {
                poses_of_level.entry(node.id).or_default();
            }
            Layer::Pose => {
                let level = node.parent.expect("a pose has a level");
                poses_of_level.entry(level).or_default().push(node.id);
                if let Some(target) = parent_of(level) {
                    *poses_of_target.entry(target).or_default() += 1;
                }
                let level_z = by_id[&level].position[2];
                if (node.position[2] - level_z - spade_sim::POSE_HEIGHT_M).abs() > 1.0 {
                    shape.poses_off_the_ground += 1;
                }
            }
            Layer::Feature => {}
        }
    }
    shape.targets_without_poses = poses_of_target.values().filter(|n| **n == 0).count();
    shape.levels_without_poses = poses_of_level.values().filter(|p| p.is_empty()).count();
    let mut degree: HashMap<NodeId, usize> = HashMap::new();
    let mut union: HashMap<NodeId, NodeId> = HashMap::new();
    let mut crossings: BTreeSet<(NodeId, NodeId)> = BTreeSet::new();
    let mut target_edges: BTreeSet<(NodeId, NodeId)> = BTreeSet::new();
    for edge in &city.edges {
        let Relation::Traversable { .. } = edge.relation else {
            continue;
        };
        let (a, b) = (by_id[&edge.src], by_id[&edge.dst]);
        match (a.layer(), b.layer()) {
            (Layer::Pose, Layer::Pose) => {
                *degree.entry(a.id).or_default() += 1;
                *degree.entry(b.id).or_default() += 1;
                if a.parent == b.parent {
                    let (ra, rb) = (root(&mut union, a.id), root(&mut union, b.id));
                    union.insert(ra, rb);
                }
                let (ta, tb) = (target_of_pose(a.id), target_of_pose(b.id));
                if let (Some(ta), Some(tb)) = (ta, tb)
                    && ta != tb
                {
                    crossings.insert((ta.min(tb), ta.max(tb)));
                }
            }
            (Layer::Target, Layer::Target) => {
                target_edges.insert((a.id.min(b.id), a.id.max(b.id)));
            }
            _ => {}
        }
    }
    shape.dead_ends = degree.values().filter(|d| **d == 1).count();
    for (level, poses) in &poses_of_level {
        let is_level0 = by_id[level].name == "level-0";
        let pieces: BTreeSet<NodeId> = poses.iter().map(|pose| root(&mut union, *pose)).collect();
        if is_level0 && pieces.len() > 1 {
            shape.level0_in_pieces += 1;
        }
    }
    shape.crossing_pairs = crossings.len();
    shape.crossing_pairs_without_target_edge = crossings.difference(&target_edges).count();
    assert!(
        target_edges.is_subset(&crossings),
        "a Target-Target edge without crossings"
    );
    shape
}

#[test]
fn an_irregular_city_is_deterministic_and_a_valid_3dlsg() {
    let city = irregular(60, 3);
    assert_eq!(city, irregular(60, 3));
    assert_ne!(city, irregular(60, 4));
    let ids: BTreeSet<NodeId> = city.nodes.iter().map(|node| node.id).collect();
    assert_eq!(ids.len(), city.nodes.len(), "ids are unique");
    let mut names: BTreeSet<(Scope, &str)> = BTreeSet::new();
    for node in &city.nodes {
        if let Some(parent) = node.parent {
            assert!(ids.contains(&parent), "{} has no parent {parent}", node.id);
        }
        assert!(
            names.insert((node.member_of(), node.name.as_str())),
            "name {} repeats in {}",
            node.name,
            node.member_of()
        );
    }
    for edge in &city.edges {
        assert!(ids.contains(&edge.src) && ids.contains(&edge.dst));
        assert_ne!(edge.src, edge.dst, "edge {} is a loop", edge.id);
        assert!(edge.relation.weight() >= 0.0);
    }
}

#[test]
fn an_irregular_city_has_what_real_maps_have() {
    let shape = shape(&irregular(200, 11));
    println!("{shape:?}");
    assert!(shape.level0_in_pieces >= 20, "{shape:?}");
    assert!(shape.targets_without_poses >= 1, "{shape:?}");
    assert!(shape.levels_without_poses >= 1, "{shape:?}");
    assert!(shape.dead_ends >= 10, "{shape:?}");
    assert!(shape.poses_off_the_ground >= 3, "{shape:?}");
    assert!(shape.crossing_pairs_without_target_edge >= 1, "{shape:?}");
}
