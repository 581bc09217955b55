//! Property tests over generated cities, regular and irregular, with and without Blocked
//! edges: spade's routes are the flat optimum and it fails exactly when flat does, for the
//! same reason; the paper walk's routes are valid and never cheaper; the flat baselines agree
//! with each other and with petgraph.

use std::sync::Arc;

use proptest::prelude::*;
use proptest::test_runner::Config;
use spade_model::{Layer, Node, NodeId, Relation, TraversalStatus};
use spade_planner::{
    MemoryScene, NoPathReason, PlanError, PlanOptions, Planner, PlannerKind, PoseIndex, Route,
    parse_goal, resolve,
};
use spade_sim::City;

use crate::support::{
    allowed_scopes, check_route, city, goal_poses, irregular_city, oracle_cost, same_cost,
};

/// A goal for a city, picked by `kind` and `pick` among what the city has.
fn goal_for(city: &City, kind: u8, pick: usize) -> String {
    let nodes_of = |layer: Layer| -> Vec<&Node> {
        city.nodes
            .iter()
            .filter(|node| node.layer() == layer)
            .collect()
    };
    let name_of = |id: NodeId| city.nodes[(id.0 - 1) as usize].name.clone();
    let targets = nodes_of(Layer::Target);
    let levels = nodes_of(Layer::Level);
    let features = nodes_of(Layer::Feature);
    // A small irregular city may have no feature: then a target.
    let kind = if features.is_empty() {
        kind - kind % 6
    } else {
        kind
    };
    match kind % 6 {
        0 => format!("GoTo {}", targets[pick % targets.len()].name),
        1 => {
            let level = levels[pick % levels.len()];
            let target = level.parent.expect("level parent");
            format!("GoTo {} of {}", level.name, name_of(target))
        }
        2 => {
            let feature = features[pick % features.len()];
            let pose = &city.nodes[(feature.parent.expect("pose").0 - 1) as usize];
            let level = &city.nodes[(pose.parent.expect("level").0 - 1) as usize];
            let target = level.parent.expect("target");
            format!(
                "Inspect {} in {} of {}",
                feature.class,
                level.name,
                name_of(target)
            )
        }
        3 => format!("Inspect {}", features[pick % features.len()].class),
        4 => format!("Inspect #{}", features[pick % features.len()].id),
        _ => {
            let poses = nodes_of(Layer::Pose);
            format!("GoTo #{}", poses[pick % poses.len()].id)
        }
    }
}

/// A start near a pose of the city.
fn start_near(city: &City, pick: usize) -> [f64; 4] {
    let poses: Vec<&Node> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Pose)
        .collect();
    let [x, y, z] = poses[pick % poses.len()].position;
    [x + 0.3, y - 0.2, z, 0.5]
}

/// How far the nearest pose is from `start`, by brute force over the city.
fn nearest_pose_distance(city: &City, start: [f64; 4]) -> f64 {
    city.nodes
        .iter()
        .filter(|node| node.layer() == Layer::Pose)
        .map(|node| distance(node.position, start))
        .min_by(f64::total_cmp)
        .expect("a city has poses")
}

fn distance(at: [f64; 3], start: [f64; 4]) -> f64 {
    ((at[0] - start[0]).powi(2) + (at[1] - start[1]).powi(2) + (at[2] - start[2]).powi(2)).sqrt()
}

/// Whether the route starts at a pose as near the robot as any (a tie may go either way).
fn starts_at_a_nearest_pose(city: &City, route: &Route, start: [f64; 4]) -> bool {
    let at = city.nodes[(route.start.pose.0 - 1) as usize].position;
    (distance(at, start) - nearest_pose_distance(city, start)).abs() <= 1e-9
}

/// The poses the goal accepts, resolved apart from any planner.
fn terminal_poses(
    scene: &spade_planner::MemoryScene,
    index: &PoseIndex,
    start: [f64; 4],
    goal: &str,
) -> Vec<NodeId> {
    let goal = parse_goal(goal).expect("parses");
    let terminal = resolve(scene, index, &goal, [start[0], start[1], start[2]]).expect("resolves");
    goal_poses(index, &terminal)
}

struct Planners {
    spade: Planner,
    paper: Planner,
    flat: Planner,
    subsampled: Planner,
}

