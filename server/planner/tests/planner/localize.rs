//! Localisation, and the in-memory scene's own checks.

use spade_model::read::SceneRead;
use spade_model::{Edge, EdgeId, Node, NodeId, Relation, Scope, TaskMode, TraversalStatus};
use spade_planner::{MemoryScene, MemorySceneError, PlanError, PoseIndex};

use crate::support::SceneBuilder;

#[test]
fn an_empty_map_cannot_localise() {
    let scene = MemoryScene::new(Vec::new(), Vec::new()).expect("empty scene");
    let index = PoseIndex::build(&scene).expect("index");
    let error = index
        .localize([0.0, 0.0, 0.0, 0.0], 10.0)
        .expect_err("empty");
    assert!(matches!(error, PlanError::EmptyMap));
    // targets and levels but no pose
    let mut b = SceneBuilder::default();
    let target = b.target("kiosk-1", "kiosk", [0.0, 0.0, 0.0]);
    b.level(target, "level-0", 0);
    let index = PoseIndex::build(&b.build()).expect("index");
    let error = index
        .localize([0.0, 0.0, 0.0, 0.0], 10.0)
        .expect_err("empty");
    assert!(matches!(error, PlanError::EmptyMap));
}

fn one_level(poses: &[([f64; 3], f64)]) -> MemoryScene {
    let mut nodes = vec![
        Node::target(NodeId(1), "kiosk-1", "kiosk", [0.0, 0.0, 0.0]),
        Node::level(NodeId(2), NodeId(1), "level-0", 0, [0.0, 0.0, 0.0]),
    ];
    for (i, (at, yaw)) in poses.iter().enumerate() {
        let id = NodeId(3 + i as u64);
        nodes.push(Node::pose(id, NodeId(2), &format!("pose-{i}"), *at, *yaw));
    }
    MemoryScene::new(nodes, Vec::new()).expect("scene")
}

#[test]
fn the_nearest_pose_its_level_and_target() {
    let scene = one_level(&[
        ([0.0, 0.0, 1.5], 0.0),
        ([10.0, 0.0, 1.5], 0.0),
        ([0.0, 10.0, 1.5], 0.0),
    ]);
    let index = PoseIndex::build(&scene).expect("index");
    let at = index
        .localize([9.0, 1.0, 1.5, 0.0], 5.0)
        .expect("near pose-1");
    assert_eq!(
        (at.pose, at.level, at.target),
        (NodeId(4), NodeId(2), NodeId(1))
    );
    assert!((at.distance_m - 2f64.sqrt()).abs() < 1e-12);
}

#[test]
fn a_robot_too_far_from_every_pose_is_refused() {
    let scene = one_level(&[([0.0, 0.0, 1.5], 0.0)]);
    let index = PoseIndex::build(&scene).expect("index");
    let error = index
        .localize([30.0, 40.0, 1.5, 0.0], 10.0)
        .expect_err("too far");
    let PlanError::TooFarFromMap {
        distance_m,
        max_distance_m,
        nearest_pose,
    } = error
    else {
        panic!("{error}");
    };
    assert!((distance_m - 50.0).abs() < 1e-9);
    assert_eq!((max_distance_m, nearest_pose), (10.0, NodeId(3)));
    assert!(index.localize([3.0, 4.0, 1.5, 0.0], 10.0).is_ok());
}

#[test]
fn a_non_finite_start_names_its_field() {
    let scene = one_level(&[([0.0, 0.0, 1.5], 0.0)]);
    let index = PoseIndex::build(&scene).expect("index");
    let error = index
        .localize([0.0, f64::NAN, 0.0, 0.0], 10.0)
        .expect_err("nan");
    assert!(matches!(error, PlanError::NonFiniteStart { field: "y" }));
    let error = index
        .localize([0.0, 0.0, 0.0, f64::INFINITY], 10.0)
        .expect_err("inf");
    assert!(matches!(error, PlanError::NonFiniteStart { field: "yaw" }));
}

#[test]
fn poses_at_one_place_are_told_apart_by_heading() {
    let half_turn = std::f64::consts::PI;
    let scene = one_level(&[([0.0, 0.0, 1.5], 0.0), ([0.0, 0.0, 1.5], half_turn)]);
    let index = PoseIndex::build(&scene).expect("index");
    let facing_back = index
        .localize([0.0, 0.0, 1.5, -3.0], 1.0)
        .expect("localised");
    assert_eq!(facing_back.pose, NodeId(4));
    let facing_on = index
        .localize([0.0, 0.0, 1.5, 0.2], 1.0)
        .expect("localised");
    assert_eq!(facing_on.pose, NodeId(3));
}

#[test]
fn many_poses_sharing_a_height_index_fine() {
    // The generated cities put every pose of a level at one z: the tree must cope.
    let poses: Vec<([f64; 3], f64)> = (0..500)
        .map(|i| ([f64::from(i % 25), f64::from(i / 25), 1.5], 0.0))
        .collect();
    let scene = one_level(&poses);
    let index = PoseIndex::build(&scene).expect("index");
    let at = index
        .localize([7.1, 3.2, 1.5, 0.0], 1.0)
        .expect("localised");
    assert_eq!(at.pose, NodeId(3 + 3 * 25 + 7));
}

