//! Regressions from the planner review: each test is named after what broke.

use std::convert::Infallible;
use std::sync::Arc;

use spade_model::read::SceneRead;
use spade_model::{
    AttrValue, CsrGraph, Edge, Layer, LayerFields, Node, NodeId, Relation, Scope, TaskMode,
    TraversalStatus,
};
use spade_planner::{
    Destination, MAX_ALTERNATIVES, MAX_GOAL_BYTES, MemoryScene, NoPathReason, PlanError,
    PlanOptions, Planner, PlannerKind, Route, TRANSITION_POSE_ATTRIBUTE,
};
use spade_sim::City;

use crate::support::{SceneBuilder, check_route, city};
use crate::walk::{self, paper};

fn plan(
    scene: &MemoryScene,
    kind: PlannerKind,
    start: [f64; 4],
    goal: &str,
) -> Result<Route, PlanError> {
    Planner::new(scene, kind)?.plan(scene, start, goal, &PlanOptions::default())
}

/// The poses of a generated city's target's transition level: where `GoTo <target>` may end.
fn transition_level_poses(city: &City, target: &Node) -> Vec<NodeId> {
    let LayerFields::Target {
        transition_level: Some(level),
        ..
    } = target.fields
    else {
        panic!("a generated target designates its transition level");
    };
    city.nodes
        .iter()
        .filter(|node| node.layer() == Layer::Pose && node.parent == Some(level))
        .map(|node| node.id)
        .collect()
}

/// A robot at a city's first pose, going to its last target.
fn across_the_city(city: &City) -> ([f64; 4], String, Vec<NodeId>) {
    let pose = city
        .nodes
        .iter()
        .find(|node| node.layer() == Layer::Pose)
        .expect("a pose");
    let last = city
        .nodes
        .iter()
        .rfind(|node| node.layer() == Layer::Target)
        .expect("a target");
    let [x, y, z] = pose.position;
    (
        [x, y, z, 0.0],
        format!("GoTo {}", last.name),
        transition_level_poses(city, last),
    )
}

#[test]
fn a_flat_planner_built_before_a_status_change_avoids_the_newly_blocked_edge() {
    for kind in [PlannerKind::Flat, PlannerKind::FlatSubsampled] {
        let (city, mut scene) = city(4, 3, 0);
        let (start, goal, ends) = across_the_city(&city);
        let mut planner = Planner::new(&scene, kind).expect("planner");
        let options = PlanOptions::default();
        let before = planner.plan(&scene, start, &goal, &options).expect("plans");
        check_route(&before, &scene, &ends).expect("valid");
        let used = before.poses()[1].via_edge.expect("the first step's edge");
        scene
            .set_status(used, TraversalStatus::Blocked)
            .expect("traversable");

        let after = planner.plan(&scene, start, &goal, &options).expect("plans");
        check_route(&after, &scene, &ends).unwrap_or_else(|error| panic!("{kind}: {error}"));
        assert!(
            after.poses().iter().all(|pose| pose.via_edge != Some(used)),
            "{kind}"
        );
        assert!(after.cost_m >= before.cost_m, "{kind}");
    }
}

/// Level-1 designates pose-3 as its transition pose; pose-0 and pose-3 both have stairs down,
/// and the robot at pose-1 is nearer pose-0.
#[test]
fn leaving_a_level_goes_through_its_designated_transition_pose() {
    let mut b = SceneBuilder::default();
    let target = b.target("a", "building", [0.0, 0.0, 0.0]);
    let level0 = b.level(target, "level-0", 0);
    let level1 = b.level(target, "level-1", 1);
    let ground: Vec<NodeId> = (0..4)
        .map(|i| {
            b.pose(
                level0,
                &format!("pose-{i}"),
                [10.0 * f64::from(i), 0.0, 1.5],
            )
        })
        .collect();
    let upper: Vec<NodeId> = (0..4)
        .map(|i| {
            b.pose(
                level1,
                &format!("pose-{i}"),
                [10.0 * f64::from(i), 0.0, 4.5],
            )
        })
        .collect();
    for i in 0..3 {
        b.walk(ground[i], ground[i + 1], 0.0);
        b.walk(upper[i], upper[i + 1], 0.0);
    }
    b.walk(upper[0], ground[0], 0.5);
    b.walk(upper[3], ground[3], 0.5);
    b.cost(level0, level1, 3.5);
    b.node_mut(level1).attributes.insert(
        TRANSITION_POSE_ATTRIBUTE.to_owned(),
        AttrValue::Int(upper[3].0 as i64),
    );
    let mut scene = b.build();
    let goal = format!("GoTo #{}", ground[1]);
    let start = [10.0, 0.0, 4.5, 0.0];

    let route = plan(&scene, PlannerKind::Paper, start, &goal).expect("plans");
    check_route(&route, &scene, &[ground[1]]).expect("valid");
    assert_eq!(
        route.pose_ids(),
        [
            upper[1], upper[2], upper[3], ground[3], ground[2], ground[1]
        ]
    );

    // With the transition pose's stairs Blocked, the cheapest other stairs.
    let stairs = b
        .edges
        .iter()
        .find(|edge| edge.other_end(upper[3]) == Some(ground[3]))
        .map(|edge| edge.id)
        .expect("stairs");
    scene
        .set_status(stairs, TraversalStatus::Blocked)
        .expect("traversable");
    let route = plan(&scene, PlannerKind::Paper, start, &goal).expect("plans");
    check_route(&route, &scene, &[ground[1]]).expect("valid");
    assert_eq!(route.pose_ids(), [upper[1], upper[0], ground[0], ground[1]]);
}