fn planners(scene: &MemoryScene) -> Planners {
    let index = Arc::new(PoseIndex::build(scene).expect("index"));
    let make = |kind| Planner::with_index(scene, index.clone(), kind).expect("planner");
    Planners {
        spade: make(PlannerKind::Spade),
        paper: make(PlannerKind::Paper),
        flat: make(PlannerKind::Flat),
        subsampled: make(PlannerKind::FlatSubsampled),
    }
}

/// Whether two failures are the same answer: the same reason for a missing route (Blocked
/// edges may be listed in another order of equal routes), else the same error.
fn same_failure(a: &PlanError, b: &PlanError) -> bool {
    match (a, b) {
        (
            PlanError::NoPath {
                from: fa,
                to: ta,
                reason: ra,
            },
            PlanError::NoPath {
                from: fb,
                to: tb,
                reason: rb,
            },
        ) => {
            fa == fb
                && ta == tb
                && matches!(
                    (ra, rb),
                    (NoPathReason::Disconnected, NoPathReason::Disconnected)
                        | (NoPathReason::Blocked { .. }, NoPathReason::Blocked { .. })
                )
        }
        _ => a.to_string() == b.to_string(),
    }
}

/// No pose twice: a shortest route over positive costs never comes back to where it was.
fn repeats_a_pose(route: &Route) -> Option<NodeId> {
    let mut seen = std::collections::HashSet::new();
    route
        .pose_ids()
        .into_iter()
        .find(|pose| !seen.insert(*pose))
}

/// One query asked of every kind: spade is exact (the flat-subsampled optimum, to 1e-9) and
/// fails exactly when flat does, with the same reason; the flat kinds agree; the paper walk is
/// valid, never cheaper, and gives up only where a route exists.
fn check_query(
    p: &mut Planners,
    scene: &MemoryScene,
    start: [f64; 4],
    goal: &str,
    walk_straight: bool,
) -> Result<(), TestCaseError> {
    let options = PlanOptions::default();
    let subsampled = p.subsampled.plan(scene, start, goal, &options);
    let flat = p.flat.plan(scene, start, goal, &options);
    let spade = p.spade.plan(scene, start, goal, &options);
    scene.clear_loads();
    let paper = p.paper.plan(scene, start, goal, &options);
    let goals = || terminal_poses(scene, p.subsampled.index(), start, goal);
    match (&subsampled, &flat) {
        (Ok(a), Ok(b)) => prop_assert!(same_cost(a.cost_m, b.cost_m), "{goal}: flat kinds differ"),
        (Err(a), Err(b)) => prop_assert!(same_failure(a, b), "{goal}: {a} / {b}"),
        (a, b) => prop_assert!(false, "{goal}: flat-subsampled {a:?}, flat {b:?}"),
    }
    match (&subsampled, &spade) {
        (Ok(optimum), Ok(route)) => {
            let goals = goals();
            prop_assert!(
                check_route(route, scene, &goals).is_ok(),
                "{goal}: {:?}",
                check_route(route, scene, &goals)
            );
            let oracle = oracle_cost(scene, route.start.pose, &goals).expect("reachable");
            prop_assert!(
                same_cost(optimum.cost_m, oracle),
                "{goal}: flat {} oracle {oracle}",
                optimum.cost_m
            );
            prop_assert!(
                same_cost(route.cost_m, optimum.cost_m),
                "{goal}: spade {} optimum {}",
                route.cost_m,
                optimum.cost_m
            );
            prop_assert!(
                repeats_a_pose(route).is_none(),
                "{goal}: {:?} twice",
                repeats_a_pose(route)
            );
        }
        (Err(a), Err(b)) => prop_assert!(same_failure(a, b), "{goal}: flat: {a} / spade: {b}"),
        (a, b) => prop_assert!(false, "{goal}: flat-subsampled {a:?}, spade {b:?}"),
    }
    match (&subsampled, &paper) {
        (Ok(optimum), Ok(route)) => {
            let goals = goals();
            prop_assert!(
                check_route(route, scene, &goals).is_ok(),
                "{goal}: paper {:?}",
                check_route(route, scene, &goals)
            );
            prop_assert!(route.cost_m >= optimum.cost_m - 1e-9 * optimum.cost_m.max(1.0));
            // On a grid city without Blocked edges the walk never backtracks: it loads only
            // the local graphs on its way.
            if walk_straight {
                let allowed = allowed_scopes(scene, &route.targets);
                for (scope, _) in scene.loads_unsorted() {
                    prop_assert!(
                        allowed.contains(&scope),
                        "{goal}: paper loaded {scope} off the way"
                    );
                }
            }
        }
        (
            Ok(_),
            Err(PlanError::NoPath {
                reason: NoPathReason::WalkGaveUp { .. },
                ..
            }),
        ) => {}
        (Err(a), Err(b)) => prop_assert!(same_failure(a, b), "{goal}: flat: {a} / paper: {b}"),
        (a, b) => prop_assert!(false, "{goal}: flat-subsampled {a:?}, paper {b:?}"),
    }
    Ok(())
}

