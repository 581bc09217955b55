//! Why there is no route, as each planner kind says it: one typed reason per case, the same
//! from every kind (but that the paper walk may give up where a route exists), naming the
//! nodes it is about; and what the exact planner does that the paper walk cannot.

use spade_model::{NodeId, TraversalStatus};
use spade_planner::{
    Destination, NoPathReason, NotPlannableReason, PlanError, PlanOptions, Planner, PlannerKind,
    parse_goal, resolve,
};

use crate::support::{SceneBuilder, check_route, oracle_cost, ring, same_cost};

/// `GoTo`/`Inspect` from the pose `from` (at its position) by `kind`.
fn plan_from_pose(
    builder: &SceneBuilder,
    kind: PlannerKind,
    from: NodeId,
    goal: &str,
) -> Result<spade_planner::Route, PlanError> {
    let scene = builder.build();
    let at = builder
        .nodes
        .iter()
        .find(|node| node.id == from)
        .expect("the pose")
        .position;
    let mut planner = Planner::new(&scene, kind)?;
    planner.plan(
        &scene,
        [at[0], at[1], at[2], 0.0],
        goal,
        &PlanOptions::default(),
    )
}

/// Two kiosks in a row, `a` and `b`, each a ring of four poses; `b` has an upper level with no
/// pose, and `c` a Level-0 with no pose (its only poses are upstairs).
struct Row {
    builder: SceneBuilder,
    a_poses: [NodeId; 4],
    b: NodeId,
    b_empty: NodeId,
    c: NodeId,
    c_ground: NodeId,
}

fn row(joined: bool) -> Row {
    let mut b = SceneBuilder::default();
    let a = b.target("a", "kiosk", [0.0, 0.0, 0.0]);
    let a_level = b.level(a, "level-0", 0);
    let a_poses = ring(&mut b, a_level, [0.0, 0.0, 0.0], 1.5, OFFSETS);
    let kiosk_b = b.target("b", "kiosk", [30.0, 0.0, 0.0]);
    let b_level = b.level(kiosk_b, "level-0", 0);
    let b_poses = ring(&mut b, b_level, [30.0, 0.0, 0.0], 1.5, OFFSETS);
    let b_empty = b.level(kiosk_b, "level-1", 1);
    let c = b.target("c", "kiosk", [60.0, 0.0, 0.0]);
    let c_ground = b.level(c, "level-0", 0);
    let c_upper = b.level(c, "level-1", 1);
    ring(&mut b, c_upper, [60.0, 0.0, 0.0], 4.5, OFFSETS);
    if joined {
        b.walk(a_poses[2], b_poses[0], 0.0);
        b.walk(a, kiosk_b, 0.0);
    }
    Row {
        builder: b,
        a_poses,
        b: kiosk_b,
        b_empty,
        c,
        c_ground,
    }
}

const OFFSETS: [[f64; 2]; 4] = [[-5.0, 0.0], [0.0, 5.0], [5.0, 0.0], [0.0, -5.0]];

#[test]
fn a_level_without_poses_is_not_plannable_by_any_kind_naming_the_level() {
    let row = row(true);
    for kind in PlannerKind::ALL {
        let error = plan_from_pose(&row.builder, kind, row.a_poses[0], "GoTo level-1 of b")
            .expect_err("no pose to go to");
        assert!(
            matches!(
                &error,
                PlanError::NotPlannable { node_id, reason: NotPlannableReason::LevelWithoutPoses }
                    if *node_id == row.b_empty
            ),
            "{kind}: {error}"
        );
    }
}

#[test]
fn a_target_whose_level_0_has_no_pose_is_not_plannable_naming_the_target_and_its_level() {
    let row = row(true);
    for kind in PlannerKind::ALL {
        let error = plan_from_pose(&row.builder, kind, row.a_poses[0], "GoTo c")
            .expect_err("no pose to arrive at");
        assert!(
            matches!(
                &error,
                PlanError::NotPlannable {
                    node_id,
                    reason: NotPlannableReason::TransitionLevelWithoutPoses { level },
                } if *node_id == row.c && *level == row.c_ground
            ),
            "{kind}: {error}"
        );
        assert!(
            error.to_string().contains(&format!("#{}", row.c_ground)),
            "{error}"
        );
    }
}