/// Three kiosks in a row, a -- b -- c. The cheaper crossing a -> b lands on pose-0 of b, a dead
/// end; the dearer one on pose-1, from which b's exit to c can be reached.
struct Row {
    scene: MemoryScene,
    b_dead_end: NodeId,
    b_way_on: NodeId,
    b_exit: NodeId,
    c_entry: NodeId,
}

fn row() -> Row {
    let mut b = SceneBuilder::default();
    let ta = b.target("a", "kiosk", [0.0, 0.0, 0.0]);
    let la = b.level(ta, "level-0", 0);
    let a0 = b.pose(la, "pose-0", [0.0, 0.0, 1.5]);
    let a1 = b.pose(la, "pose-1", [5.0, 0.0, 1.5]);
    b.walk(a0, a1, 0.0);
    let tb = b.target("b", "kiosk", [20.0, 0.0, 0.0]);
    let lb = b.level(tb, "level-0", 0);
    let b_dead_end = b.pose(lb, "pose-0", [15.0, 1.0, 1.5]);
    let b_way_on = b.pose(lb, "pose-1", [15.0, -1.0, 1.5]);
    let b_exit = b.pose(lb, "pose-2", [25.0, 0.0, 1.5]);
    b.walk(b_way_on, b_exit, 0.0);
    let tc = b.target("c", "kiosk", [40.0, 0.0, 0.0]);
    let lc = b.level(tc, "level-0", 0);
    let c_entry = b.pose(lc, "pose-0", [35.0, 0.0, 1.5]);
    b.cost(a1, b_dead_end, 10.0);
    b.cost(a1, b_way_on, 11.0);
    b.cost(ta, tb, 20.0);
    b.cost(b_exit, c_entry, 10.0);
    b.cost(tb, tc, 20.0);
    Row {
        scene: b.build(),
        b_dead_end,
        b_way_on,
        b_exit,
        c_entry,
    }
}

#[test]
fn a_dead_end_entry_pose_is_backtracked() {
    let row = row();
    let start = [0.0, 0.0, 1.5, 0.0];
    let flat = plan(&row.scene, PlannerKind::Flat, start, "GoTo c").expect("flat plans");
    check_route(&flat, &row.scene, &[row.c_entry]).expect("valid");

    let route = plan(&row.scene, PlannerKind::Paper, start, "GoTo c").expect("spade plans");
    check_route(&route, &row.scene, &[row.c_entry]).expect("valid");
    let poses = route.pose_ids();
    assert!(!poses.contains(&row.b_dead_end), "{poses:?}");
    assert!(poses.ends_with(&[row.b_way_on, row.b_exit, row.c_entry]));
    assert_eq!(route.cost_m, flat.cost_m);
}

#[test]
fn a_dead_end_entry_into_the_terminal_target_is_backtracked() {
    let row = row();
    let start = [0.0, 0.0, 1.5, 0.0];
    let goal = format!("GoTo #{}", row.b_exit);
    let route = plan(&row.scene, PlannerKind::Paper, start, &goal).expect("plans");
    check_route(&route, &row.scene, &[row.b_exit]).expect("valid");
    assert!(route.pose_ids().ends_with(&[row.b_way_on, row.b_exit]));
}

