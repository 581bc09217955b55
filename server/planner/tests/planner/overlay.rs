//! The exact planner's overlay: customised incrementally after any sequence of batches and
//! status writes, it equals the overlay built from scratch, and plans on it stay exact.

use proptest::prelude::*;
use proptest::test_runner::Config;
use spade_model::{Edge, EdgeId, Layer, Node, NodeId, Relation, TraversalStatus};
use spade_planner::{MemoryChange, MemoryScene, Overlay, PlanOptions, Planner, PlannerKind, Route};
use spade_sim::City;

use crate::support::{city, irregular_city, same_cost};

/// One random change to a scene.
#[derive(Clone, Debug)]
enum Change {
    /// Block or clear a traversable edge (a status write).
    Status { pick: usize, blocked: bool },
    /// Scale a traversable pose edge's cost.
    Cost { pick: usize, factor_tenths: u8 },
    /// Remove a traversable pose edge.
    RemoveEdge { pick: usize },
    /// Join two poses (of one level, of two levels, or of two targets).
    Join { a: usize, b: usize },
    /// A new pose in a level, joined to one of its poses or not.
    AddPose { level: usize, joined: bool },
    /// Remove a pose, its features and its edges.
    RemovePose { pick: usize },
    /// A new target with one level and one pose, joined to a pose elsewhere.
    AddTarget { to: usize },
}

fn change() -> impl Strategy<Value = Change> {
    prop_oneof![
        3 => (any::<usize>(), any::<bool>()).prop_map(|(pick, blocked)| Change::Status { pick, blocked }),
        1 => (any::<usize>(), 3u8..30).prop_map(|(pick, factor_tenths)| Change::Cost { pick, factor_tenths }),
        1 => any::<usize>().prop_map(|pick| Change::RemoveEdge { pick }),
        2 => (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Change::Join { a, b }),
        1 => (any::<usize>(), any::<bool>()).prop_map(|(level, joined)| Change::AddPose { level, joined }),
        1 => any::<usize>().prop_map(|pick| Change::RemovePose { pick }),
        1 => any::<usize>().prop_map(|to| Change::AddTarget { to }),
    ]
}

/// The scene's nodes of a layer and its traversable edges between poses, as they are now.
struct Now {
    poses: Vec<Node>,
    levels: Vec<Node>,
    pose_edges: Vec<Edge>,
    next_node: u64,
    next_edge: u64,
}

fn now(scene: &MemoryScene) -> Now {
    use spade_model::read::SceneRead;
    let mut poses = Vec::new();
    let mut levels = Vec::new();
    let mut next_node = 1;
    let mut layer_of = std::collections::HashMap::new();
    let _ = scene.for_each_node(&mut |node| {
        next_node = next_node.max(node.id.0 + 1);
        layer_of.insert(node.id, node.layer());
        match node.layer() {
            Layer::Pose => poses.push(node.clone()),
            Layer::Level => levels.push(node.clone()),
            Layer::Target | Layer::Feature => {}
        }
    });
    let mut pose_edges = Vec::new();
    let mut next_edge = 1;
    for edge in scene.edges() {
        next_edge = next_edge.max(edge.id.0 + 1);
        let poses_both = layer_of.get(&edge.src) == Some(&Layer::Pose)
            && layer_of.get(&edge.dst) == Some(&Layer::Pose);
        if poses_both && matches!(edge.relation, Relation::Traversable { .. }) {
            pose_edges.push(edge.clone());
        }
    }
    Now {
        poses,
        levels,
        pose_edges,
        next_node,
        next_edge,
    }
}

