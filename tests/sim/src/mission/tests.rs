//! The runners' accounts of time and reuse.

use spade_planner::{MemoryScene, PoseIndex};

use super::{MissionConfig, MissionReport, Strategy, run_mission, target_ids};
use crate::{City, CityConfig, IrregularConfig};
use spade_navigation::EventKind;

fn mission(seed: u64, strategy: Strategy) -> MissionReport {
    let city = City::generate(&CityConfig {
        targets: 36,
        seed,
        extra_edges: 1,
    });
    let mut scene = MemoryScene::new(city.nodes, city.edges).expect("a valid city");
    let config = MissionConfig::new(4, 12, seed, strategy).expect("config");
    run_mission(&mut scene, &config).expect("the mission runs")
}

#[test]
fn every_replan_is_timed_until_its_route_and_until_its_write_is_durable() {
    for strategy in [Strategy::Spade, Strategy::Global] {
        let report = mission(3, strategy);
        let mut replans = 0;
        for event in &report.events {
            match event.kind {
                EventKind::LocalReplan { .. } | EventKind::GlobalReplan { .. } => {
                    replans += 1;
                    let durable = event.durable_micros.expect("a replan writes");
                    assert!(durable >= event.micros, "{strategy}: {event:?}");
                }
                EventKind::Plan { .. } | EventKind::GeometricDetour { .. } => {
                    assert_eq!(event.durable_micros, None, "{strategy}: {event:?}");
                }
                EventKind::Reached { .. } | EventKind::Unreachable { .. } => {}
            }
        }
        assert!(replans > 0, "{strategy}: no replan to check");
    }
}

#[test]
fn spade_segment_plans_reuse_the_route_while_nothing_is_written() {
    let spade = mission(3, Strategy::Spade).summary();
    assert!(spade.plans > spade.plans_searched, "{spade:?}");
    // The global strategy's flat planner searches for every plan.
    let global = mission(3, Strategy::Global).summary();
    assert_eq!(global.plans, global.plans_searched, "{global:?}");
}

#[test]
fn missions_go_only_to_targets_a_robot_can_arrive_at() {
    let city = City::irregular(&IrregularConfig {
        targets: 300,
        seed: 1,
        extra_edges: 0,
    });
    let scene = MemoryScene::new(city.nodes, city.edges).expect("a valid city");
    let index = PoseIndex::build(&scene).expect("an index");
    let all = index.target_ids();
    let goals = target_ids(&index);
    let without_poses: Vec<_> = all.iter().filter(|id| !goals.contains(id)).collect();
    assert!(
        !without_poses.is_empty(),
        "the irregular city should hold a target whose transition level has no pose"
    );
    for target in without_poses {
        let level = index
            .target(*target)
            .and_then(|target| target.transition_level)
            .and_then(|level| index.level(level));
        assert!(level.is_none_or(|level| level.poses.is_empty()), "{target}");
    }
}

#[test]
fn a_mission_on_an_irregular_city_runs_to_the_end() {
    let city = City::irregular(&IrregularConfig {
        targets: 60,
        seed: 2,
        extra_edges: 1,
    });
    let mut scene = MemoryScene::new(city.nodes, city.edges).expect("a valid city");
    let config = MissionConfig::new(6, 12, 2, Strategy::Spade).expect("config");
    let report = run_mission(&mut scene, &config).expect("the mission runs");
    let summary = report.summary();
    assert_eq!(summary.reached + summary.unreachable, 6, "{summary:?}");
}
