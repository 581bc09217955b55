//! The paper's cases, each asserting the exact event sequence.

use spade_model::{EdgeId, NodeId, TraversalStatus};
use spade_navigation::{EventKind, Navigation, Obstruction, Outcome};
use spade_planner::{MemoryScene, PlannerKind};

use crate::scenes::{
    HUB_START, STREET_START, assert_follows_no_blocked_edge, hub, start, start_with, street,
};

fn kinds(navigation: &Navigation) -> Vec<EventKind> {
    navigation
        .events()
        .iter()
        .map(|event| event.kind.clone())
        .collect()
}

fn plan(from: u64, to: u64) -> EventKind {
    EventKind::Plan {
        from_target: NodeId(from),
        to_target: NodeId(to),
    }
}

/// A global replan of the exact planner: the pose edge alone is marked Blocked.
fn global(pose_edge: u64) -> EventKind {
    EventKind::GlobalReplan {
        blocked_pose_edge: Some(EdgeId(pose_edge)),
        blocked_target_edge: None,
    }
}

/// A global replan of the paper's walk: the pose edge and the segment's Target-Target edge.
fn paper_global(pose_edge: u64, target_edge: u64) -> EventKind {
    EventKind::GlobalReplan {
        blocked_pose_edge: Some(EdgeId(pose_edge)),
        blocked_target_edge: Some(EdgeId(target_edge)),
    }
}

fn wall(min_m: [f64; 3], max_m: [f64; 3]) -> Obstruction {
    Obstruction::Box { min_m, max_m }
}

fn localise(scene: &mut MemoryScene, navigation: &mut Navigation, at: [f64; 3]) {
    navigation
        .robot_localised(scene, [at[0], at[1], at[2], 0.0])
        .expect("localised");
    assert_follows_no_blocked_edge(scene, navigation);
}

fn report(
    scene: &mut MemoryScene,
    navigation: &mut Navigation,
    obstruction: &Obstruction,
) -> usize {
    let count = navigation
        .report_obstruction(scene, obstruction)
        .expect("report")
        .len();
    assert_follows_no_blocked_edge(scene, navigation);
    count
}

#[test]
fn an_obstacle_with_room_beside_it_is_gone_around_geometrically() {
    let mut scene = street();
    let mut navigation = start(&mut scene, "GoTo #33", STREET_START);
    let revision = scene.revision();
    // A parked car in the middle of the crossing, room on both sides.
    let car = wall([19.0, -1.0, 0.0], [21.0, 1.0, 1.8]);
    assert_eq!(report(&mut scene, &mut navigation, &car), 1);
    let waypoints = navigation.waypoints_m();
    assert!(
        waypoints.len() > 3,
        "the detour adds waypoints: {waypoints:?}"
    );
    assert!(waypoints.iter().any(|point| point[1].abs() > 1.0));
    assert_eq!(scene.revision(), revision, "a detour writes nothing");

    localise(&mut scene, &mut navigation, [35.0, 0.0, 1.0]);
    localise(&mut scene, &mut navigation, [45.0, 0.0, 1.0]);
    localise(&mut scene, &mut navigation, [75.0, 0.0, 1.0]);
    localise(&mut scene, &mut navigation, [85.0, 0.0, 1.0]);

    let detour = navigation.events().get(1).map(|event| event.kind.clone());
    let Some(EventKind::GeometricDetour { edge_id, length_m }) = detour else {
        panic!("expected a detour second: {:?}", kinds(&navigation));
    };
    assert_eq!(edge_id, EdgeId(6));
    assert!(length_m > 30.0, "{length_m}");
    assert_eq!(
        kinds(&navigation),
        [
            plan(10, 20),
            EventKind::GeometricDetour { edge_id, length_m },
            plan(20, 30),
            plan(30, 30),
            EventKind::Reached { pose: NodeId(33) },
        ]
    );
    assert_eq!(
        navigation.outcome(),
        Some(&Outcome::Reached { pose: NodeId(33) })
    );
    assert!(scene.status_log().is_empty());
}

