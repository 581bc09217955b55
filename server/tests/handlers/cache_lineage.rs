//! The store's cache (`cache/`: layer snapshots, the planner's pose index parts, the exact
//! planner's overlay) beside records it was not built from: rebuilt, never served. Both ways
//! of issue 15, item 3, as a user would meet them: a records folder restored from a backup while
//! the newer `cache/` stays, and another store's `cache/` put beside the records.

use std::path::Path;

use spade_model::{EdgeId, Layer, Node, NodeId, TraversalStatus};
use spade_proto::v1::{self, planner_server::Planner, scene_graph_server::SceneGraph};
use spade_server::overlay::{load_or_build_overlay, save_overlay};
use spade_server::{Limits, Services};
use spade_sim::{City, CityConfig};
use spade_storage::WriteBatch;
use spade_storage::raw::CACHE_DIR;
use tonic::Request;

use crate::support::{answer, start_of};

/// A store of `city` at `dir`, at revision 1.
fn ingest(dir: &Path, city: &City) {
    let store = spade_migrations::open(dir).expect("a new store");
    let mut batch = WriteBatch::new("lineage");
    for node in &city.nodes {
        batch.upsert_node(node.clone());
    }
    for edge in &city.edges {
        batch.upsert_edge(edge.clone());
    }
    assert_eq!(store.apply(&batch).expect("the city is stored").revision, 1);
}

/// The services over the store at `dir`, as `serve` opens them.
fn open_services(dir: &Path) -> Services {
    let store = spade_migrations::open(dir).expect("the store opens");
    Services::open(store, Limits::default()).expect("the services")
}

/// What a server's stop leaves in the cache: its newest overlay, written out with the rest.
fn stop_as_serve_does(dir: &Path) {
    let store = spade_migrations::open(dir).expect("the store opens");
    let (overlay, _) = load_or_build_overlay(&store).expect("the overlay");
    save_overlay(&store, &overlay);
    store.flush().expect("flushed");
}

/// Copies the folder `from` into `to`, but for `skip` at its top.
fn copy_tree(from: &Path, to: &Path, skip: Option<&str>) {
    std::fs::create_dir_all(to).expect("a folder");
    for entry in std::fs::read_dir(from).expect("a folder") {
        let entry = entry.expect("an entry");
        if skip.is_some_and(|skip| entry.file_name() == skip) {
            continue;
        }
        let target = to.join(entry.file_name());
        if entry.file_type().expect("a type").is_dir() {
            copy_tree(&entry.path(), &target, None);
        } else {
            std::fs::copy(entry.path(), &target).expect("copied");
        }
    }
}

/// Copies a closed store's records (everything but its cache) from `store` to `to`.
fn copy_records(store: &Path, to: &Path) {
    copy_tree(store, to, Some(CACHE_DIR));
}

/// Replaces the records of the closed store at `store` with those at `backup`, leaving its
/// cache where it is.
fn restore_records(backup: &Path, store: &Path) {
    for entry in std::fs::read_dir(store).expect("a folder") {
        let entry = entry.expect("an entry");
        if entry.file_name() == CACHE_DIR {
            continue;
        }
        if entry.file_type().expect("a type").is_dir() {
            std::fs::remove_dir_all(entry.path()).expect("removed");
        } else {
            std::fs::remove_file(entry.path()).expect("removed");
        }
    }
    copy_records(backup, store);
}

/// Puts the cache of the closed store at `from` in place of the one of the closed store at
/// `store`.
fn swap_in_cache(from: &Path, store: &Path) {
    std::fs::remove_dir_all(store.join(CACHE_DIR)).expect("removed");
    copy_tree(&from.join(CACHE_DIR), &store.join(CACHE_DIR), None);
}

/// A plan of `kind` from pose-0 of the transition level of `from` to `goal`.
fn plan_request(city: &City, from: &Node, goal: &str, kind: v1::PlannerKind) -> v1::PlanRequest {
    v1::PlanRequest {
        start: Some(start_of(city, from)),
        goal: goal.to_owned(),
        planner: kind.into(),
        ..v1::PlanRequest::default()
    }
}

/// The route a plan answers, without its timings (every other field is the answer).
async fn route(services: &Services, request: &v1::PlanRequest) -> v1::Route {
    let planned = answer(
        services.planner.plan(Request::new(request.clone())).await,
        "a route",
    );
    v1::Route {
        stats: None,
        ..planned.route.expect("a route")
    }
}

