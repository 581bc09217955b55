//! The paper's local-layer walk on a hand-built scene.
//!
//! ```text
//!                 tree-1 (0,40)
//!                   |
//!  building-1 (0,0) ---- car-1 (40,0) ---- building-2 (80,0)
//!        \                 /
//!         kiosk-1 (20,-40)
//! ```
//!
//! building-1 has three levels, stairs at pose-0 (west); its Level-0 has two crossings to
//! car-1: from pose-2 (east, nearest car-1) and from pose-1 (north, cheaper). building-2 has
//! three levels with the stairs at pose-0 (east) and is entered from the west at pose-2; a
//! feature `open-window-0` of class `open-window` is seen from pose-1 of its level-2.

use std::collections::BTreeSet;

use spade_model::read::SceneRead;
use spade_model::{AttrValue, EdgeId, NodeId, Scope, TaskMode, TraversalStatus};
use spade_planner::{
    MemoryScene, PlanError, PlanOptions, Planner, PlannerKind, Route, Step,
    TRANSITION_POSE_ATTRIBUTE,
};

use crate::support::{SceneBuilder, check_route, ring, same_cost};

const STAIRS_M: f64 = 0.5;

pub struct Paper {
    pub builder: SceneBuilder,
    pub b1: NodeId,
    pub b1_levels: [NodeId; 3],
    /// building-1's poses per level.
    pub b1_poses: [[NodeId; 4]; 3],
    pub car: NodeId,
    pub car_level: NodeId,
    pub car_poses: [NodeId; 4],
    pub b2: NodeId,
    pub b2_levels: [NodeId; 3],
    pub b2_poses: [[NodeId; 4]; 3],
    pub tree: NodeId,
    pub kiosk: NodeId,
    pub window: NodeId,
    /// building-1 Level-0 pose-2 -> car-1 pose-0 (the exit nearest car-1).
    pub b1_car_east: EdgeId,
    /// building-1 Level-0 pose-1 -> car-1 pose-1 (cheaper, farther from car-1).
    pub b1_car_north: EdgeId,
    pub b1_car: EdgeId,
    pub b1_ring_2_1: EdgeId,
}

/// Three levels stacked `3 m` apart with poses at `offsets`, stairs between each pose-0.
fn tower(
    builder: &mut SceneBuilder,
    target: NodeId,
    centre: [f64; 3],
    offsets: [[f64; 2]; 4],
) -> ([NodeId; 3], [[NodeId; 4]; 3]) {
    let levels = [0, 1, 2].map(|i| builder.level(target, &format!("level-{i}"), i));
    let poses = [0, 1, 2].map(|i| ring(builder, levels[i], centre, 3.0 * i as f64 + 1.5, offsets));
    for i in 0..2 {
        builder.walk(poses[i][0], poses[i + 1][0], STAIRS_M);
        builder.cost(levels[i], levels[i + 1], 3.0 + STAIRS_M);
    }
    (levels, poses)
}