#[test]
fn unknown_status_is_passable_for_every_planner() {
    let (city, mut scene) = city(4, 3, 0);
    for edge in &city.edges {
        if let Relation::Traversable { .. } = edge.relation {
            scene
                .set_status(edge.id, TraversalStatus::Unknown)
                .expect("traversable");
        }
    }
    let (start, goal, ends) = across_the_city(&city);
    for kind in PlannerKind::ALL {
        let route =
            plan(&scene, kind, start, &goal).unwrap_or_else(|error| panic!("{kind}: {error}"));
        check_route(&route, &scene, &ends).unwrap_or_else(|error| panic!("{kind}: {error}"));
        assert!(route.targets.len() > 1, "{kind}: {:?}", route.targets);
    }
}

#[test]
fn a_blocked_staircase_is_named_by_every_planner_as_what_stands_in_the_way() {
    // The staircase from level-1 down to Level-0 of building-1 is Blocked: the robot on
    // level-2 cannot get down, whichever neighbour a route tries.
    let p = paper();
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
        .expect("traversable");
    for kind in PlannerKind::ALL {
        let error = walk::plan(&scene, kind, "GoTo building-2").expect_err("no way down");
        let PlanError::NoPath { from, to, reason } = error else {
            panic!("{kind}: {error}");
        };
        assert_eq!(from, p.b1_poses[2][2], "{kind}: the start pose");
        assert_eq!(
            to,
            Destination::Level {
                level: p.b2_levels[0],
                target: p.b2
            },
            "{kind}: the goal"
        );
        assert_eq!(
            reason,
            NoPathReason::Blocked {
                edges: vec![stairs]
            },
            "{kind}"
        );
    }

    // Walled in at the start pose: every edge out of it is Blocked; the one on the best way
    // is named.
    let mut scene = p.builder.build();
    let start = p.b1_poses[2][2];
    for edge in p
        .builder
        .edges
        .iter()
        .filter(|edge| edge.other_end(start).is_some())
    {
        scene
            .set_status(edge.id, TraversalStatus::Blocked)
            .expect("traversable");
    }
    for kind in PlannerKind::ALL {
        let error = walk::plan(&scene, kind, "GoTo car-1").expect_err("walled in");
        let PlanError::NoPath {
            from,
            reason: NoPathReason::Blocked { edges },
            ..
        } = &error
        else {
            panic!("{kind}: {error}");
        };
        assert_eq!(*from, start, "{kind}");
        assert_eq!(edges.len(), 1, "{kind}: {edges:?}");
        let blocked = scene.edge(edges[0]).expect("an edge of the scene");
        assert!(blocked.other_end(start).is_some(), "{kind}: {edges:?}");
        assert!(error.to_string().contains("Blocked"), "{kind}: {error}");
    }
}

#[test]
fn too_many_alternatives_are_refused_naming_the_field_and_the_limit() {
    let p = paper();
    let scene = p.builder.build();
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    let options = |alternatives| PlanOptions {
        alternatives,
        ..PlanOptions::default()
    };
    assert!(
        planner
            .plan(
                &scene,
                walk::START,
                "GoTo car-1",
                &options(MAX_ALTERNATIVES)
            )
            .is_ok()
    );
    let error = planner
        .plan(&scene, walk::START, "GoTo car-1", &options(1_000_000))
        .expect_err("too many");
    assert!(
        matches!(
            error,
            PlanError::InvalidOption {
                field: "alternatives",
                ..
            }
        ),
        "{error}"
    );
    let message = error.to_string();
    assert!(message.contains("alternatives") && message.contains(&MAX_ALTERNATIVES.to_string()));
}

#[test]
fn a_max_distance_that_is_not_finite_and_positive_is_refused() {
    let p = paper();
    let scene = p.builder.build();
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    for max_distance_m in [f64::NAN, f64::INFINITY, 0.0, -1.0] {
        let options = PlanOptions {
            max_distance_m,
            ..PlanOptions::default()
        };
        // The robot far from every pose: a NaN limit once let it through.
        let error = planner
            .plan(&scene, [1e6, 1e6, 0.0, 0.0], "GoTo car-1", &options)
            .expect_err("refused");
        assert!(
            matches!(
                error,
                PlanError::InvalidOption {
                    field: "max_distance_m",
                    ..
                }
            ),
            "{max_distance_m}: {error}"
        );
        let error = planner
            .index()
            .localize([1e6, 1e6, 0.0, 0.0], max_distance_m)
            .expect_err("refused");
        assert!(
            matches!(
                error,
                PlanError::InvalidOption {
                    field: "max_distance_m",
                    ..
                }
            ),
            "{max_distance_m}: {error}"
        );
    }
}