/// The traversable edges a route walks, in order.
fn edges_walked(route: &v1::Route) -> Vec<EdgeId> {
    route
        .segments
        .iter()
        .flat_map(|segment| &segment.poses)
        .filter(|pose| pose.via_edge_id != 0)
        .map(|pose| EdgeId(pose.via_edge_id))
        .collect()
}

/// What `GetEdge` answers for a traversable edge's status.
async fn status(services: &Services, edge_id: EdgeId) -> v1::TraversalStatus {
    let edge = answer(
        services
            .scene_graph
            .get_edge(Request::new(v1::GetEdgeRequest { edge_id: edge_id.0 }))
            .await,
        "the edge",
    );
    match edge.relation {
        Some(v1::edge::Relation::Traversable(traversable)) => traversable.status(),
        other => panic!("edge {edge_id} is not traversable: {other:?}"),
    }
}

/// The two ends' parents of an edge of `city`: equal for an edge inside one level.
fn scope_of(city: &City, edge_id: EdgeId) -> (Option<NodeId>, Option<NodeId>) {
    let edge = city
        .edges
        .iter()
        .find(|edge| edge.id == edge_id)
        .expect("an edge of the city");
    let parent = |node: NodeId| {
        city.nodes
            .iter()
            .find(|candidate| candidate.id == node)
            .and_then(|node| node.parent)
    };
    let (a, b) = (parent(edge.src), parent(edge.dst));
    (a.min(b), a.max(b))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn records_restored_from_a_backup_beside_a_newer_cache_are_planned_on_as_they_are() {
    let folders = tempfile::tempdir().expect("a temporary folder");
    let (dir, backup, reference) = (
        folders.path().join("store"),
        folders.path().join("backup"),
        folders.path().join("reference"),
    );
    let city = City::generate(&CityConfig {
        targets: 6,
        seed: 5,
        extra_edges: 1,
    });
    ingest(&dir, &city);
    let targets: Vec<&Node> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Target)
        .collect();
    let (first, last) = (targets[0], targets[targets.len() - 1]);
    let request = plan_request(
        &city,
        first,
        &format!("GoTo {}", last.name),
        v1::PlannerKind::Spade,
    );

    // The cache warmed at revision 1, then the records backed up.
    let before = route(&open_services(&dir), &request).await;
    stop_as_serve_does(&dir);
    copy_records(&dir, &backup);

    // The newer history: a status write blocks an edge the route uses inside a level (revision
    // 2), and the plan around it fills the cache.
    let blocked_then = *edges_walked(&before)
        .iter()
        .find(|&&edge| {
            let (a, b) = scope_of(&city, edge);
            a.is_some() && a == b
        })
        .expect("the route walks an edge inside a level");
    {
        let store = spade_migrations::open(&dir).expect("the store opens");
        let revision = store
            .set_edge_status(blocked_then, TraversalStatus::Blocked, "newer history")
            .expect("a status write");
        assert_eq!(revision, 2);
    }
    let around = route(&open_services(&dir), &request).await;
    assert!(!edges_walked(&around).contains(&blocked_then));
    stop_as_serve_does(&dir);
    // An edge of the same level the plan around it walks: what the restored history blocks.
    let blocked_now = *edges_walked(&around)
        .iter()
        .find(|&&edge| {
            edge != blocked_then && scope_of(&city, edge) == scope_of(&city, blocked_then)
        })
        .expect("the route around walks another edge of that level");

    // The backup's records restored beside the newer cache, and one write: revision 2 again.
    restore_records(&backup, &dir);
    {
        let store = spade_migrations::open(&dir).expect("the restored store opens");
        let revision = store
            .set_edge_status(blocked_now, TraversalStatus::Blocked, "restored history")
            .expect("a status write");
        assert_eq!(revision, 2, "the revision number is reused");
    }
    copy_records(&dir, &reference);

    let services = open_services(&dir);
    assert_eq!(
        status(&services, blocked_now).await,
        v1::TraversalStatus::Blocked
    );
    assert_eq!(
        status(&services, blocked_then).await,
        v1::TraversalStatus::Traversable
    );
    for kind in [
        v1::PlannerKind::Spade,
        v1::PlannerKind::Paper,
        v1::PlannerKind::Flat,
    ] {
        let request = v1::PlanRequest {
            planner: kind.into(),
            ..request.clone()
        };
        let planned = route(&services, &request).await;
        for edge in edges_walked(&planned) {
            assert_ne!(
                status(&services, edge).await,
                v1::TraversalStatus::Blocked,
                "{kind:?} routes over edge {edge}, which GetEdge reports Blocked"
            );
        }
        // The route of these records planned without any cache.
        let expected = route(&open_services(&reference), &request).await;
        assert_eq!(planned, expected, "{kind:?}");
    }
}