pub fn paper() -> Paper {
    let mut b = SceneBuilder::default();
    let b1 = b.target("building-1", "building", [0.0, 0.0, 0.0]);
    // pose-3 a little farther out, so that no ring walk is a tie
    let west_stairs = [[-10.0, 0.0], [0.0, 10.0], [10.0, 0.0], [0.0, -11.0]];
    let (b1_levels, b1_poses) = tower(&mut b, b1, [0.0, 0.0, 0.0], west_stairs);

    let car = b.target("car-1", "car", [40.0, 0.0, 0.0]);
    let car_level = b.level(car, "level-0", 0);
    let car_poses = ring(
        &mut b,
        car_level,
        [40.0, 0.0, 0.0],
        1.5,
        [[-5.0, 0.0], [0.0, 5.0], [5.0, 0.0], [0.0, -6.0]],
    );

    let b2 = b.target("building-2", "building", [80.0, 0.0, 0.0]);
    let east_stairs = [[10.0, 0.0], [0.0, 10.0], [-10.0, 0.0], [0.0, -11.0]];
    let (b2_levels, b2_poses) = tower(&mut b, b2, [80.0, 0.0, 0.0], east_stairs);
    let window = b.feature(
        b2_poses[2][1],
        "open-window-0",
        "open-window",
        [80.0, 5.0, 8.0],
    );
    // Two features of one name at two poses of building-2's level-0.
    b.feature(b2_poses[0][1], "window-0", "window", [80.0, 6.0, 2.0]);
    b.feature(b2_poses[0][3], "window-0", "window", [80.0, -6.0, 2.0]);

    let tree = b.target("tree-1", "tree", [0.0, 40.0, 0.0]);
    let tree_level = b.level(tree, "level-0", 0);
    let tree_poses = ring(
        &mut b,
        tree_level,
        [0.0, 40.0, 0.0],
        1.5,
        [[0.0, -5.0], [5.0, 0.0], [0.0, 5.0], [-5.0, 0.0]],
    );
    let kiosk = b.target("kiosk-1", "kiosk", [20.0, -40.0, 0.0]);
    let kiosk_level = b.level(kiosk, "level-0", 0);
    let kiosk_poses = ring(
        &mut b,
        kiosk_level,
        [20.0, -40.0, 0.0],
        1.5,
        [[-5.0, 0.0], [0.0, 5.0], [5.0, 0.0], [0.0, -5.0]],
    );

    let b1_ground = b1_poses[0];
    let b1_car_east = b.walk(b1_ground[2], car_poses[0], 0.0);
    let b1_car_north = b.cost(b1_ground[1], car_poses[1], 30.0);
    let b1_car = b.cost(b1, car, 40.0);
    b.walk(car_poses[2], b2_poses[0][2], 0.0);
    b.cost(car, b2, 40.0);
    b.walk(b1_ground[1], tree_poses[0], 0.0);
    b.cost(b1, tree, 40.0);
    b.walk(b1_ground[3], kiosk_poses[1], 0.0);
    b.cost(b1, kiosk, 45.0);
    b.walk(kiosk_poses[2], car_poses[3], 0.0);
    b.cost(kiosk, car, 45.0);

    let b1_ring_2_1 = b
        .edges
        .iter()
        .find(|edge| {
            (edge.src, edge.dst) == (b1_poses[2][1], b1_poses[2][2])
                || (edge.src, edge.dst) == (b1_poses[2][2], b1_poses[2][1])
        })
        .map(|edge| edge.id)
        .expect("ring edge");
    Paper {
        builder: b,
        b1,
        b1_levels,
        b1_poses,
        car,
        car_level,
        car_poses,
        b2,
        b2_levels,
        b2_poses,
        tree,
        kiosk,
        window,
        b1_car_east,
        b1_car_north,
        b1_car,
        b1_ring_2_1,
    }
}

/// The robot at building-1, level-2, pose-2 (east), a little off the pose.
pub const START: [f64; 4] = [10.2, 0.3, 7.5, 0.0];

pub fn plan(scene: &MemoryScene, kind: PlannerKind, goal: &str) -> Result<Route, PlanError> {
    let mut planner = Planner::new(scene, kind)?;
    planner.plan(scene, START, goal, &PlanOptions::default())
}