#[test]
fn a_goal_in_another_piece_of_the_map_is_disconnected_for_every_kind_without_advice_to_wait() {
    let row = row(false);
    for kind in PlannerKind::ALL {
        let error = plan_from_pose(&row.builder, kind, row.a_poses[0], "GoTo b")
            .expect_err("no crossing between a and b");
        let PlanError::NoPath { from, to, reason } = &error else {
            panic!("{kind}: {error}");
        };
        assert_eq!(*from, row.a_poses[0], "{kind}");
        assert!(
            matches!(to, Destination::Level { target, .. } if *target == row.b),
            "{kind}: {to}"
        );
        assert_eq!(*reason, NoPathReason::Disconnected, "{kind}");
        let text = error.to_string();
        assert!(!text.contains("Blocked edges stand"), "{kind}: {text}");
        assert!(text.contains("different pieces"), "{kind}: {text}");
    }
}

/// `a`, `m`, `b` in a row, with `n` beside `m`: `m`'s Level-0 is in two pieces, the west one
/// joined to `a` and `n`, the east one to `n` and `b`. The target graph says `a - m - b` (and
/// `m - n`), but from `a` to `b` the robot must go through `n` to get from one piece of `m` to
/// the other.
struct Pieces {
    builder: SceneBuilder,
    a_pose: NodeId,
    b_pose: NodeId,
    n: NodeId,
}

fn pieces(target_edges: bool) -> Pieces {
    let mut b = SceneBuilder::default();
    let lone = |b: &mut SceneBuilder, name: &str, x: f64, y: f64| {
        let target = b.target(name, "building", [x, y, 0.0]);
        let level = b.level(target, "level-0", 0);
        (target, level)
    };
    let (a, a_level) = lone(&mut b, "a", 0.0, 0.0);
    let a_pose = b.pose(a_level, "pose-0", [5.0, 0.0, 1.5]);
    let (m, m_level) = lone(&mut b, "m", 20.0, 0.0);
    let m_west = b.pose(m_level, "pose-0", [15.0, 0.0, 1.5]);
    let m_west_2 = b.pose(m_level, "pose-1", [17.0, 3.0, 1.5]);
    let m_east = b.pose(m_level, "pose-2", [25.0, 0.0, 1.5]);
    let m_east_2 = b.pose(m_level, "pose-3", [23.0, 3.0, 1.5]);
    b.walk(m_west, m_west_2, 0.0);
    b.walk(m_east, m_east_2, 0.0);
    let (n, n_level) = lone(&mut b, "n", 20.0, 12.0);
    let n_west = b.pose(n_level, "pose-0", [17.0, 9.0, 1.5]);
    let n_east = b.pose(n_level, "pose-1", [23.0, 9.0, 1.5]);
    b.walk(n_west, n_east, 0.0);
    let (target_b, b_level) = lone(&mut b, "b", 40.0, 0.0);
    let b_pose = b.pose(b_level, "pose-0", [35.0, 0.0, 1.5]);
    b.walk(a_pose, m_west, 0.0);
    b.walk(m_west_2, n_west, 0.0);
    b.walk(n_east, m_east_2, 0.0);
    b.walk(m_east, b_pose, 0.0);
    if target_edges {
        b.walk(a, m, 0.0);
        b.walk(m, target_b, 0.0);
        b.walk(m, n, 0.0);
    }
    Pieces {
        builder: b,
        a_pose,
        b_pose,
        n,
    }
}