#[test]
fn a_wall_without_a_gap_forces_a_local_replan_over_the_footbridge() {
    let mut scene = street();
    let mut navigation = start(&mut scene, "GoTo #33", STREET_START);
    localise(&mut scene, &mut navigation, [35.0, 0.0, 1.0]);
    let direct: Vec<_> = navigation.segment().poses.iter().map(|p| p.pose).collect();
    assert_eq!(direct, [NodeId(22), NodeId(23), NodeId(32)]);

    // Across the whole window, 3 m high: nothing goes around it on the ground.
    let across = wall([39.8, -50.0, 0.0], [40.2, 50.0, 3.0]);
    assert_eq!(report(&mut scene, &mut navigation, &across), 1);
    let replanned: Vec<_> = navigation.segment().poses.iter().map(|p| p.pose).collect();
    assert_eq!(replanned, [NodeId(22), NodeId(24), NodeId(23), NodeId(32)]);
    assert_eq!(scene.status_of(EdgeId(2)), Some(TraversalStatus::Blocked));
    assert_eq!(
        scene.status_of(EdgeId(9)),
        Some(TraversalStatus::Traversable)
    );
    let log = scene.status_log();
    assert_eq!(log.len(), 1);
    assert_eq!(log[0].edge_id, EdgeId(2));
    assert!(
        log[0].reason.contains("obstruction at"),
        "{}",
        log[0].reason
    );
    assert!(
        log[0].reason.contains("no geometric detour"),
        "{}",
        log[0].reason
    );

    localise(&mut scene, &mut navigation, [40.0, 0.0, 5.0]);
    localise(&mut scene, &mut navigation, [75.0, 0.0, 1.0]);
    localise(&mut scene, &mut navigation, [85.0, 0.0, 1.0]);
    assert_eq!(
        kinds(&navigation),
        [
            plan(10, 20),
            plan(20, 30),
            EventKind::LocalReplan {
                blocked_edge: EdgeId(2)
            },
            plan(30, 30),
            EventKind::Reached { pose: NodeId(33) },
        ]
    );
    // A local replan re-plans only the segment it is on: the crossings of building-2 ->
    // building-3 (edge 7) and building-2's level-0 pose graph (edges 2, 3, 4); neither the
    // target graph (edges 8, 9) nor building-3's graphs.
    let local = &navigation.events()[2];
    assert_eq!(local.edges_exposed, 4);
    assert!(local.timing.write_micros <= local.micros);
}

/// The urban case's reports: the north and west streets seen closed first (off the route), then
/// the east street, the route's: each new global route meets a closed street in turn. Answers
/// the events of the last report.
fn close_three_streets(scene: &mut MemoryScene, navigation: &mut Navigation) -> usize {
    let north = wall([-50.0, 14.8, 0.0], [50.0, 15.2, 3.0]);
    let west = wall([-15.2, -50.0, 0.0], [-14.8, 50.0, 3.0]);
    assert_eq!(report(scene, navigation, &north), 0);
    assert_eq!(report(scene, navigation, &west), 0);
    let east = wall([14.8, -50.0, 0.0], [15.2, 50.0, 3.0]);
    report(scene, navigation, &east)
}

/// Down the south street to the goal.
fn drive_south(scene: &mut MemoryScene, navigation: &mut Navigation) {
    let exits: Vec<_> = navigation.segment().poses.iter().map(|p| p.pose).collect();
    assert_eq!(exits, [NodeId(102), NodeId(106), NodeId(142)]);
    localise(scene, navigation, [0.0, -5.0, 1.0]);
    localise(scene, navigation, [0.0, -35.0, 1.0]);
    localise(scene, navigation, [0.0, -45.0, 1.0]);
    localise(scene, navigation, [0.0, -100.0, 1.0]);
}