/// Every answer of the questions a user asks of `city`'s map: radius queries around its
/// targets and poses, name lookups of its targets and `other`'s, and plans to each, by every
/// planner. Each is the answer's text, or the refusal's code and message.
async fn answers(services: &Services, city: &City, other: &City) -> Vec<(String, String)> {
    let mut answers = Vec::new();
    let nodes = |city: &City, layer: Layer| -> Vec<Node> {
        city.nodes
            .iter()
            .filter(|node| node.layer() == layer)
            .cloned()
            .collect()
    };
    let targets = nodes(city, Layer::Target);
    let names: Vec<String> = targets
        .iter()
        .chain(&nodes(other, Layer::Target))
        .map(|target| target.name.clone())
        .collect();
    let centres: Vec<[f64; 3]> = targets
        .iter()
        .chain(nodes(city, Layer::Pose).iter().step_by(7))
        .map(|node| node.position)
        .collect();
    for centre in centres {
        let [x, y, z] = centre;
        let request = v1::NodesWithinRadiusRequest {
            center: Some(v1::Vec3 { x, y, z }),
            radius_m: 12.0,
            ..v1::NodesWithinRadiusRequest::default()
        };
        let result = services
            .scene_graph
            .nodes_within_radius(Request::new(request))
            .await;
        answers.push((format!("within 12 m of {centre:?}"), text(result)));
    }
    for name in &names {
        let request = v1::FindByNameRequest {
            parent_id: 0,
            name: name.clone(),
        };
        let result = services
            .scene_graph
            .find_by_name(Request::new(request))
            .await;
        answers.push((format!("find {name}"), text(result)));
    }
    for kind in [
        v1::PlannerKind::Spade,
        v1::PlannerKind::Paper,
        v1::PlannerKind::Flat,
    ] {
        for name in &names {
            let request = plan_request(city, &targets[0], &format!("GoTo {name}"), kind);
            let result = services
                .planner
                .plan(Request::new(request))
                .await
                .map(|planned| {
                    planned.map(|mut planned| {
                        if let Some(route) = &mut planned.route {
                            route.stats = None;
                        }
                        planned
                    })
                });
            answers.push((format!("{kind:?} to {name}"), text(result)));
        }
    }
    answers
}

/// An answer as text: the message, or the refusal's code and message.
fn text<T: std::fmt::Debug>(result: Result<tonic::Response<T>, tonic::Status>) -> String {
    match result {
        Ok(response) => format!("{:?}", response.get_ref()),
        Err(status) => format!("refused {:?}: {}", status.code(), status.message()),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_store_s_cache_beside_the_records_is_never_served() {
    let folders = tempfile::tempdir().expect("a temporary folder");
    let (dir_a, dir_b, reference) = (
        folders.path().join("a"),
        folders.path().join("b"),
        folders.path().join("reference"),
    );
    let city_a = City::generate(&CityConfig {
        targets: 6,
        seed: 21,
        extra_edges: 1,
    });
    let city_b = City::generate(&CityConfig {
        targets: 9,
        seed: 22,
        extra_edges: 1,
    });
    ingest(&dir_a, &city_a);
    ingest(&dir_b, &city_b);
    // Both caches warmed by the same questions, as two servers would have them.
    for (dir, city, other) in [(&dir_a, &city_a, &city_b), (&dir_b, &city_b, &city_a)] {
        answers(&open_services(dir), city, other).await;
        stop_as_serve_does(dir);
    }
    copy_records(&dir_a, &reference);
    let expected = answers(&open_services(&reference), &city_a, &city_b).await;

    swap_in_cache(&dir_b, &dir_a);
    let found = answers(&open_services(&dir_a), &city_a, &city_b).await;
    let wrong: Vec<String> = found
        .iter()
        .zip(&expected)
        .filter(|(found, expected)| found != expected)
        .map(|((question, found), (_, expected))| {
            format!("{question}:\n  answered {found}\n  expected {expected}")
        })
        .collect();
    assert!(
        wrong.is_empty(),
        "{} of {} answers were not A's:\n{}",
        wrong.len(),
        expected.len(),
        wrong.join("\n")
    );
    assert_eq!(found.len(), expected.len());
}
