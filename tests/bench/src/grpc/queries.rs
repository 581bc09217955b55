//! The gRPC suite's queries: many distinct cross-city plans, none of which the exact planner
//! could answer from the route of another.
//!
//! The exact planner answers a plan from a pose of its last route to the same goal with the
//! rest of that route, without searching. The suite times searches: in-process each timed plan
//! follows `Planner::forget_last_route`, but a server's planners cannot be told to forget, so
//! the requests cycle through [`STARTS`] x [`GOALS`] distinct queries in an order in which a
//! planner's last route is practically never the next request's ([`asked`]), and
//! [`off_each_others_routes`] drops a query whose start lies on another's route to the same
//! goal, which would be such a rest.

use std::collections::{HashMap, HashSet};

use anyhow::{Result, ensure};
use spade_model::{Layer, Node, NodeId};
use spade_planner::Route;
use spade_sim::City;

use crate::planner::Query;

/// Start targets of the queries: the south-west-most of the city.
pub const STARTS: usize = 4;

/// Goal targets of the queries: the north-east-most of the city. As many as the most clients
/// measured, so that the requests in flight at once ask distinct goals ([`asked`]).
pub const GOALS: usize = 16;

/// The query that request `request` of client `client` of `clients` asks, of `queries`: the
/// clients together ask `clients` consecutive queries per round, so a query comes back only
/// after every other one has been asked (a planner's last route is then from a recent round,
/// another query), and the consecutive requests of one client ask distinct goals.
pub fn asked(client: usize, request: usize, clients: usize, queries: usize) -> usize {
    (request * clients + client) % queries.max(1)
}

/// A query from each of the [`STARTS`] south-west-most targets (the first pose of its level
/// `level-0`, else its first pose, by id) to each of the [`GOALS`] north-east-most targets, in
/// the order start by start, goal by goal: query `q` goes to goal `q % GOALS`, so consecutive
/// queries never share a goal. A start target without a pose gives no queries.
///
/// # Errors
/// If the city has fewer than [`STARTS`] + [`GOALS`] targets.
pub fn distinct_queries(city: &City) -> Result<Vec<Query>> {
    let mut targets: Vec<&Node> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Target)
        .collect();
    ensure!(
        targets.len() >= STARTS + GOALS,
        "the gRPC suite needs {} targets, the city has {}",
        STARTS + GOALS,
        targets.len()
    );
    targets.sort_by(|a, b| {
        let key = |node: &Node| node.position[0] + node.position[1];
        key(a).total_cmp(&key(b)).then(a.id.cmp(&b.id))
    });
    let first_poses = first_poses(city);
    let goals = &targets[targets.len() - GOALS..];
    let mut queries = Vec::with_capacity(STARTS * GOALS);
    for from in &targets[..STARTS] {
        let Some((_, _, [x, y, z])) = first_poses.get(&from.id) else {
            continue;
        };
        for to in goals {
            queries.push(Query {
                start: [*x, *y, *z, 0.0],
                goal: format!("GoTo {}", to.name),
            });
        }
    }
    Ok(queries)
}

/// Per target, its first pose: (not on `level-0`, pose id, position), the least.
fn first_poses(city: &City) -> HashMap<NodeId, (bool, NodeId, [f64; 3])> {
    let levels: HashMap<NodeId, &Node> = city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Level)
        .map(|node| (node.id, node))
        .collect();
    let mut first: HashMap<NodeId, (bool, NodeId, [f64; 3])> = HashMap::new();
    for pose in city.nodes.iter().filter(|node| node.layer() == Layer::Pose) {
        let Some(level) = pose.parent.and_then(|level| levels.get(&level)) else {
            continue;
        };
        let Some(target) = level.parent else { continue };
        let candidate = (level.name != "level-0", pose.id, pose.position);
        let better = first
            .get(&target)
            .is_none_or(|known| (candidate.0, candidate.1) < (known.0, known.1));
        if better {
            first.insert(target, candidate);
        }
    }
    first
}

/// The queries (with their routes, planned in the same order) whose start pose is on no route
/// of another query to the same goal: a planner whose last route was that one would answer
/// the rest of it without searching.
pub fn off_each_others_routes(queries: Vec<Query>, routes: Vec<Route>) -> Vec<(Query, Route)> {
    let poses: Vec<HashSet<NodeId>> = routes
        .iter()
        .map(|route| route.poses().iter().map(|pose| pose.pose).collect())
        .collect();
    let on_another = |at: usize, query: &Query, route: &Route| {
        queries
            .iter()
            .zip(&poses)
            .enumerate()
            .any(|(other, (other_query, other_poses))| {
                other != at
                    && other_query.goal == query.goal
                    && other_poses.contains(&route.start.pose)
            })
    };
    let kept: Vec<bool> = queries
        .iter()
        .zip(&routes)
        .enumerate()
        .map(|(at, (query, route))| !on_another(at, query, route))
        .collect();
    queries
        .into_iter()
        .zip(routes)
        .zip(kept)
        .filter_map(|(pair, kept)| kept.then_some(pair))
        .collect()
}
