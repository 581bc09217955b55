//! Property tests over generated cities: spade's routes are valid and never beat the flat
//! optimum; the two flat baselines agree with each other and with petgraph.

use std::sync::Arc;

use proptest::prelude::*;
use proptest::test_runner::Config;
use spade_model::{Layer, Node, NodeId, Relation, TraversalStatus};
use spade_planner::{
    PlanError, PlanOptions, Planner, PlannerKind, PoseIndex, Route, parse_goal, resolve,
};
use spade_sim::City;

use crate::support::{allowed_scopes, check_route, city, goal_poses, oracle_cost, same_cost};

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
    flat: Planner,
    subsampled: Planner,
}

fn planners(scene: &spade_planner::MemoryScene) -> Planners {
    let index = Arc::new(PoseIndex::build(scene).expect("index"));
    let make = |kind| Planner::with_index(scene, index.clone(), kind).expect("planner");
    Planners {
        spade: make(PlannerKind::Spade),
        flat: make(PlannerKind::Flat),
        subsampled: make(PlannerKind::FlatSubsampled),
    }
}

proptest! {
    #![proptest_config(Config { cases: 96, ..Config::default() })]

    #[test]
    fn spade_routes_are_valid_and_never_cheaper_than_the_flat_optimum(
        targets in 1usize..16,
        seed in any::<u64>(),
        extra_edges in 0u32..3,
        queries in prop::collection::vec((any::<usize>(), any::<u8>(), any::<usize>()), 3),
    ) {
        let (city, scene) = city(targets, seed, extra_edges);
        let mut p = planners(&scene);
        let options = PlanOptions::default();
        for (start_pick, kind, goal_pick) in queries {
            let start = start_near(&city, start_pick);
            let goal = goal_for(&city, kind, goal_pick);
            let goals = terminal_poses(&scene, p.spade.index(), start, &goal);
            scene.clear_loads();
            let spade = p.spade.plan(&scene, start, &goal, &options).expect("spade plans");
            prop_assert!(check_route(&spade, &scene, &goals).is_ok(), "{goal}: {:?}", check_route(&spade, &scene, &goals));
            prop_assert!(starts_at_a_nearest_pose(&city, &spade, start), "{goal}: starts at {}", spade.start.pose);
            // only the local graphs on the way
            let allowed = allowed_scopes(&scene, &spade.targets);
            for (scope, _) in scene.loads_unsorted() {
                prop_assert!(allowed.contains(&scope), "{goal}: loaded {scope} off the way");
            }

            let flat = p.flat.plan(&scene, start, &goal, &options).expect("flat plans");
            let subsampled = p.subsampled.plan(&scene, start, &goal, &options).expect("plans");
            prop_assert!(check_route(&flat, &scene, &goals).is_ok(), "{:?}", check_route(&flat, &scene, &goals));
            prop_assert!(check_route(&subsampled, &scene, &goals).is_ok());
            prop_assert!(same_cost(flat.cost_m, subsampled.cost_m));
            let oracle = oracle_cost(&scene, spade.start.pose, &goals).expect("reachable");
            prop_assert!(same_cost(flat.cost_m, oracle), "flat {} oracle {oracle}", flat.cost_m);
            prop_assert!(spade.cost_m >= flat.cost_m - 1e-9 * flat.cost_m.max(1.0),
                "{goal}: spade {} < flat {}", spade.cost_m, flat.cost_m);
            // the flat planner exposes every pose edge, the subsampled one the traversable ones;
            // spade only the local graphs on its way, fewer on a city of several targets
            let exposed = |route: &Route| route.touched().edges_exposed;
            prop_assert!(exposed(&flat) >= exposed(&subsampled));
            if targets >= 4 {
                prop_assert!(exposed(&spade) < exposed(&subsampled),
                    "{goal}: spade exposed {} edges, flat-subsampled {}", exposed(&spade), exposed(&subsampled));
            }
        }
    }

    #[test]
    fn blocked_edges_are_never_used(
        targets in 2usize..12,
        seed in any::<u64>(),
        extra_edges in 0u32..3,
        blocked_per_mille in 20u32..250,
        queries in prop::collection::vec((any::<usize>(), any::<u8>(), any::<usize>()), 3),
    ) {
        let (city, mut scene) = city(targets, seed, extra_edges);
        // Block a seeded share of the traversable edges, of every scope.
        for edge in &city.edges {
            let Relation::Traversable { .. } = edge.relation else { continue };
            let roll = edge.id.0.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ seed;
            if (roll >> 40) % 1000 < u64::from(blocked_per_mille) {
                scene.set_status(edge.id, TraversalStatus::Blocked).expect("traversable");
            }
        }
        let mut p = planners(&scene);
        let options = PlanOptions::default();
        for (start_pick, kind, goal_pick) in queries {
            let start = start_near(&city, start_pick);
            let goal = goal_for(&city, kind, goal_pick);
            let goals = terminal_poses(&scene, p.spade.index(), start, &goal);
            let flat = p.flat.plan(&scene, start, &goal, &options);
            let subsampled = p.subsampled.plan(&scene, start, &goal, &options);
            let spade = p.spade.plan(&scene, start, &goal, &options);
            match (&flat, &subsampled) {
                (Ok(flat), Ok(subsampled)) => {
                    prop_assert!(check_route(flat, &scene, &goals).is_ok(), "{:?}", check_route(flat, &scene, &goals));
                    prop_assert!(check_route(subsampled, &scene, &goals).is_ok());
                    prop_assert!(same_cost(flat.cost_m, subsampled.cost_m));
                }
                (Err(PlanError::NoPath { .. }), Err(PlanError::NoPath { .. })) => {}
                (flat, subsampled) => prop_assert!(false, "{goal}: flat {flat:?} vs {subsampled:?}"),
            }
            match spade {
                Ok(spade) => {
                    prop_assert!(check_route(&spade, &scene, &goals).is_ok(), "{goal}: {:?}", check_route(&spade, &scene, &goals));
                    let Ok(flat) = &flat else {
                        return Err(TestCaseError::fail(format!("{goal}: spade found a way flat did not")));
                    };
                    prop_assert!(spade.cost_m >= flat.cost_m - 1e-9 * flat.cost_m.max(1.0));
                }
                Err(PlanError::NoPath { .. }) => {}
                Err(error) => prop_assert!(false, "{goal}: {error}"),
            }
        }
    }
}
