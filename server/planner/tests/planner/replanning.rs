//! What replanning under obstructions relies on: a flat baseline patched in place, spade plans
//! cut after their first segment, one-segment plans without the global route, and failed plans
//! that still report their work.

use spade_model::read::SceneWrite;
use spade_model::{Layer, NodeId, Scope, TraversalStatus};
use spade_planner::{MemoryScene, PlanError, PlanOptions, Planner, PlannerKind, Route};
use spade_sim::City;

use crate::support::{check_route, city, same_cost};

/// A robot at the city's first pose going to its last target (routes of several segments).
fn across(city: &City) -> ([f64; 4], String) {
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
    ([x, y, z, 0.0], format!("GoTo {}", last.name))
}

fn first_pose_edge(route: &Route) -> spade_model::EdgeId {
    route
        .poses()
        .iter()
        .find_map(|pose| pose.via_edge)
        .expect("a route with an edge")
}

#[test]
fn a_flat_planner_told_of_a_status_write_patches_its_graph_and_plans_as_a_rebuilt_one() {
    let (city, mut scene) = city(16, 2, 1);
    let (start, goal) = across(&city);
    let mut planner = Planner::new(&scene, PlannerKind::Flat).expect("planner");
    let options = PlanOptions::default();
    let before_route = planner.plan(&scene, start, &goal, &options).expect("plans");
    let edge = first_pose_edge(&before_route);

    let before = spade_model::read::SceneRead::revision(&scene).expect("revision");
    let after = scene
        .set_edge_status(edge, TraversalStatus::Blocked, "test: a crate")
        .expect("written");
    planner.note_edge_status(edge, TraversalStatus::Blocked, before, after);
    let graph = planner.flat_graph().expect("a flat graph");
    assert_eq!(graph.revision(), after, "patched and restamped, not stale");

    let patched = planner.plan(&scene, start, &goal, &options).expect("plans");
    let ends: Vec<NodeId> = patched
        .poses()
        .last()
        .map(|pose| pose.pose)
        .into_iter()
        .collect();
    check_route(&patched, &scene, &ends).expect("a valid route");
    assert!(
        !patched
            .poses()
            .iter()
            .any(|pose| pose.via_edge == Some(edge))
    );
    let mut rebuilt = Planner::new(&scene, PlannerKind::Flat).expect("planner");
    let fresh = rebuilt.plan(&scene, start, &goal, &options).expect("plans");
    assert!(
        same_cost(patched.cost_m, fresh.cost_m),
        "{} vs {}",
        patched.cost_m,
        fresh.cost_m
    );
}

#[test]
fn a_patch_is_what_the_flat_planner_plans_on() {
    // Told of a Blocked status the scene does not have (same revision before and after): the
    // next plan avoids the edge, so it searched the patched graph and did not rebuild it.
    let (city, scene) = city(16, 2, 1);
    let (start, goal) = across(&city);
    let mut planner = Planner::new(&scene, PlannerKind::Flat).expect("planner");
    let options = PlanOptions::default();
    let route = planner.plan(&scene, start, &goal, &options).expect("plans");
    let edge = first_pose_edge(&route);
    let revision = spade_model::read::SceneRead::revision(&scene).expect("revision");
    planner.note_edge_status(edge, TraversalStatus::Blocked, revision, revision);
    let patched = planner.plan(&scene, start, &goal, &options).expect("plans");
    assert!(
        !patched
            .poses()
            .iter()
            .any(|pose| pose.via_edge == Some(edge))
    );
    assert!(patched.cost_m >= route.cost_m);
}

#[test]
fn a_patch_from_another_revision_is_refused_and_the_planner_rebuilds() {
    let (city, mut scene) = city(16, 2, 1);
    let (start, goal) = across(&city);
    let mut planner = Planner::new(&scene, PlannerKind::Flat).expect("planner");
    let options = PlanOptions::default();
    let route = planner.plan(&scene, start, &goal, &options).expect("plans");
    let edge = first_pose_edge(&route);
    let after = scene
        .set_edge_status(edge, TraversalStatus::Blocked, "test")
        .expect("written");
    // A stale "before": the graph is not of that revision, so nothing is patched.
    planner.note_edge_status(edge, TraversalStatus::Blocked, after + 7, after + 8);
    let graph_revision = planner.flat_graph().expect("flat").revision();
    assert!(graph_revision < after, "not restamped");
    let replanned = planner.plan(&scene, start, &goal, &options).expect("plans");
    assert!(
        !replanned
            .poses()
            .iter()
            .any(|pose| pose.via_edge == Some(edge))
    );
    assert_eq!(planner.flat_graph().expect("flat").revision(), after);
}

#[test]
fn a_plan_of_one_eager_segment_is_the_full_plans_first_segment() {
    let (city, scene) = city(25, 3, 1);
    let (start, goal) = across(&city);
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    let full = planner
        .plan(&scene, start, &goal, &PlanOptions::default())
        .expect("plans");
    assert!(full.complete);
    assert!(full.segments.len() > 2, "{:?}", full.targets);
    let lazy_options = PlanOptions {
        eager_segments: Some(1),
        ..PlanOptions::default()
    };
    let lazy = planner
        .plan(&scene, start, &goal, &lazy_options)
        .expect("plans");
    assert!(!lazy.complete);
    assert_eq!(lazy.segments.len(), 1);
    assert_eq!(lazy.segments[0], full.segments[0]);
    assert_eq!(lazy.targets, full.targets, "the whole global route is kept");
    assert!(lazy.touched().edges_exposed < full.touched().edges_exposed);
    assert!(lazy.touched().graphs_loaded < full.touched().graphs_loaded);
}

