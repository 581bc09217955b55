//! Invariants over random obstructions on the street: the robot's waypoints never touch an
//! occupied voxel, its route never uses a Blocked edge, and every mission ends.

use proptest::prelude::*;
use spade_navigation::{Obstruction, Outcome};

use crate::scenes::{STREET_START, assert_follows_no_blocked_edge, config, start, street};

/// A box on or near the street: x along it, y across it, half sizes.
fn obstruction() -> impl Strategy<Value = Obstruction> {
    (-10.0..90.0_f64, -6.0..6.0_f64, 0.3..3.0_f64, 0.3..12.0_f64).prop_map(|(x, y, hx, hy)| {
        Obstruction::Box {
            min_m: [x - hx, y - hy, 0.0],
            max_m: [x + hx, y + hy, 2.5],
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn the_robot_never_touches_an_obstacle_nor_follows_a_blocked_edge(
        obstructions in proptest::collection::vec(obstruction(), 1..4),
    ) {
        let mut scene = street();
        let mut navigation = start(&mut scene, "GoTo #33", STREET_START);
        let robot = config().robot;
        let mut steps = 0;
        while navigation.outcome().is_none() {
            // One obstruction comes into view per step.
            if let Some(obstruction) = obstructions.get(steps) {
                navigation.report_obstruction(&mut scene, obstruction).expect("report");
                assert_follows_no_blocked_edge(&scene, &navigation);
                if navigation.outcome().is_some() {
                    break;
                }
            }
            let waypoints = navigation.waypoints_m();
            let check = navigation.map().check_route(&robot, &waypoints).expect("check");
            prop_assert!(check.is_free(), "waypoints {waypoints:?} blocked: {check:?}");
            let Some(next) = navigation.remaining_poses().get(1).copied() else {
                prop_assert!(false, "no pose ahead while navigating: {:?}", navigation.events());
                break;
            };
            let [x, y, z] = next.position;
            navigation.robot_localised(&mut scene, [x, y, z, 0.0]).expect("localised");
            assert_follows_no_blocked_edge(&scene, &navigation);
            steps += 1;
            prop_assert!(steps < 20, "the mission does not end: {:?}", navigation.events());
        }
        match navigation.outcome() {
            Some(Outcome::Reached { pose }) => prop_assert_eq!(pose.0, 33),
            Some(Outcome::Unreachable { blocked_edges, .. }) => {
                prop_assert!(!blocked_edges.is_empty());
            }
            None => prop_assert!(false, "still navigating"),
        }
    }
}
