//! The warnings about a map: levels in pieces, targets and levels without poses, crossings
//! without a Target-Target edge; on the whole map, and on what a change touched.

use spade_model::read::{SceneChanges, SceneRead};
use spade_model::{Edge, EdgeId, NodeId, Relation, Scope};
use spade_planner::{MapWarning, MemoryChange, change_warnings, map_warnings};

use crate::support::{city, irregular_city};

#[test]
fn a_grid_city_has_nothing_to_warn_about() {
    let (_, scene) = city(16, 5, 1);
    assert_eq!(map_warnings(&scene).expect("readable"), []);
}

#[test]
fn an_irregular_city_warns_of_every_kind() {
    let (_, scene) = irregular_city(80, 11, 0);
    let warnings = map_warnings(&scene).expect("readable");
    let count = |kind: fn(&MapWarning) -> bool| warnings.iter().filter(|w| kind(w)).count();
    assert!(
        count(|w| matches!(w, MapWarning::LevelInPieces { .. })) > 0,
        "{warnings:?}"
    );
    assert!(count(|w| matches!(w, MapWarning::LevelWithoutPoses { .. })) > 0);
    assert!(count(|w| matches!(w, MapWarning::TargetWithoutPoses { .. })) > 0);
    assert!(count(|w| matches!(w, MapWarning::CrossingWithoutTargetEdge { .. })) > 0);
    for warning in &warnings {
        if let MapWarning::LevelInPieces { pieces, level, .. } = warning {
            assert!(*pieces >= 2);
            assert!(warning.to_string().contains(&format!("#{level}")));
        }
    }
}

#[test]
fn a_new_crossing_without_a_target_edge_is_warned_of_in_its_change() {
    let (generated, mut scene) = city(4, 2, 0);
    // Targets 1 and the last one are not grid neighbours: join a pose of each directly.
    let pose_of = |target: u64| {
        generated
            .nodes
            .iter()
            .find(|node| {
                node.parent.is_some_and(|level| {
                    generated.nodes[(level.0 - 1) as usize].parent == Some(NodeId(target))
                })
            })
            .map(|node| node.id)
            .expect("a pose")
    };
    let targets = scene.children(Scope::Global).expect("readable");
    let (first, last) = (targets[0], targets[targets.len() - 1]);
    let before = scene.revision();
    let edge = Edge::new(
        EdgeId(generated.edges.len() as u64 + 1),
        pose_of(first.0),
        pose_of(last.0),
        Relation::traversable(60.0),
    );
    scene
        .apply(vec![MemoryChange::PutEdge(edge)])
        .expect("a valid batch");
    let changes: SceneChanges = scene
        .changes_since(before)
        .expect("readable")
        .expect("kept");
    let warnings = change_warnings(&scene, &changes).expect("readable");
    assert_eq!(
        warnings,
        [MapWarning::CrossingWithoutTargetEdge { a: first, b: last }]
    );
    assert!(
        map_warnings(&scene)
            .expect("readable")
            .contains(&warnings[0])
    );
}