#[test]
fn the_paper_walk_leaves_through_the_transition_pose_and_enters_the_next_target() {
    let p = paper();
    let scene = p.builder.build();
    let route = plan(
        &scene,
        PlannerKind::Paper,
        "Inspect open-window in level-2 of building-2",
    )
    .expect("plans");
    check_route(&route, &scene, &[p.b2_poses[2][1]]).expect("valid route");
    let [b1l0, b1l1, b1l2] = p.b1_poses;
    let [b2l0, b2l1, b2l2] = p.b2_poses;
    let c = p.car_poses;
    assert_eq!(route.start.pose, b1l2[2]);
    assert_eq!(route.targets, [p.b1, p.car, p.b2]);
    assert_eq!(route.terminal.pose, Some(b2l2[1]));
    assert_eq!(route.terminal.feature, Some(p.window));
    assert_eq!(
        route.pose_ids(),
        [
            // level-2 of building-1, round to its transition pose (pose-0), down the stairs
            b1l2[2], b1l2[1], b1l2[0], b1l1[0], b1l0[0],
            // Level-0 to the pose nearest car-1 (pose-2), passing pose-1's cheaper crossing
            b1l0[1], b1l0[2],
            // into car-1 where the crossing lands, across to the pose facing building-2
            c[0], c[1], c[2],
            // into building-2's Level-0 at pose-2, round to the stairs, up to level-2
            b2l0[2], b2l0[1], b2l0[0], b2l1[0], b2l2[0],
            // and to the pose that observes the window
            b2l2[1],
        ]
    );
    let levels: Vec<Vec<NodeId>> = route.segments.iter().map(|s| s.levels.clone()).collect();
    assert_eq!(
        levels,
        [
            vec![p.b1_levels[2], p.b1_levels[1], p.b1_levels[0], p.car_level],
            vec![p.car_level, p.b2_levels[0]],
            vec![p.b2_levels[0], p.b2_levels[1], p.b2_levels[2]],
        ]
    );

    // Exactly the local graphs on the way were loaded: nothing of tree-1 or kiosk-1.
    let [l0, l1, l2] = p.b1_levels;
    let [m0, m1, m2] = p.b2_levels;
    let expected = BTreeSet::from([
        Scope::Global,
        Scope::Within(p.b1),
        Scope::Within(l2),
        Scope::between(l2, l1),
        Scope::Within(l1),
        Scope::between(l1, l0),
        Scope::Within(l0),
        Scope::between(p.b1, p.car),
        Scope::Within(p.car_level),
        Scope::between(p.car, p.b2),
        Scope::Within(p.b2),
        Scope::Within(m0),
        Scope::between(m0, m1),
        Scope::Within(m1),
        Scope::between(m1, m2),
        Scope::Within(m2),
    ]);
    let loaded: BTreeSet<Scope> = route
        .steps
        .iter()
        .flat_map(|step| step.scopes_loaded.iter().copied())
        .collect();
    assert_eq!(loaded, expected);
    let scene_loads: BTreeSet<Scope> = scene
        .loads_unsorted()
        .into_iter()
        .map(|(scope, _)| scope)
        .collect();
    assert_eq!(scene_loads, expected);
    let touched = route.touched();
    assert_eq!(touched.graphs_loaded, expected.len() as u64);
    let exposed: u64 = expected
        .iter()
        .map(|scope| {
            let graph = scene
                .local_graph(*scope, TaskMode::PathFinding)
                .expect("infallible");
            (graph.arc_count() / 2) as u64
        })
        .sum();
    assert_eq!(touched.edges_exposed, exposed);
    assert!(touched.nodes_settled > 0 && touched.edges_relaxed >= touched.nodes_settled);
    let kinds: Vec<Step> = route.steps.iter().map(|step| step.step).collect();
    assert_eq!(kinds[..3], [Step::Localize, Step::Resolve, Step::Global]);
    assert_eq!(kinds.len(), 3 + 2 + 1);

    // The flat baselines find the cheaper way (pose-1's crossing), never a dearer one.
    let flat = plan(
        &scene,
        PlannerKind::Flat,
        "Inspect open-window in level-2 of building-2",
    )
    .expect("plans");
    check_route(&flat, &scene, &[p.b2_poses[2][1]]).expect("valid flat route");
    assert!(flat.cost_m < route.cost_m);
    assert!(flat.pose_ids().contains(&c[1]));
    assert_eq!(flat.targets, [p.b1, p.car, p.b2]);
}

#[test]
fn go_to_a_target_ends_where_the_route_enters_it() {
    let p = paper();
    let scene = p.builder.build();
    let route = plan(&scene, PlannerKind::Paper, "GoTo car-1").expect("plans");
    check_route(&route, &scene, &p.car_poses).expect("valid");
    assert_eq!(route.targets, [p.b1, p.car]);
    assert_eq!(route.terminal.pose, Some(p.car_poses[0]));
    assert_eq!(route.terminal.level, p.car_level);
    assert_eq!(route.segments.len(), 2);
    assert_eq!(route.segments[1].poses.len(), 1);
}

