//! The index from its parts, archived and read back as a store keeps them, answers exactly as
//! the index built from the scene.

use proptest::prelude::*;
use proptest::test_runner::Config;
use spade_model::{Layer, NodeId};
use spade_planner::{PoseIndex, PoseIndexParts, parse_goal, resolve};
use spade_sim::City;

use crate::support::city;

/// The parts through an rkyv archive: what a store writes and a fresh process reads.
fn archived_round_trip(parts: &PoseIndexParts) -> PoseIndexParts {
    let bytes = rkyv::to_bytes::<rkyv::rancor::Error>(parts).expect("encode");
    rkyv::from_bytes::<PoseIndexParts, rkyv::rancor::Error>(&bytes).expect("decode")
}

/// Every entry table of the index, as its public accessors show it.
pub fn tables(index: &PoseIndex, city: &City) -> String {
    let mut out = String::new();
    for node in &city.nodes {
        let id = node.id;
        out += &format!(
            "{id}: {:?} {:?} {:?}\n",
            index.pose(id),
            index.target(id),
            index.level(id).map(|level| (
                level.id,
                level.target,
                &level.name,
                level.index,
                level.position,
                level.transition_pose,
                &level.poses
            )),
        );
    }
    out += &format!(
        "{} poses; targets {:?}; names {:?}\n",
        index.pose_count(),
        index.target_ids(),
        index.target_names().collect::<Vec<_>>()
    );
    for name in index.target_names() {
        out += &format!("named {name}: {:?}\n", index.targets_named(name));
    }
    for class in index.classes() {
        out += &format!(
            "class {class}: {:?} {:?}\n",
            index.features_of_class(class),
            index.targets_of_class(class)
        );
    }
    out
}

/// Goals of every kind the city can answer.
fn goals(city: &City) -> Vec<String> {
    let name_of = |id: NodeId| city.nodes[(id.0 - 1) as usize].name.clone();
    let mut goals = vec!["GoTo nowhere".to_owned(), "Inspect unicorn".to_owned()];
    for node in city.nodes.iter().step_by(7) {
        goals.push(format!("GoTo #{}", node.id));
        match node.layer() {
            Layer::Target => goals.push(format!("GoTo {}", node.name)),
            Layer::Level => {
                let target = node.parent.expect("level parent");
                goals.push(format!("GoTo {} of {}", node.name, name_of(target)));
            }
            Layer::Feature => goals.push(format!("Inspect {}", node.class)),
            Layer::Pose => {}
        }
    }
    goals
}

proptest! {
    #![proptest_config(Config { cases: 24, ..Config::default() })]

    #[test]
    fn the_index_from_archived_parts_answers_as_the_index_built_from_the_scene(
        targets in 1usize..12,
        seed in 0u64..1_000,
        extra_edges in 0u32..3,
        probes in prop::collection::vec((-50.0f64..250.0, -50.0f64..250.0, 0.0f64..12.0), 8),
    ) {
        let (city, scene) = city(targets, seed, extra_edges);
        let built = PoseIndex::build(&scene).expect("build");
        let parts = PoseIndexParts::from_scene(&scene).expect("parts");
        let restored = archived_round_trip(&parts);
        prop_assert_eq!(&restored, &parts);
        let loaded = PoseIndex::from_parts(restored).expect("from parts");

        prop_assert_eq!(tables(&loaded, &city), tables(&built, &city));
        for (x, y, z) in probes {
            let start = [x, y, z, x.rem_euclid(6.0)];
            let localized = |index: &PoseIndex| format!("{:?}", index.localize(start, 1e6));
            prop_assert_eq!(localized(&loaded), localized(&built));
            let near = |index: &PoseIndex| index.nodes_within([x, y, z], 40.0, None, 50);
            prop_assert_eq!(near(&loaded), near(&built));
            for level in built.target_ids().iter().filter_map(|id| built.target(*id)) {
                for level in &level.levels {
                    prop_assert_eq!(
                        loaded.level_poses_by_distance(*level, [x, y, z]),
                        built.level_poses_by_distance(*level, [x, y, z])
                    );
                }
            }
            for goal in goals(&city) {
                let goal = parse_goal(&goal).expect("goal parses");
                let answer = |index: &PoseIndex| {
                    format!("{:?}", resolve(&scene, index, &goal, [x, y, z]))
                };
                prop_assert_eq!(answer(&loaded), answer(&built));
            }
        }
    }
}

#[test]
fn a_pose_whose_level_is_missing_is_refused_from_parts_as_from_the_scene() {
    let (_, scene) = city(2, 3, 0);
    let mut parts = PoseIndexParts::from_scene(&scene).expect("parts");
    let pose = parts.poses.first_mut().expect("a pose");
    pose.level = Some(NodeId(u64::MAX));
    let id = pose.id;
    let error = PoseIndex::from_parts(parts).expect_err("inconsistent");
    assert!(
        matches!(error, spade_planner::PlanError::Inconsistent { node_id, .. } if node_id == id),
        "{error}"
    );
}