#[test]
fn an_overlong_goal_is_refused_and_long_names_are_cut_in_errors() {
    let p = paper();
    let scene = p.builder.build();
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    let options = PlanOptions::default();

    let overlong = format!("GoTo {}", "x".repeat(MAX_GOAL_BYTES));
    let error = planner
        .plan(&scene, walk::START, &overlong, &options)
        .expect_err("too long");
    let PlanError::Parse(parse) = &error else {
        panic!("{error}");
    };
    assert_eq!(parse.offset, MAX_GOAL_BYTES);
    assert!(
        error
            .to_string()
            .contains(&format!("at most {MAX_GOAL_BYTES} bytes"))
    );

    // A name within the limit but far longer than any map name: not compared, and cut.
    let long_name = "b".repeat(MAX_GOAL_BYTES - 10);
    let error = planner
        .plan(&scene, walk::START, &format!("GoTo {long_name}"), &options)
        .expect_err("unknown");
    let PlanError::UnknownName {
        name, candidates, ..
    } = &error
    else {
        panic!("{error}");
    };
    assert!(candidates.is_empty(), "{candidates:?}");
    assert!(name.chars().count() <= 65 && name.ends_with('…'), "{name}");
    assert!(error.to_string().len() < 200, "{error}");

    // A short unknown name is still compared.
    let error = planner
        .plan(&scene, walk::START, "GoTo building-3", &options)
        .expect_err("unknown");
    assert!(error.to_string().contains("building-1"), "{error}");
}

/// A scene whose local graphs cannot be read.
struct Unreadable(MemoryScene);

#[derive(Debug, thiserror::Error)]
#[error("the disk is gone")]
struct DiskGone;

impl SceneRead for Unreadable {
    type Error = DiskGone;

    fn node(&self, node_id: NodeId) -> Result<Option<Node>, DiskGone> {
        Ok(infallible(self.0.node(node_id)))
    }

    fn children(&self, scope: Scope) -> Result<Vec<NodeId>, DiskGone> {
        Ok(infallible(self.0.children(scope)))
    }

    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>, DiskGone> {
        Ok(infallible(self.0.child_by_name(scope, name)))
    }

    fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>, DiskGone> {
        Ok(infallible(self.0.nodes_by_class(class)))
    }

    fn local_graph(&self, _: Scope, _: TaskMode) -> Result<Arc<CsrGraph>, DiskGone> {
        Err(DiskGone)
    }

    fn for_each_node(&self, visit: &mut dyn FnMut(&Node)) -> Result<(), DiskGone> {
        infallible(self.0.for_each_node(visit));
        Ok(())
    }

    fn for_each_edge(&self, visit: &mut dyn FnMut(&Edge)) -> Result<(), DiskGone> {
        infallible(self.0.for_each_edge(visit));
        Ok(())
    }

    fn revision(&self) -> Result<u64, DiskGone> {
        Ok(self.0.revision())
    }
}

fn infallible<T>(result: Result<T, Infallible>) -> T {
    match result {
        Ok(value) => value,
        Err(never) => match never {},
    }
}

#[test]
fn a_scene_error_shows_its_source_once() {
    let scene = Unreadable(paper().builder.build());
    // What a chain printer (anyhow's `{:#}`) shows: each error's message, then its source's.
    let chain_of = |error: &PlanError| {
        let mut chain = error.to_string();
        let mut source = std::error::Error::source(error);
        while let Some(cause) = source {
            chain = format!("{chain}: {cause}");
            source = cause.source();
        }
        chain
    };
    let mut planner = Planner::new(&scene, PlannerKind::Paper).expect("the index reads nodes");
    let error = planner
        .plan(&scene, walk::START, "GoTo car-1", &PlanOptions::default())
        .expect_err("unreadable");
    assert!(matches!(error, PlanError::Scene { .. }), "{error}");
    assert_eq!(
        chain_of(&error),
        "reading the scene failed: the disk is gone"
    );
    // Spade reads the local graphs when it builds its overlay: the same error there.
    let error = Planner::new(&scene, PlannerKind::Spade).expect_err("unreadable");
    assert_eq!(
        chain_of(&error),
        "reading the scene failed: the disk is gone"
    );
}