/// Blocks a seeded share (per mille) of the traversable edges, of every scope.
fn block_some(city: &City, scene: &mut MemoryScene, seed: u64, per_mille: u32) {
    for edge in &city.edges {
        let Relation::Traversable { .. } = edge.relation else {
            continue;
        };
        let roll = edge.id.0.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ seed;
        if (roll >> 40) % 1000 < u64::from(per_mille) {
            scene
                .set_status(edge.id, TraversalStatus::Blocked)
                .expect("traversable");
        }
    }
}

proptest! {
    #![proptest_config(Config { cases: 96, ..Config::default() })]

    #[test]
    fn on_regular_cities_spade_is_exact_and_fails_exactly_when_flat_does(
        targets in 1usize..16,
        seed in any::<u64>(),
        extra_edges in 0u32..3,
        blocked_per_mille in prop_oneof![Just(0u32), 0u32..250],
        queries in prop::collection::vec((any::<usize>(), any::<u8>(), any::<usize>()), 3),
    ) {
        let (city, mut scene) = city(targets, seed, extra_edges);
        block_some(&city, &mut scene, seed, blocked_per_mille);
        let mut p = planners(&scene);
        for (start_pick, kind, goal_pick) in queries {
            let start = start_near(&city, start_pick);
            let goal = goal_for(&city, kind, goal_pick);
            check_query(&mut p, &scene, start, &goal, blocked_per_mille == 0)?;
            let route = p.spade.plan(&scene, start, &goal, &PlanOptions::default());
            if let Ok(route) = route {
                prop_assert!(starts_at_a_nearest_pose(&city, &route, start), "{goal}: starts at {}", route.start.pose);
            }
        }
    }

    #[test]
    fn on_irregular_cities_spade_is_exact_and_fails_exactly_when_flat_does(
        targets in 1usize..40,
        seed in any::<u64>(),
        extra_edges in 0u32..2,
        blocked_per_mille in prop_oneof![Just(0u32), 0u32..250],
        queries in prop::collection::vec((any::<usize>(), any::<u8>(), any::<usize>()), 3),
    ) {
        let (city, mut scene) = irregular_city(targets, seed, extra_edges);
        if !city.nodes.iter().any(|node| node.layer() == Layer::Pose) {
            // A city of targets without poses (one target may have none): there is nowhere
            // to start, and every planner refuses alike.
            let mut p = planners(&scene);
            let goal = format!("GoTo #{}", city.nodes[0].id);
            let start = [0.0, 0.0, 0.0, 0.0];
            let options = PlanOptions::default();
            let spade = p.spade.plan(&scene, start, &goal, &options);
            for other in [&mut p.paper, &mut p.flat, &mut p.subsampled] {
                let answer = other.plan(&scene, start, &goal, &options);
                match (&spade, &answer) {
                    (Err(a), Err(b)) => prop_assert!(same_failure(a, b), "{a} / {b}"),
                    _ => prop_assert!(false, "a city without poses planned: {spade:?} / {answer:?}"),
                }
            }
            return Ok(());
        }
        block_some(&city, &mut scene, seed, blocked_per_mille);
        let mut p = planners(&scene);
        for (start_pick, kind, goal_pick) in queries {
            let start = start_near(&city, start_pick);
            let goal = goal_for(&city, kind, goal_pick);
            check_query(&mut p, &scene, start, &goal, false)?;
        }
    }
}
