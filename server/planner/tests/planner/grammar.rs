//! Each goal-grammar error, as a user would meet it through `Planner::plan`.

use spade_model::NodeId;
use spade_planner::{NameKind, PlanError, PlannerKind};

use crate::support::SceneBuilder;
use crate::walk::{paper, plan};

fn error_of(goal: &str) -> PlanError {
    let p = paper();
    let scene = p.builder.build();
    plan(&scene, PlannerKind::Spade, goal).expect_err(goal)
}

#[test]
fn a_parse_error_says_where() {
    let PlanError::Parse(error) = error_of("GoTo level-1 from building-2") else {
        panic!("not a parse error");
    };
    assert_eq!((error.offset, error.column), (13, 14));
    assert_eq!(error.found, "`from`");
    assert!(error.to_string().contains("column 14"), "{error}");
    for goal in [
        "",
        "Fly home",
        "GoTo",
        "Inspect x in level-1",
        "GoTo #x",
        "GoTo \"car-1",
    ] {
        assert!(matches!(error_of(goal), PlanError::Parse(_)), "{goal}");
    }
}

#[test]
fn an_unknown_target_lists_the_closest_names() {
    let error = error_of("GoTo bulding-1");
    let PlanError::UnknownName {
        kind, candidates, ..
    } = &error
    else {
        panic!("{error}");
    };
    assert_eq!(*kind, NameKind::Target);
    assert_eq!(
        candidates[..2],
        ["building-1".to_owned(), "building-2".to_owned()]
    );
    assert!(error.to_string().contains("closest: building-1"), "{error}");
}

#[test]
fn an_unknown_level_is_looked_up_in_its_target() {
    let error = error_of("GoTo level-7 of building-1");
    let PlanError::UnknownName {
        kind,
        within,
        candidates,
        ..
    } = &error
    else {
        panic!("{error}");
    };
    assert_eq!(*kind, NameKind::Level);
    assert_eq!(within.as_deref(), Some("building-1"));
    assert_eq!(candidates, &["level-0", "level-1", "level-2"]);
}

#[test]
fn an_unknown_feature_lists_the_level_s_names_and_classes() {
    let error = error_of("Inspect open-windw in level-2 of building-2");
    let PlanError::UnknownName {
        kind,
        within,
        candidates,
        ..
    } = &error
    else {
        panic!("{error}");
    };
    assert_eq!(*kind, NameKind::Feature);
    assert_eq!(within.as_deref(), Some("level-2 of building-2"));
    assert_eq!(candidates[0], "open-window");
}

#[test]
fn an_unknown_class_lists_the_map_s_classes() {
    let error = error_of("Inspect windw");
    let PlanError::UnknownName {
        kind, candidates, ..
    } = &error
    else {
        panic!("{error}");
    };
    assert_eq!(*kind, NameKind::Class);
    assert_eq!(candidates[0], "window");
}

#[test]
fn a_feature_name_seen_from_two_poses_is_ambiguous_but_its_class_is_not() {
    let error = error_of("Inspect window-0 in level-0 of building-2");
    let PlanError::AmbiguousName {
        kind, candidates, ..
    } = &error
    else {
        panic!("{error}");
    };
    assert_eq!(*kind, NameKind::Feature);
    assert_eq!(candidates.len(), 2);
    assert!(candidates[0].contains("seen from pose-1"), "{error}");
    let p = paper();
    let scene = p.builder.build();
    let route = plan(
        &scene,
        PlannerKind::Spade,
        "Inspect window in level-0 of building-2",
    )
    .expect("a class picks its nearest instance");
    assert_eq!(route.terminal.pose, Some(p.b2_poses[0][1]));
}

#[test]
fn an_unknown_node_id_is_named() {
    let error = error_of("GoTo #9999");
    assert!(
        matches!(
            error,
            PlanError::UnknownNode {
                node_id: NodeId(9999)
            }
        ),
        "{error}"
    );
}

#[test]
fn duplicate_target_names_are_ambiguous_and_empty_targets_not_plannable() {
    let mut b = SceneBuilder::default();
    let first = b.target("car-1", "car", [0.0, 0.0, 0.0]);
    let level = b.level(first, "level-0", 0);
    b.pose(level, "pose-0", [1.0, 0.0, 1.5]);
    b.target("car-1", "car", [40.0, 0.0, 0.0]);
    b.target("empty-lot", "lot", [80.0, 0.0, 0.0]);
    let scene = b.build();
    let start = [1.0, 0.0, 1.5, 0.0];
    let mut planner = spade_planner::Planner::new(&scene, PlannerKind::Spade).expect("planner");
    let options = spade_planner::PlanOptions::default();
    let error = planner
        .plan(&scene, start, "GoTo car-1", &options)
        .expect_err("ambiguous");
    let PlanError::AmbiguousName { candidates, .. } = &error else {
        panic!("{error}");
    };
    assert_eq!(candidates, &["#1", "#4"]);
    let error = planner
        .plan(&scene, start, "GoTo empty-lot", &options)
        .expect_err("no level");
    assert!(
        matches!(
            error,
            PlanError::NotPlannable {
                node_id: NodeId(5),
                ..
            }
        ),
        "{error}"
    );
}