#[test]
fn the_urban_case_needs_three_global_replans_before_a_way_around_is_found() {
    let mut scene = hub();
    let mut navigation = start(&mut scene, "GoTo #152", HUB_START);
    assert_eq!(close_three_streets(&mut scene, &mut navigation), 3);
    drive_south(&mut scene, &mut navigation);
    assert_eq!(
        kinds(&navigation),
        [
            plan(100, 110),
            global(11),
            global(12),
            global(13),
            plan(140, 150),
            plan(150, 150),
            EventKind::Reached { pose: NodeId(152) },
        ]
    );
    // The exact planner routes on pose edges alone: each global replan marks only the pose
    // edge Blocked (a Target-Target edge Blocked would claim the two targets are cut apart,
    // which other crossings may belie), one write per replan, each its own revision.
    let blocked: Vec<_> = scene.status_log().iter().map(|c| c.edge_id).collect();
    assert_eq!(
        blocked,
        [11, 12, 13].map(EdgeId),
        "one pose edge per street"
    );
    let revisions: Vec<u64> = scene.status_log().iter().map(|c| c.revision).collect();
    assert!(
        revisions.windows(2).all(|pair| pair[0] < pair[1]),
        "{revisions:?}"
    );
    assert!(scene.status_log()[0].reason.contains("obstruction at"));
    for target_edge in [21, 22, 23] {
        assert_eq!(
            scene.status_of(EdgeId(target_edge)),
            Some(TraversalStatus::Traversable)
        );
    }
}

#[test]
fn the_paper_walk_blocks_the_target_target_edge_with_the_pose_edge() {
    let mut scene = hub();
    let mut navigation = start_with(PlannerKind::Paper, &mut scene, "GoTo #152", HUB_START);
    assert_eq!(close_three_streets(&mut scene, &mut navigation), 3);
    drive_south(&mut scene, &mut navigation);
    assert_eq!(
        kinds(&navigation),
        [
            plan(100, 110),
            paper_global(11, 21),
            paper_global(12, 22),
            paper_global(13, 23),
            plan(140, 150),
            plan(150, 150),
            EventKind::Reached { pose: NodeId(152) },
        ]
    );
    let blocked: Vec<_> = scene.status_log().iter().map(|c| c.edge_id).collect();
    assert_eq!(
        blocked,
        [11, 21, 12, 22, 13, 23].map(EdgeId),
        "pose edge, then its Target-Target edge, per street"
    );
    // One write per global replan: each street's two edges share one revision, and each
    // street has its own.
    let revisions: Vec<u64> = scene.status_log().iter().map(|c| c.revision).collect();
    assert_eq!(revisions.len(), 6);
    for pair in revisions.chunks(2) {
        assert_eq!(pair[0], pair[1], "{revisions:?}");
    }
    assert!(
        revisions[1] < revisions[2] && revisions[3] < revisions[4],
        "{revisions:?}"
    );
    assert!(scene.status_log()[0].reason.contains("obstruction at"));
    assert!(
        scene.status_log()[1]
            .reason
            .contains("local layers have no way around")
    );
}

#[test]
fn a_goal_sealed_off_is_unreachable_with_the_blocked_edges() {
    let mut scene = street();
    let mut navigation = start(&mut scene, "GoTo #33", STREET_START);
    localise(&mut scene, &mut navigation, [35.0, 0.0, 1.0]);
    // The only street into building-3, closed across its whole width.
    let closed = wall([59.8, -50.0, 0.0], [60.2, 50.0, 6.0]);
    assert_eq!(report(&mut scene, &mut navigation, &closed), 1);
    let Some(Outcome::Unreachable {
        blocked_edges,
        reason,
    }) = navigation.outcome().cloned()
    else {
        panic!("expected unreachable: {:?}", kinds(&navigation));
    };
    // The pose edge alone: the exact planner does not mark the Target-Target edge 9 Blocked.
    assert_eq!(blocked_edges, [EdgeId(7)]);
    assert!(reason.contains("no path"), "{reason}");
    assert_eq!(
        kinds(&navigation),
        [
            plan(10, 20),
            plan(20, 30),
            EventKind::Unreachable {
                blocked_edges: vec![EdgeId(7)],
                reason,
            },
        ]
    );
    // The session has ended.
    let error = navigation
        .robot_localised(&mut scene, [45.0, 0.0, 1.0, 0.0])
        .expect_err("ended");
    assert!(error.to_string().contains("unreachable"), "{error}");
}