#[test]
fn go_to_a_level_ends_at_its_transition_pose() {
    let p = paper();
    let scene = p.builder.build();
    let route = plan(&scene, PlannerKind::Paper, "GoTo level-1 of building-2").expect("plans");
    check_route(&route, &scene, &[p.b2_poses[1][0]]).expect("valid");
    assert_eq!(route.terminal.pose, Some(p.b2_poses[1][0]));

    // A designated transition pose wins over pose-0.
    let mut p = paper();
    let designated = p.b2_poses[1][3];
    p.builder.node_mut(p.b2_levels[1]).attributes.insert(
        TRANSITION_POSE_ATTRIBUTE.to_owned(),
        AttrValue::Int(designated.0 as i64),
    );
    let scene = p.builder.build();
    let route = plan(&scene, PlannerKind::Paper, "GoTo level-1 of building-2").expect("plans");
    check_route(&route, &scene, &[designated]).expect("valid");
    assert_eq!(route.terminal.pose, Some(designated));
}

#[test]
fn a_goal_in_the_current_target_never_loads_the_target_graph() {
    let p = paper();
    let scene = p.builder.build();
    let route = plan(&scene, PlannerKind::Paper, "GoTo level-0 of building-1").expect("plans");
    check_route(&route, &scene, &[p.b1_poses[0][0]]).expect("valid");
    assert_eq!(route.targets, [p.b1]);
    assert_eq!(route.terminal.pose, Some(p.b1_poses[0][0]));
    let loaded: BTreeSet<Scope> = route
        .steps
        .iter()
        .flat_map(|step| step.scopes_loaded.iter().copied())
        .collect();
    assert!(!loaded.contains(&Scope::Global));
    assert_eq!(route.segments.len(), 1);
}

#[test]
fn inspect_a_pose_by_id_and_the_nearest_class_instance() {
    let p = paper();
    let scene = p.builder.build();
    let by_id = plan(
        &scene,
        PlannerKind::Paper,
        &format!("Inspect #{}", p.window),
    )
    .expect("plans");
    check_route(&by_id, &scene, &[p.b2_poses[2][1]]).expect("valid");
    assert_eq!(by_id.terminal.pose, Some(p.b2_poses[2][1]));
    let by_class = plan(&scene, PlannerKind::Paper, "Inspect open-window").expect("plans");
    assert_eq!(by_class.pose_ids(), by_id.pose_ids());
    let pose = plan(
        &scene,
        PlannerKind::Paper,
        &format!("GoTo #{}", p.car_poses[3]),
    )
    .expect("plans");
    check_route(&pose, &scene, &[p.car_poses[3]]).expect("valid");
    assert_eq!(pose.terminal.pose, Some(p.car_poses[3]));
    let target = plan(&scene, PlannerKind::Paper, &format!("GoTo #{}", p.tree)).expect("plans");
    assert_eq!(target.targets, [p.b1, p.tree]);
}

#[test]
fn alternatives_are_the_next_best_global_routes() {
    let p = paper();
    let scene = p.builder.build();
    let mut planner = Planner::new(&scene, PlannerKind::Paper).expect("planner");
    let options = PlanOptions {
        alternatives: 3,
        ..PlanOptions::default()
    };
    let route = planner
        .plan(&scene, START, "GoTo building-2", &options)
        .expect("plans");
    assert_eq!(route.targets, [p.b1, p.car, p.b2]);
    assert!(same_cost(route.global_cost_m, 80.0));
    let alternatives: Vec<(Vec<NodeId>, f64)> = route
        .alternatives
        .iter()
        .map(|alt| (alt.targets.clone(), alt.cost_m))
        .collect();
    assert_eq!(alternatives, [(vec![p.b1, p.kiosk, p.car, p.b2], 130.0)]);
}

