//! The runners' accounts of time and reuse.

use spade_planner::MemoryScene;

use super::{MissionConfig, MissionReport, Strategy, run_mission};
use crate::{City, CityConfig};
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