#[test]
fn a_cleared_obstruction_makes_its_edges_usable_again() {
    let mut scene = hub();
    let mut navigation = start(&mut scene, "GoTo #152", HUB_START);
    let east_min = [14.8, -50.0, 0.0];
    let east_max = [15.2, 50.0, 3.0];
    assert_eq!(
        report(&mut scene, &mut navigation, &wall(east_min, east_max)),
        1
    );
    // The exact planner's global replan marks the pose edge alone Blocked.
    assert_eq!(kinds(&navigation)[1], global(11));
    assert_eq!(navigation.blocked_edges(), [EdgeId(11)]);

    // The truck leaves: the crossing is free.
    let cleared = navigation
        .report_clear(&mut scene, east_min, east_max)
        .expect("clear");
    assert_eq!(cleared, [EdgeId(11)]);
    assert_eq!(
        scene.status_of(EdgeId(11)),
        Some(TraversalStatus::Traversable)
    );
    assert_eq!(
        scene.status_of(EdgeId(21)),
        Some(TraversalStatus::Traversable)
    );
    assert!(navigation.blocked_edges().is_empty());
    let last = scene.status_log().last().expect("a log").clone();
    assert_eq!(last.after, TraversalStatus::Traversable);
    assert!(last.reason.contains("gone"), "{}", last.reason);

    // Off its route (back at the centre after a detour of its own): the replan takes the east
    // street again.
    localise(&mut scene, &mut navigation, [0.0, 0.0, 1.0]);
    localise(&mut scene, &mut navigation, [5.0, 0.0, 1.0]);
    let ahead: Vec<_> = navigation
        .remaining_poses()
        .iter()
        .map(|p| p.pose)
        .collect();
    assert_eq!(
        ahead,
        [NodeId(103), NodeId(112)],
        "{:?}",
        kinds(&navigation)
    );
}

#[test]
fn an_explicitly_blocked_edge_is_replanned_around_and_cleared_again() {
    let mut scene = street();
    let mut navigation = start(&mut scene, "GoTo #33", STREET_START);
    localise(&mut scene, &mut navigation, [35.0, 0.0, 1.0]);
    // A door closes on the direct way: no geometry, just the edge.
    assert_eq!(
        report(&mut scene, &mut navigation, &Obstruction::Edge(EdgeId(2))),
        1
    );
    assert_eq!(
        kinds(&navigation)[2],
        EventKind::LocalReplan {
            blocked_edge: EdgeId(2)
        }
    );
    navigation
        .clear_edge(&mut scene, EdgeId(2), "door open again")
        .expect("clear");
    assert_eq!(
        scene.status_of(EdgeId(2)),
        Some(TraversalStatus::Traversable)
    );
    // A new session uses the direct edge again.
    let planner = navigation.into_planner();
    let again = Navigation::start(
        &mut scene,
        planner,
        crate::scenes::config(),
        "GoTo #33",
        [35.0, 0.0, 1.0, 0.0],
    )
    .expect("started");
    let poses: Vec<_> = again.segment().poses.iter().map(|p| p.pose).collect();
    assert_eq!(poses, [NodeId(22), NodeId(23), NodeId(32)]);
}

#[test]
fn the_same_reports_give_the_same_log() {
    let run = || {
        let mut scene = hub();
        let mut navigation = start(&mut scene, "GoTo #152", HUB_START);
        for obstruction in [
            wall([-50.0, 14.8, 0.0], [50.0, 15.2, 3.0]),
            wall([14.8, -50.0, 0.0], [15.2, 50.0, 3.0]),
            wall([-2.0, -21.0, 0.0], [2.0, -19.0, 2.0]),
        ] {
            report(&mut scene, &mut navigation, &obstruction);
        }
        (kinds(&navigation), navigation.waypoints_m())
    };
    assert_eq!(run(), run());
}