#[test]
fn a_blocked_ring_edge_is_walked_around() {
    let p = paper();
    let mut scene = p.builder.build();
    let free = plan(&scene, PlannerKind::Paper, "GoTo car-1").expect("plans");
    assert!(
        free.poses()
            .iter()
            .any(|pose| pose.via_edge == Some(p.b1_ring_2_1))
    );
    scene
        .set_status(p.b1_ring_2_1, TraversalStatus::Blocked)
        .expect("traversable edge");
    let route = plan(&scene, PlannerKind::Paper, "GoTo car-1").expect("plans");
    check_route(&route, &scene, &p.car_poses).expect("valid");
    assert!(
        route
            .poses()
            .iter()
            .all(|pose| pose.via_edge != Some(p.b1_ring_2_1))
    );
    assert!(route.pose_ids().contains(&p.b1_poses[2][3]));
    assert!(route.cost_m > free.cost_m);
}

#[test]
fn a_blocked_exit_crossing_leaves_through_the_next_nearest_exit() {
    let p = paper();
    let mut scene = p.builder.build();
    scene
        .set_status(p.b1_car_east, TraversalStatus::Blocked)
        .expect("traversable edge");
    let route = plan(&scene, PlannerKind::Paper, "GoTo car-1").expect("plans");
    check_route(&route, &scene, &p.car_poses).expect("valid");
    assert_eq!(route.terminal.pose, Some(p.car_poses[1]));
    assert_eq!(route.targets, [p.b1, p.car]);
}

#[test]
fn no_local_way_into_the_next_target_replans_globally() {
    let p = paper();
    let mut scene = p.builder.build();
    for edge in [p.b1_car_east, p.b1_car_north] {
        scene
            .set_status(edge, TraversalStatus::Blocked)
            .expect("traversable edge");
    }
    let route = plan(&scene, PlannerKind::Paper, "GoTo building-2").expect("plans");
    check_route(&route, &scene, &p.b2_poses[0]).expect("valid");
    assert_eq!(route.targets, [p.b1, p.kiosk, p.car, p.b2]);

    // A Blocked Target-Target edge is never planned over in the first place.
    let mut scene = p.builder.build();
    scene
        .set_status(p.b1_car, TraversalStatus::Blocked)
        .expect("traversable edge");
    let route = plan(&scene, PlannerKind::Paper, "GoTo building-2").expect("plans");
    check_route(&route, &scene, &p.b2_poses[0]).expect("valid");
    assert_eq!(route.targets, [p.b1, p.kiosk, p.car, p.b2]);
    let global = route.steps.iter().find(|step| step.step == Step::Global);
    assert!(global.is_some_and(|step| step.scopes_loaded == [Scope::Global]));
}

#[test]
fn a_robot_walled_in_gets_a_typed_no_path() {
    let p = paper();
    let mut scene = p.builder.build();
    // Block every edge at the start pose.
    let start = p.b1_poses[2][2];
    let around: Vec<EdgeId> = p
        .builder
        .edges
        .iter()
        .filter(|edge| edge.other_end(start).is_some())
        .map(|edge| edge.id)
        .collect();
    for edge in around {
        scene
            .set_status(edge, TraversalStatus::Blocked)
            .expect("traversable edge");
    }
    for kind in PlannerKind::ALL {
        let error = plan(&scene, kind, "GoTo car-1").expect_err("walled in");
        assert!(matches!(error, PlanError::NoPath { .. }), "{kind}: {error}");
    }
    // A blocked staircase leaves no way down either.
    let mut scene = p.builder.build();
    let stairs = p
        .builder
        .edges
        .iter()
        .find(|edge| edge.other_end(p.b1_poses[1][0]) == Some(p.b1_poses[0][0]))
        .map(|edge| edge.id)
        .expect("stairs");
    scene
        .set_status(stairs, TraversalStatus::Blocked)
        .expect("traversable edge");
    let error = plan(&scene, PlannerKind::Paper, "GoTo car-1").expect_err("no way down");
    assert!(matches!(error, PlanError::NoPath { .. }), "{error}");
}