#[test]
fn zero_eager_segments_are_refused_naming_the_field() {
    let (city, scene) = city(4, 3, 0);
    let (start, goal) = across(&city);
    let mut planner = Planner::new(&scene, PlannerKind::Spade).expect("planner");
    let options = PlanOptions {
        eager_segments: Some(0),
        ..PlanOptions::default()
    };
    let error = planner
        .plan(&scene, start, &goal, &options)
        .expect_err("refused");
    assert!(
        matches!(
            error,
            PlanError::InvalidOption {
                field: "eager_segments",
                ..
            }
        ),
        "{error}"
    );
}

#[test]
fn a_paper_segment_plan_loads_the_segments_local_graphs_and_not_the_target_graph() {
    let (city, scene) = city(25, 3, 1);
    let (start, goal) = across(&city);
    let mut planner = Planner::new(&scene, PlannerKind::Paper).expect("planner");
    let full = planner
        .plan(&scene, start, &goal, &PlanOptions::default())
        .expect("plans");
    let next = full.targets[1];
    let segment = planner
        .plan_segment(&scene, &full.start, next)
        .expect("a segment");
    assert!(!segment.complete);
    assert_eq!(segment.targets, [full.start.target, next]);
    assert_eq!(segment.segments.len(), 1);
    assert_eq!(segment.segments[0], full.segments[0]);
    let scopes: Vec<Scope> = segment
        .steps
        .iter()
        .flat_map(|step| step.scopes_loaded.iter().copied())
        .collect();
    assert!(!scopes.contains(&Scope::Global), "{scopes:?}");
    assert!(scopes.contains(&Scope::between(full.start.target, next)));
    let global_edges = scene_global_edges(&scene);
    let segment_edges = segment.touched().edges_exposed;
    assert_eq!(planner.last_touched().edges_exposed, segment_edges);
    assert!(
        segment_edges + global_edges <= full.touched().edges_exposed,
        "{segment_edges} + {global_edges} vs {}",
        full.touched().edges_exposed
    );
    // Not a target: refused, naming it.
    let error = planner
        .plan_segment(&scene, &full.start, full.start.pose)
        .expect_err("a pose is no target");
    assert!(matches!(error, PlanError::UnknownNode { .. }), "{error}");
}

#[test]
fn a_segment_plan_avoiding_an_edge_is_the_plan_over_the_scene_with_it_blocked() {
    for kind in [PlannerKind::Spade, PlannerKind::Flat] {
        let (generated, scene) = city(25, 3, 1);
        let (start, goal) = across(&generated);
        let mut planner = Planner::new(&scene, kind).expect("planner");
        let full = planner
            .plan(&scene, start, &goal, &PlanOptions::default())
            .expect("plans");
        let next = full.targets[1];
        let avoided = first_pose_edge(&full);
        let around = planner
            .plan_segment_avoiding(&scene, &full.start, next, &[avoided])
            .map(|route| (route.poses(), planner.last_touched().edges_exposed));
        assert!(
            around
                .as_ref()
                .is_ok_and(|(poses, _)| poses.iter().all(|p| p.via_edge != Some(avoided))),
            "{kind}: {around:?}"
        );
        // The scene is not written.
        assert_eq!(scene.status_of(avoided), Some(TraversalStatus::Traversable));

        // The same plan over a scene where the edge is written Blocked.
        let (_, mut blocked) = city(25, 3, 1);
        blocked
            .set_edge_status(avoided, TraversalStatus::Blocked, "test")
            .expect("block");
        let mut planner = Planner::new(&blocked, kind).expect("planner");
        let written = planner
            .plan_segment(&blocked, &full.start, next)
            .map(|route| (route.poses(), planner.last_touched().edges_exposed));
        assert_eq!(around.ok(), written.ok(), "{kind}");
    }
}

fn scene_global_edges(scene: &MemoryScene) -> u64 {
    let graph = spade_model::read::SceneRead::local_graph(
        scene,
        Scope::Global,
        spade_model::TaskMode::PathFinding,
    )
    .expect("the target graph");
    (graph.arc_count() / 2) as u64
}

#[test]
fn a_failed_plan_still_reports_the_graphs_it_searched() {
    let (city, mut scene) = city(9, 4, 0);
    let (start, goal) = across(&city);
    for kind in [PlannerKind::Spade, PlannerKind::Flat] {
        let mut planner = Planner::new(&scene, kind).expect("planner");
        let route = planner
            .plan(&scene, start, &goal, &PlanOptions::default())
            .expect("plans");
        // Seal the start pose in: every traversable edge at it Blocked.
        let at = route.start.pose;
        let mut sealed = Vec::new();
        spade_model::read::SceneRead::for_each_edge(&scene, &mut |edge| {
            let traversable = matches!(edge.relation, spade_model::Relation::Traversable { .. });
            if traversable && (edge.src == at || edge.dst == at) {
                sealed.push(edge.id);
            }
        })
        .expect("edges");
        for edge_id in &sealed {
            scene
                .set_edge_status(*edge_id, TraversalStatus::Blocked, "sealed")
                .expect("written");
        }
        let error = planner
            .plan(&scene, start, &goal, &PlanOptions::default())
            .expect_err("sealed in");
        assert!(matches!(error, PlanError::NoPath { .. }), "{kind}: {error}");
        let touched = planner.last_touched();
        assert!(touched.edges_exposed > 0, "{kind}: {touched:?}");
        assert!(touched.graphs_loaded > 0, "{kind}: {touched:?}");
        if kind == PlannerKind::Flat {
            let flat = planner.flat_graph().expect("flat").edge_count() as u64;
            assert_eq!(touched.edges_exposed, flat);
        }
        for edge_id in &sealed {
            scene
                .set_edge_status(*edge_id, TraversalStatus::Traversable, "open again")
                .expect("written");
        }
    }
}
