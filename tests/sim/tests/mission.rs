//! Missions through a generated city: every goal ends, the log is deterministic, and the robot
//! never hits a true obstruction nor follows a Blocked edge.

use spade_planner::MemoryScene;
use spade_sim::{
    City, CityConfig, GoalOutcome, MissionConfig, MissionReport, Strategy, TrueMap, run_mission,
};

fn mission(seed: u64, strategy: Strategy) -> (MissionReport, MemoryScene) {
    let city = City::generate(&CityConfig {
        targets: 16,
        seed,
        extra_edges: 1,
    });
    let mut scene = MemoryScene::new(city.nodes, city.edges).expect("a valid city");
    let config = MissionConfig::new(3, 4, seed, strategy).expect("config");
    let report = run_mission(&mut scene, &config).expect("the mission runs");
    (report, scene)
}

fn assert_invariants(report: &MissionReport, scene: &MemoryScene) {
    assert_eq!(report.goals.len(), 3);
    for goal in &report.goals {
        assert!(
            matches!(
                goal.outcome,
                GoalOutcome::Reached | GoalOutcome::Unreachable
            ),
            "{goal:?}"
        );
    }
    assert_eq!(report.collisions, 0, "the robot hit a true obstruction");
    assert_eq!(
        report.blocked_traversals, 0,
        "the robot followed a Blocked edge"
    );
    for edge_id in &report.blocked_edges {
        assert_eq!(
            scene.status_of(*edge_id),
            Some(spade_model::TraversalStatus::Blocked)
        );
    }
    let summary = report.summary();
    assert_eq!(summary.reached + summary.unreachable, 3);
    assert_eq!(summary.counts["reached"] as usize, summary.reached);
    assert_eq!(summary.counts["unreachable"] as usize, summary.unreachable);
}

#[test]
fn a_spade_mission_ends_every_goal_safely_and_deterministically() {
    for seed in [1, 2, 3] {
        let (report, scene) = mission(seed, Strategy::Spade);
        assert_invariants(&report, &scene);
        assert_eq!(report.obstructions.len(), 4);
        let (again, _) = mission(seed, Strategy::Spade);
        assert_eq!(report.deterministic_log(), again.deterministic_log());
        assert!(
            report
                .events
                .iter()
                .any(|event| event.kind.name() == "plan")
        );
    }
}

#[test]
fn a_global_mission_ends_every_goal_safely_and_deterministically() {
    for seed in [1, 2, 3] {
        let (report, scene) = mission(seed, Strategy::Global);
        assert_invariants(&report, &scene);
        let (again, _) = mission(seed, Strategy::Global);
        assert_eq!(report.deterministic_log(), again.deterministic_log());
        for event in &report.events {
            assert!(
                matches!(
                    event.kind.name(),
                    "plan" | "global-replan" | "reached" | "unreachable"
                ),
                "{event:?}"
            );
        }
    }
}

#[test]
fn both_strategies_face_the_same_obstructions_and_goals() {
    let (spade, _) = mission(4, Strategy::Spade);
    let (global, _) = mission(4, Strategy::Global);
    assert_eq!(spade.obstructions, global.obstructions);
    let goals = |report: &MissionReport| -> Vec<String> {
        report.goals.iter().map(|goal| goal.goal.clone()).collect()
    };
    assert_eq!(goals(&spade), goals(&global));
}

#[test]
fn seeded_missions_keep_the_invariants_and_use_every_repair() {
    let mut repairs = std::collections::BTreeMap::new();
    for seed in 1..=7 {
        for strategy in [Strategy::Spade, Strategy::Global] {
            let city = City::generate(&CityConfig {
                targets: 36,
                seed,
                extra_edges: 1,
            });
            let mut scene = MemoryScene::new(city.nodes, city.edges).expect("a valid city");
            let config = MissionConfig::new(4, 12, seed, strategy).expect("config");
            let report = run_mission(&mut scene, &config).expect("the mission runs");
            assert_eq!(report.collisions, 0, "seed {seed} {strategy}");
            assert_eq!(report.blocked_traversals, 0, "seed {seed} {strategy}");
            let summary = report.summary();
            assert_eq!(
                summary.reached + summary.unreachable,
                4,
                "seed {seed} {strategy}"
            );
            for (kind, count) in summary.counts {
                *repairs.entry((strategy.as_str(), kind)).or_insert(0) += count;
            }
        }
    }
    for kind in ["geometric-detour", "local-replan", "global-replan"] {
        assert!(
            repairs[&("spade", kind)] > 0,
            "spade never did a {kind}: {repairs:?}"
        );
    }
    assert!(repairs[&("global", "global-replan")] > 0);
    assert_eq!(repairs[&("global", "geometric-detour")], 0);
    assert_eq!(repairs[&("global", "local-replan")], 0);
}