#[test]
fn the_memory_scene_rejects_what_the_store_would() {
    let target = Node::target(NodeId(1), "kiosk-1", "kiosk", [0.0; 3]);
    let duplicate = MemoryScene::new(vec![target.clone(), target.clone()], Vec::new());
    assert_eq!(
        duplicate.err(),
        Some(MemorySceneError::DuplicateNode { node_id: NodeId(1) })
    );
    let orphan = Node::level(NodeId(2), NodeId(9), "level-0", 0, [0.0; 3]);
    let error = MemoryScene::new(vec![target.clone(), orphan], Vec::new()).err();
    assert_eq!(
        error,
        Some(MemorySceneError::BadParent { node_id: NodeId(2) })
    );
    let dangling = Edge::new(EdgeId(1), NodeId(1), NodeId(7), Relation::traversable(1.0));
    let error = MemoryScene::new(vec![target.clone()], vec![dangling]).err();
    assert_eq!(
        error,
        Some(MemorySceneError::MissingEndpoint {
            edge_id: EdgeId(1),
            node_id: NodeId(7)
        })
    );
    let looped = Edge::new(EdgeId(1), NodeId(1), NodeId(1), Relation::traversable(1.0));
    let error = MemoryScene::new(vec![target], vec![looped]).err();
    assert_eq!(
        error,
        Some(MemorySceneError::SelfLoop {
            edge_id: EdgeId(1),
            node_id: NodeId(1)
        })
    );
}

#[test]
fn the_memory_scene_rebuilds_a_local_graph_after_a_status_change() {
    let mut b = SceneBuilder::default();
    let target = b.target("kiosk-1", "kiosk", [0.0; 3]);
    let level = b.level(target, "level-0", 0);
    let a = b.pose(level, "pose-0", [0.0, 0.0, 1.5]);
    let c = b.pose(level, "pose-1", [1.0, 0.0, 1.5]);
    let edge = b.walk(a, c, 0.0);
    b.relation(
        a,
        c,
        Relation::Symbolic {
            kind: spade_model::SymbolicKind::Adjacent,
        },
    );
    let mut scene = b.build();
    assert_eq!(scene.scope_of(edge), Some(Scope::Within(level)));
    let before = scene
        .local_graph(Scope::Within(level), TaskMode::PathFinding)
        .expect("graph");
    assert_eq!(before.arc_count(), 2); // the symbolic edge is not projected
    assert!(before.is_passable(0));
    scene
        .set_status(edge, TraversalStatus::Blocked)
        .expect("traversable");
    let after = scene
        .local_graph(Scope::Within(level), TaskMode::PathFinding)
        .expect("graph");
    assert!(!after.is_passable(0));
    assert!(after.revision > before.revision);
    let symbolic = EdgeId(2);
    assert_eq!(
        scene.set_status(symbolic, TraversalStatus::Blocked),
        Err(MemorySceneError::NotTraversable { edge_id: symbolic })
    );
}

#[test]
fn the_memory_scene_logs_status_writes_with_their_reason_and_clears_them() {
    use spade_model::read::SceneWrite;

    let mut b = SceneBuilder::default();
    let target = b.target("kiosk-1", "kiosk", [0.0; 3]);
    let level = b.level(target, "level-0", 0);
    let a = b.pose(level, "pose-0", [0.0, 0.0, 1.5]);
    let c = b.pose(level, "pose-1", [1.0, 0.0, 1.5]);
    let edge = b.walk(a, c, 0.0);
    let mut scene = b.build();
    let built = scene.revision();

    let blocked = scene
        .set_edge_status(edge, TraversalStatus::Blocked, "a pallet across the aisle")
        .expect("traversable");
    assert_eq!(blocked, built + 1);
    assert_eq!(scene.status_of(edge), Some(TraversalStatus::Blocked));
    // The same status again changes nothing and logs nothing.
    let again = scene
        .set_edge_status(edge, TraversalStatus::Blocked, "still there")
        .expect("traversable");
    assert_eq!(again, blocked);
    let cleared = scene
        .set_edge_status(edge, TraversalStatus::Traversable, "pallet moved")
        .expect("traversable");
    assert_eq!(cleared, blocked + 1);
    let graph = scene
        .local_graph(Scope::Within(level), TaskMode::PathFinding)
        .expect("graph");
    assert!(graph.is_passable(0));

    let log: Vec<_> = scene
        .status_log()
        .iter()
        .map(|change| (change.revision, change.after, change.reason.as_str()))
        .collect();
    assert_eq!(
        log,
        [
            (
                blocked,
                TraversalStatus::Blocked,
                "a pallet across the aisle"
            ),
            (cleared, TraversalStatus::Traversable, "pallet moved"),
        ]
    );
    assert_eq!(
        scene.set_edge_status(EdgeId(999), TraversalStatus::Blocked, "wall"),
        Err(MemorySceneError::UnknownEdge {
            edge_id: EdgeId(999)
        })
    );
}