fn length(a: &Node, b: &Node) -> f64 {
    let [dx, dy, dz] = [
        a.position[0] - b.position[0],
        a.position[1] - b.position[1],
        a.position[2] - b.position[2],
    ];
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// Applies `change` to `scene` (a status write or a batch); a change that does not fit the
/// scene as it is (nothing to pick) does nothing.
fn apply(scene: &mut MemoryScene, change: &Change) {
    let at = now(scene);
    let batch: Vec<MemoryChange> = match *change {
        Change::Status { pick, blocked } => {
            let traversable: Vec<EdgeId> = scene
                .edges()
                .filter(|edge| matches!(edge.relation, Relation::Traversable { .. }))
                .map(|edge| edge.id)
                .collect();
            if let Some(edge) = traversable.get(pick % traversable.len().max(1)) {
                let status = if blocked {
                    TraversalStatus::Blocked
                } else {
                    TraversalStatus::Traversable
                };
                scene.set_status(*edge, status).expect("traversable");
            }
            return;
        }
        Change::Cost {
            pick,
            factor_tenths,
        } => {
            let Some(edge) = at.pose_edges.get(pick % at.pose_edges.len().max(1)) else {
                return;
            };
            let mut edge = edge.clone();
            if let Relation::Traversable { cost, .. } = &mut edge.relation {
                *cost *= f64::from(factor_tenths) / 10.0;
            }
            vec![MemoryChange::PutEdge(edge)]
        }
        Change::RemoveEdge { pick } => {
            let Some(edge) = at.pose_edges.get(pick % at.pose_edges.len().max(1)) else {
                return;
            };
            vec![MemoryChange::RemoveEdge(edge.id)]
        }
        Change::Join { a, b } => {
            let count = at.poses.len().max(1);
            let (Some(a), Some(b)) = (at.poses.get(a % count), at.poses.get(b % count)) else {
                return;
            };
            if a.id == b.id {
                return;
            }
            let edge = Edge::new(
                EdgeId(at.next_edge),
                a.id,
                b.id,
                Relation::traversable(length(a, b)),
            );
            vec![MemoryChange::PutEdge(edge)]
        }
        Change::AddPose { level, joined } => {
            let Some(level) = at.levels.get(level % at.levels.len().max(1)) else {
                return;
            };
            let id = NodeId(at.next_node);
            let position = [
                level.position[0] + 3.0,
                level.position[1] - 2.0,
                level.position[2] + 1.5,
            ];
            let pose = Node::pose(id, level.id, &format!("added-{}", id.0), position, 0.0);
            let mut batch = vec![MemoryChange::PutNode(pose.clone())];
            let sibling = at.poses.iter().find(|other| other.parent == Some(level.id));
            if joined && let Some(sibling) = sibling {
                let edge = Edge::new(
                    EdgeId(at.next_edge),
                    id,
                    sibling.id,
                    Relation::traversable(length(&pose, sibling)),
                );
                batch.push(MemoryChange::PutEdge(edge));
            }
            batch
        }
        Change::RemovePose { pick } => {
            let Some(pose) = at.poses.get(pick % at.poses.len().max(1)) else {
                return;
            };
            use spade_model::read::SceneRead;
            let features = scene
                .children(spade_model::Scope::Within(pose.id))
                .unwrap_or_default();
            features
                .into_iter()
                .map(MemoryChange::RemoveNode)
                .chain([MemoryChange::RemoveNode(pose.id)])
                .collect()
        }
        Change::AddTarget { to } => {
            let Some(other) = at.poses.get(to % at.poses.len().max(1)) else {
                return;
            };
            let (target, level, pose) = (
                NodeId(at.next_node),
                NodeId(at.next_node + 1),
                NodeId(at.next_node + 2),
            );
            let centre = [other.position[0] + 12.0, other.position[1] + 5.0, 0.0];
            let name = format!("added-{}", target.0);
            let pose_node = Node::pose(pose, level, "pose-0", [centre[0], centre[1], 1.5], 0.0);
            let edge = Edge::new(
                EdgeId(at.next_edge),
                pose,
                other.id,
                Relation::traversable(length(&pose_node, other)),
            );
            vec![
                MemoryChange::PutNode(Node::target(target, &name, "added", centre)),
                MemoryChange::PutNode(Node::level(level, target, "level-0", 0, centre)),
                MemoryChange::PutNode(pose_node),
                MemoryChange::PutEdge(edge),
            ]
        }
    };
    scene.apply(batch).expect("a valid batch");
}

/// A plan of `goal` from near `pose` by `kind`, or the error's text.
fn plan_text(
    planner: &mut Planner,
    scene: &MemoryScene,
    pose: &Node,
    goal: &str,
) -> Result<f64, String> {
    let [x, y, z] = pose.position;
    planner
        .plan(scene, [x, y, z, 0.0], goal, &PlanOptions::default())
        .map(|route: Route| route.cost_m)
        .map_err(|error| error.to_string())
}

fn check_sequence(
    city: &City,
    mut scene: MemoryScene,
    changes: &[Change],
    probes: &[(usize, usize)],
) -> Result<(), TestCaseError> {
    let mut spade = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    for (step, change) in changes.iter().enumerate() {
        apply(&mut scene, change);
        // A new index for the nodes as they are now; the overlay carried over and updated.
        let overlay = spade.overlay().cloned();
        spade = Planner::with_parts(
            &scene,
            std::sync::Arc::new(spade_planner::PoseIndex::build(&scene).expect("index")),
            overlay,
            PlannerKind::Spade,
        )
        .expect("planner");
        let at = now(&scene);
        let targets: Vec<&Node> = city
            .nodes
            .iter()
            .filter(|n| n.layer() == Layer::Target)
            .collect();
        let (start_pick, goal_pick) = probes[step % probes.len()];
        let (Some(start), Some(goal)) = (
            at.poses.get(start_pick % at.poses.len().max(1)),
            targets.get(goal_pick % targets.len().max(1)),
        ) else {
            continue;
        };
        let goal = format!("GoTo #{}", goal.id);
        let mut flat = Planner::new(&scene, PlannerKind::FlatSubsampled).expect("planner");
        let exact = plan_text(&mut spade, &scene, start, &goal);
        let optimum = plan_text(&mut flat, &scene, start, &goal);
        match (&exact, &optimum) {
            (Ok(a), Ok(b)) => prop_assert!(same_cost(*a, *b), "after {change:?}: {a} vs {b}"),
            (Err(_), Err(_)) => {}
            (a, b) => prop_assert!(false, "after {change:?}: spade {a:?}, flat {b:?}"),
        }
        let updated = spade.overlay().expect("spade keeps its overlay");
        let (rebuilt, _) = Overlay::build(&scene).expect("rebuilt");
        prop_assert!(
            updated.to_parts() == rebuilt.to_parts(),
            "after {:?} (step {step}) the overlay differs from a rebuild",
            change
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(Config { cases: 64, ..Config::default() })]

    #[test]
    fn incremental_customisation_equals_a_rebuild(
        targets in 2usize..12,
        seed in any::<u64>(),
        irregular in any::<bool>(),
        changes in prop::collection::vec(change(), 1..10),
        probes in prop::collection::vec((any::<usize>(), any::<usize>()), 1..4),
    ) {
        let (generated, scene) = if irregular {
            irregular_city(targets * 2, seed, 0)
        } else {
            city(targets, seed, 0)
        };
        check_sequence(&generated, scene, &changes, &probes)?;
    }
}

#[test]
fn a_scene_that_cannot_say_what_changed_gets_its_overlay_rebuilt() {
    let (_, mut scene) = city(9, 4, 0);
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    let edge = scene
        .edges()
        .find(|edge| matches!(edge.relation, Relation::Traversable { .. }))
        .map(|edge| edge.id)
        .expect("a traversable edge");
    scene
        .set_status(edge, TraversalStatus::Blocked)
        .expect("traversable");
    scene.forget_history();
    let start = [0.0, 0.0, 1.5, 0.0];
    let route = planner.plan(&scene, start, "GoTo #1", &PlanOptions::default());
    assert!(route.is_ok() || route.is_err());
    assert_eq!(
        planner.last_customised().cells,
        9,
        "every cell customised again"
    );
    let (rebuilt, _) = Overlay::build(&scene).expect("rebuilt");
    assert_eq!(
        planner.overlay().expect("overlay").to_parts(),
        rebuilt.to_parts()
    );
}

#[test]
fn a_status_write_customises_only_its_cell() {
    let (generated, mut scene) = city(25, 8, 1);
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    // A pose edge inside one level of one target.
    let pose_edge = generated
        .edges
        .iter()
        .find(|edge| {
            matches!(edge.relation, Relation::Traversable { .. })
                && generated.nodes[(edge.src.0 - 1) as usize].layer() == Layer::Pose
                && generated.nodes[(edge.src.0 - 1) as usize].parent
                    == generated.nodes[(edge.dst.0 - 1) as usize].parent
        })
        .expect("a pose edge")
        .id;
    scene
        .set_status(pose_edge, TraversalStatus::Blocked)
        .expect("traversable");
    planner
        .plan(
            &scene,
            [0.0, 0.0, 1.5, 0.0],
            "GoTo #1",
            &PlanOptions::default(),
        )
        .ok();
    let customised = planner.last_customised();
    assert_eq!(customised.cells, 1, "{customised:?}");
    assert!(!customised.landmarks, "a Blocked edge keeps the landmarks");
    assert!(!customised.renumbered, "{customised:?}");
}