/// Runs one mission on a fresh city and checks every goal against a flat search over the true
/// map (every hidden obstruction's edges known): a goal it reaches must end Reached, and a goal
/// that ended Unreachable must be unreachable on it. Returns (truly reachable, truly
/// unreachable) goals.
fn check_against_the_true_map(
    targets: usize,
    goals: usize,
    obstructions: usize,
    seed: u64,
    strategy: Strategy,
) -> (usize, usize) {
    let city = City::generate(&CityConfig {
        targets,
        seed,
        extra_edges: 1,
    });
    let before = MemoryScene::new(city.nodes.clone(), city.edges.clone()).expect("a valid city");
    let mut scene = MemoryScene::new(city.nodes, city.edges).expect("a valid city");
    let config = MissionConfig::new(goals, obstructions, seed, strategy).expect("config");
    let report = run_mission(&mut scene, &config).expect("the mission runs");
    let index = spade_planner::PoseIndex::build(&before).expect("an index");
    let truth = TrueMap::build(&before, &index, &report.obstructions, &config).expect("truth");
    let context = format!("seed {seed} {strategy} {targets} targets {obstructions} obstructions");
    assert_eq!(
        report.collisions, 0,
        "{context}: the robot hit a true obstruction"
    );
    assert_eq!(
        report.blocked_traversals, 0,
        "{context}: the robot followed a Blocked edge"
    );
    let mut counts = (0, 0);
    for goal in &report.goals {
        let target = goal
            .goal
            .strip_prefix("GoTo #")
            .and_then(|id| id.parse().ok())
            .map(spade_model::NodeId)
            .expect("a GoTo #<target> goal");
        let poses = index
            .target(target)
            .and_then(|entry| entry.transition_level)
            .and_then(|level| index.level(level))
            .map(|level| level.poses.clone())
            .expect("the goal's transition level");
        let reachable = truth.reachable(goal.start_pose, &poses);
        if reachable {
            counts.0 += 1;
            assert_eq!(
                goal.outcome,
                GoalOutcome::Reached,
                "{context}: {} from #{} is reachable on the true map but ended {:?}",
                goal.goal,
                goal.start_pose,
                goal.outcome
            );
        } else {
            counts.1 += 1;
            assert_ne!(
                goal.outcome,
                GoalOutcome::StepLimit,
                "{context}: {} ran out of steps",
                goal.goal
            );
        }
        if goal.outcome == GoalOutcome::Unreachable {
            assert!(
                !reachable,
                "{context}: {} ended Unreachable but the true map reaches it",
                goal.goal
            );
        }
    }
    counts
}

#[test]
fn every_reachable_goal_is_reached_and_unreachable_only_when_the_true_map_agrees() {
    let mut reachable = 0;
    let mut unreachable = 0;
    for seed in 1..=6 {
        for strategy in [Strategy::Spade, Strategy::Global] {
            // Dense obstructions in a small city, so that some goals are sealed off.
            let (yes, no) = check_against_the_true_map(16, 3, 14, seed, strategy);
            reachable += yes;
            unreachable += no;
        }
    }
    assert!(
        reachable > 0,
        "no goal was reachable: the test checks nothing"
    );
    assert!(
        unreachable > 0,
        "no goal was sealed off: the Unreachable side is not exercised ({reachable} reachable)"
    );
}

/// Many seeds and sizes; run in release: `cargo test --release -p spade-sim --test mission --
/// --ignored`.
#[test]
#[ignore = "soak: hundreds of missions, minutes in release"]
fn soak_every_reachable_goal_is_reached_over_many_seeds() {
    let mut reachable = 0;
    let mut unreachable = 0;
    for seed in 1..=200 {
        for strategy in [Strategy::Spade, Strategy::Global] {
            let (targets, obstructions) = match seed % 3 {
                0 => (16, 14),
                1 => (36, 12),
                _ => (64, 40),
            };
            let (yes, no) = check_against_the_true_map(targets, 4, obstructions, seed, strategy);
            reachable += yes;
            unreachable += no;
        }
    }
    eprintln!("{reachable} goals truly reachable, {unreachable} sealed off");
    assert!(reachable > 0 && unreachable > 0);
}
