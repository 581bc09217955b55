//! Planned routes: poses, segments, global routes and what the plan touched.

use spade_model as m;
use spade_planner as p;

use super::enums::planner_to_wire;
use super::geometry::point_to_wire;
use crate::v1;

/// A wire route pose.
pub fn route_pose_to_wire(pose: &p::RoutePose) -> v1::RoutePose {
    v1::RoutePose {
        pose_id: pose.pose.0,
        level_id: pose.level.0,
        target_id: pose.target.0,
        position: Some(point_to_wire(pose.position)),
        via_edge_id: pose.via_edge.map_or(0, |edge| edge.0),
        edge_cost_m: pose.edge_cost_m,
    }
}

/// A wire segment.
pub fn segment_to_wire(segment: &p::Segment) -> v1::Segment {
    v1::Segment {
        from_target_id: segment.from_target.0,
        to_target_id: segment.to_target.0,
        level_ids: segment.levels.iter().map(|level| level.0).collect(),
        poses: segment.poses.iter().map(route_pose_to_wire).collect(),
    }
}

/// A wire global route.
pub fn global_route_to_wire(targets: &[m::NodeId], cost_m: f64) -> v1::GlobalRoute {
    v1::GlobalRoute {
        target_ids: targets.iter().map(|target| target.0).collect(),
        cost_m,
    }
}

/// A wire route.
pub fn route_to_wire(route: &p::Route) -> v1::Route {
    let touched = route.touched();
    v1::Route {
        planner: planner_to_wire(route.planner).into(),
        start_pose_id: route.start.pose.0,
        start_level_id: route.start.level.0,
        start_target_id: route.start.target.0,
        terminal_target_id: route.terminal.target.0,
        terminal_level_id: route.terminal.level.0,
        terminal_pose_id: route.terminal.pose.map_or(0, |pose| pose.0),
        global_route: Some(global_route_to_wire(&route.targets, route.global_cost_m)),
        alternatives: route
            .alternatives
            .iter()
            .map(|alternative| global_route_to_wire(&alternative.targets, alternative.cost_m))
            .collect(),
        segments: route.segments.iter().map(segment_to_wire).collect(),
        cost_m: route.cost_m,
        stats: Some(v1::PlanStats {
            graphs_loaded: touched.graphs_loaded,
            nodes_settled: touched.nodes_settled,
            edges_relaxed: touched.edges_relaxed,
            edges_exposed: touched.edges_exposed,
            micros: touched.micros,
        }),
    }
}
