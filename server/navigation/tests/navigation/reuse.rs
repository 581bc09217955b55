//! Mission planning cost: while nothing was written since the last plan, a segment plan after
//! the robot enters the next target is the rest of the previous route, with no search.

use spade_navigation::{Event, EventKind, Navigation, Obstruction};
use spade_planner::{MemoryScene, Step};

use crate::scenes::{STREET_START, start, street};

fn localise(scene: &mut MemoryScene, navigation: &mut Navigation, at: [f64; 3]) {
    navigation
        .robot_localised(scene, [at[0], at[1], at[2], 0.0])
        .expect("localised");
}

/// The overlay searches of an event's plans.
fn overlay_searches(event: &Event) -> usize {
    event
        .plan_steps
        .iter()
        .filter(|step| **step == Step::Overlay)
        .count()
}

fn plans(navigation: &Navigation) -> Vec<&Event> {
    navigation
        .events()
        .iter()
        .filter(|event| matches!(event.kind, EventKind::Plan { .. }))
        .collect()
}

#[test]
fn segment_plans_without_writes_reuse_the_route_and_search_nothing() {
    let mut scene = street();
    let mut navigation = start(&mut scene, "GoTo #33", STREET_START);
    // A car with room beside it: a detour, which writes nothing.
    let car = Obstruction::Box {
        min_m: [19.0, -1.0, 0.0],
        max_m: [21.0, 1.0, 1.8],
    };
    navigation
        .report_obstruction(&mut scene, &car)
        .expect("report");
    for at in [
        [35.0, 0.0, 1.0],
        [45.0, 0.0, 1.0],
        [75.0, 0.0, 1.0],
        [85.0, 0.0, 1.0],
    ] {
        localise(&mut scene, &mut navigation, at);
    }
    assert!(scene.status_log().is_empty());
    let plans = plans(&navigation);
    assert_eq!(plans.len(), 3, "{:?}", navigation.events());
    assert_eq!(overlay_searches(plans[0]), 1, "the first plan searches");
    for plan in &plans[1..] {
        assert_eq!(overlay_searches(plan), 0, "{plan:?}");
        assert!(plan.plan_steps.contains(&Step::Unpack), "{plan:?}");
        assert!(!plan.plan_steps.contains(&Step::Cells), "{plan:?}");
    }
}

#[test]
fn a_segment_plan_after_a_write_searches_again() {
    let mut scene = street();
    let mut navigation = start(&mut scene, "GoTo #33", STREET_START);
    localise(&mut scene, &mut navigation, [35.0, 0.0, 1.0]);
    // A wall with no way around on the ground: the direct pose edge is written Blocked.
    let across = Obstruction::Box {
        min_m: [39.8, -50.0, 0.0],
        max_m: [40.2, 50.0, 3.0],
    };
    navigation
        .report_obstruction(&mut scene, &across)
        .expect("report");
    assert_eq!(scene.status_log().len(), 1);
    localise(&mut scene, &mut navigation, [40.0, 0.0, 5.0]);
    localise(&mut scene, &mut navigation, [75.0, 0.0, 1.0]);
    let plans = plans(&navigation);
    let searches: Vec<usize> = plans.iter().map(|plan| overlay_searches(plan)).collect();
    assert_eq!(
        searches,
        [1, 0, 1],
        "start, into building-2 (reused), into building-3 after the write"
    );
}
