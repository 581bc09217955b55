use std::collections::HashSet;

use prost::Message;
use spade_planner::MemoryScene;

use super::queries::{GOALS, STARTS, distinct_queries};
use super::*;

fn city(targets: usize) -> City {
    City::generate(&CityConfig {
        targets,
        seed: 7,
        extra_edges: EXTRA_EDGES,
    })
}

#[test]
fn a_bare_reply_is_as_long_as_asked_but_where_no_payload_encodes_to_it() {
    for bytes in [0, 3, 129, 131, 2_000, 16_386, 16_388, 100_000] {
        assert_eq!(bare::reply_of_len(bytes).encoded_len(), bytes, "{bytes}");
        assert_eq!(bare::request_of_len(bytes).encoded_len(), bytes, "{bytes}");
    }
    // A payload of 127 bytes encodes to 129, one of 128 to 131.
    assert_eq!(bare::reply_of_len(130).encoded_len(), 129);
    assert_eq!(bare::reply_of_len(16_387).encoded_len(), 16_386);
}

#[test]
fn a_query_comes_back_only_after_every_other_and_consecutive_goals_differ() {
    let queries = distinct_queries(&city(60)).expect("queries");
    assert_eq!(queries.len(), STARTS * GOALS);
    let pairs: HashSet<_> = queries
        .iter()
        .map(|query| (query.start.map(f64::to_bits), query.goal.clone()))
        .collect();
    assert_eq!(pairs.len(), queries.len(), "distinct");
    for pair in queries.windows(2) {
        assert_ne!(pair[0].goal, pair[1].goal);
    }
    let count = queries.len();
    for clients in CLIENTS {
        let stream: Vec<usize> = (0..4 * count / clients)
            .flat_map(|request| {
                (0..clients).map(move |client| asked(client, request, clients, count))
            })
            .collect();
        for window in stream.windows(count) {
            let distinct: HashSet<_> = window.iter().collect();
            assert_eq!(distinct.len(), count, "{clients} clients");
        }
    }
}

#[test]
fn a_repeated_plan_reuses_its_route_and_forgetting_makes_it_search() {
    let city = city(60);
    let query = distinct_queries(&city)
        .expect("queries")
        .into_iter()
        .next()
        .expect("a query");
    let scene = MemoryScene::new(city.nodes, city.edges).expect("a valid city");
    let index = Arc::new(PoseIndex::build(&scene).expect("an index"));
    let mut planner = Planner::with_index(&scene, index, PlannerKind::Spade).expect("a planner");
    let options = PlanOptions::default();
    let settled = |planner: &mut Planner| {
        planner
            .plan(&scene, query.start, &query.goal, &options)
            .expect("a route")
            .touched()
            .nodes_settled
    };
    let searched = settled(&mut planner);
    assert!(
        settled(&mut planner) < searched,
        "the second plan reuses the first"
    );
    planner.forget_last_route();
    assert_eq!(
        settled(&mut planner),
        searched,
        "after forgetting, a search again"
    );
}

#[test]
fn a_quick_run_reports_the_added_time_against_a_bare_call_of_the_same_bytes() {
    let work = tempfile::tempdir().expect("a temporary folder");
    let sizes = Sizes {
        targets: vec![40],
        requests_one_client: 8,
        requests_per_client: 2,
    };
    let config = CityConfig {
        targets: 40,
        seed: 7,
        extra_edges: EXTRA_EDGES,
    };
    let rows = bench_city(&config, &sizes, work.path()).expect("the suite runs");
    assert_eq!(rows.len(), CLIENTS.len());
    for row in &rows {
        assert!(
            row.queries > GOALS && row.queries <= STARTS * GOALS,
            "{row:?}"
        );
        // One client's queries are all different: each is searched. Several clients send the
        // same queries at once, and a server planner may answer one with the route it just
        // planned for another client (the same query): that reuse is counted, and stays rare
        // enough that the row still times searches (under half of the requests' plans).
        if row.clients == 1 {
            assert_eq!(
                row.grpc_plans_reused, 0,
                "every gRPC plan searched: {row:?}"
            );
        } else {
            assert!(row.grpc_plans_reused * 2 < row.requests, "{row:?}");
        }
        assert_eq!(row.in_process_plans_reused, 0, "{row:?}");
        assert_eq!(row.added_p50_us, row.overhead_p50_us);
        assert!(row.response_bytes_p50 > row.route_bytes_p50, "{row:?}");
        assert!(row.request_bytes_p50 > 0, "{row:?}");
        assert!(
            row.response_bytes_p50 - row.bare_reply_bytes <= 1,
            "the bare reply is a Plan's size: {row:?}"
        );
        if row.clients == 1 {
            assert_eq!(row.requests, 8);
            let bare = row.bare_call_p50_us.expect("bare calls with one client");
            assert!(bare > 0.0, "{row:?}");
            let ratio = row.added_over_bare.expect("a ratio");
            assert_eq!(ratio, row.added_p50_us / bare);
            assert_eq!(row.goal_met, Some(ratio <= ADDED_OVER_BARE_GOAL));
        } else {
            assert_eq!(row.requests, 2 * row.clients);
            assert_eq!(row.bare_call_p50_us, None);
            assert_eq!(row.added_over_bare, None);
            assert_eq!(row.goal_met, None);
        }
    }
}