#[test]
fn a_level_0_in_pieces_is_crossed_through_the_neighbour_by_spade_where_the_paper_walk_gives_up() {
    let p = pieces(true);
    let scene = p.builder.build();
    let route = plan_from_pose(&p.builder, PlannerKind::Spade, p.a_pose, "GoTo b").expect("spade");
    check_route(&route, &scene, &[p.b_pose]).expect("a valid route");
    let optimum = oracle_cost(&scene, p.a_pose, &[p.b_pose]).expect("a route exists");
    assert!(
        same_cost(route.cost_m, optimum),
        "{} vs {optimum}",
        route.cost_m
    );
    assert!(route.targets.contains(&p.n), "{:?}", route.targets);

    let error = plan_from_pose(&p.builder, PlannerKind::Paper, p.a_pose, "GoTo b")
        .expect_err("the paper walk cannot leave m's west piece towards b");
    assert!(
        matches!(
            &error,
            PlanError::NoPath { from, reason: NoPathReason::WalkGaveUp { .. }, .. } if *from == p.a_pose
        ),
        "{error}"
    );
    assert!(
        error.to_string().contains("although a route exists"),
        "{error}"
    );
}

#[test]
fn crossings_without_target_target_edges_are_planned_on_by_spade() {
    let p = pieces(false);
    let scene = p.builder.build();
    let route = plan_from_pose(&p.builder, PlannerKind::Spade, p.a_pose, "GoTo b").expect("spade");
    let optimum = oracle_cost(&scene, p.a_pose, &[p.b_pose]).expect("a route exists");
    assert!(same_cost(route.cost_m, optimum));
    let error = plan_from_pose(&p.builder, PlannerKind::Paper, p.a_pose, "GoTo b")
        .expect_err("no target graph to walk");
    assert!(
        matches!(
            error,
            PlanError::NoPath {
                reason: NoPathReason::WalkGaveUp { .. },
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn a_segment_plan_into_a_target_without_a_crossing_from_here_has_no_segment() {
    let p = pieces(true);
    let scene = p.builder.build();
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    let route = planner
        .plan(
            &scene,
            [5.0, 0.0, 1.5, 0.0],
            "GoTo m",
            &PlanOptions::default(),
        )
        .expect("into m");
    // From a's pose there is no crossing into n.
    let error = planner
        .plan_segment(&scene, &route.start, p.n)
        .expect_err("no crossing from a into n");
    assert!(
        matches!(error, PlanError::NoPath { reason: NoPathReason::NoSegment { into }, .. } if into == p.n),
        "{error}"
    );
}

#[test]
fn the_next_plan_from_a_pose_of_the_last_route_is_its_rest_until_a_write() {
    let p = pieces(true);
    let mut scene = p.builder.build();
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    let options = PlanOptions::default();
    let index = planner.index().clone();
    let start = index.localize([5.0, 0.0, 1.5, 0.0], 1.0).expect("at a");
    let goal = parse_goal("GoTo b").expect("parses");
    let terminal = resolve(&scene, &index, &goal, start.position).expect("resolves");
    let route = planner
        .plan_from(&scene, &start, &terminal, &options)
        .expect("plans");
    let poses = route.poses();
    let midway = poses[poses.len() / 2];
    let at = index.localize(
        [
            midway.position[0],
            midway.position[1],
            midway.position[2],
            0.0,
        ],
        1.0,
    );
    let at = at.expect("on the route");
    let rest = planner
        .plan_from(&scene, &at, &terminal, &options)
        .expect("the rest");
    let searched = rest
        .steps
        .iter()
        .any(|step| matches!(step.step, spade_planner::Step::Overlay));
    assert!(
        !searched,
        "the rest is reused, not searched: {:?}",
        rest.steps
    );
    assert_eq!(
        rest.pose_ids(),
        poses[poses.len() / 2..]
            .iter()
            .map(|pose| pose.pose)
            .collect::<Vec<_>>()
    );
    let optimum = oracle_cost(&scene, midway.pose, &[p.b_pose]).expect("reachable");
    assert!(same_cost(rest.cost_m, optimum));

    // After a write the route is searched again, and avoids the edge blocked.
    let blocked = poses
        .last()
        .and_then(|pose| pose.via_edge)
        .expect("an edge into b");
    scene
        .set_status(blocked, TraversalStatus::Blocked)
        .expect("traversable");
    let error = planner
        .plan_from(&scene, &at, &terminal, &options)
        .expect_err("b's only crossing is Blocked");
    assert!(
        matches!(&error, PlanError::NoPath { reason: NoPathReason::Blocked { edges }, .. } if edges == &vec![blocked]),
        "{error}"
    );
}
