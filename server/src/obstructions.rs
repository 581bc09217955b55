//! `spade.v1.Obstructions`: edge statuses and obstacles reported outside a navigation.
//!
//! An obstacle is checked against the straight stretches of the traversable pose edges near it
//! (the poses within the obstacle's half diagonal plus `max_pose_edge_m`), each swept by an
//! upright capsule of the given radius through the local occupancy map of `spade-geometry`; the
//! edges it meets are written Blocked in one batch, one revision, with the reason.

use std::collections::BTreeSet;
use std::sync::Arc;

use prost::Message;
use spade_geometry::{MapConfig, OccupancyMap, Robot};
use spade_model::read::StatusWrite;
use spade_model::{EdgeId, Layer, Relation, TraversalStatus};
use spade_proto::convert::{aabb_from_wire, points_from_wire, reason_from_wire, status_from_wire};
use spade_proto::v1::{
    self, obstructions_server::Obstructions, report_obstacle_request::Obstacle as ReportedObstacle,
};
use spade_storage::{STATUS_SESSION, WriteBatch};
use tonic::{Request, Response, Status};

use crate::blocking;
use crate::deadline::Deadline;
use crate::error::{InRequest, RpcError};
use crate::scene_graph::radius_results_within;
use crate::state::State;

const DEFAULT_RADIUS_M: f64 = 0.3;
const RESOLUTION_M: f64 = 0.2;

/// `spade.v1.Obstructions` over one server's state.
pub struct ObstructionsService {
    state: Arc<State>,
}

impl ObstructionsService {
    pub(crate) fn new(state: Arc<State>) -> ObstructionsService {
        ObstructionsService { state }
    }
}

/// What the obstacle is, in the map frame.
enum Shape {
    Box([f64; 3], [f64; 3]),
    Points(Vec<[f64; 3]>),
}

/// A shape and where in the request it is: the message and field its errors name.
struct Obstacle {
    shape: Shape,
    message: &'static str,
    field: &'static str,
}

impl Shape {
    fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        match self {
            Shape::Box(min, max) => (*min, *max),
            Shape::Points(points) => points_bounds(points),
        }
    }
}

/// How far from its centre the robot can meet a voxel, metres.
fn reach_m(robot: &Robot) -> f64 {
    robot
        .half_extents_m()
        .iter()
        .fold(0.0_f64, |a, b| a.max(*b))
        + RESOLUTION_M
}

/// Whether a robot of `reach_m` swept along `stretch` may meet a voxel of the box `[min, max]`:
/// their boxes overlap, the box grown by a voxel for the voxels its faces cut.
fn may_meet(stretch: [[f64; 3]; 2], (min, max): ([f64; 3], [f64; 3]), reach_m: f64) -> bool {
    let [from, to] = stretch;
    let grow = reach_m + RESOLUTION_M;
    (0..3).all(|axis| {
        from[axis].min(to[axis]) - grow <= max[axis] && from[axis].max(to[axis]) + grow >= min[axis]
    })
}

fn robot(radius_m: f64, message: &'static str) -> Result<Robot, RpcError> {
    let radius_m = if radius_m == 0.0 {
        DEFAULT_RADIUS_M
    } else {
        radius_m
    };
    Robot::capsule(radius_m, (2.0 * radius_m).max(1.2)).map_err(|source| RpcError::Geometry {
        message,
        field: "robot_radius_m",
        source,
    })
}

/// The smallest box holding `points` (an inverted one for none).
pub(crate) fn points_bounds(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    for point in points {
        for axis in 0..3 {
            min[axis] = min[axis].min(point[axis]);
            max[axis] = max[axis].max(point[axis]);
        }
    }
    (min, max)
}

/// The first axis along which the box `(min, max)` is longer than `limit_m`, with its extent.
fn longer_than((min, max): ([f64; 3], [f64; 3]), limit_m: f64) -> Option<(&'static str, f64)> {
    ["x", "y", "z"]
        .into_iter()
        .enumerate()
        .map(|(axis, name)| (name, max[axis] - min[axis]))
        .find(|(_, extent_m)| *extent_m > limit_m)
}

/// The voxels a check of the box `(min, max)` for `robot` may read: those of the box grown on
/// every side by the robot's reach. Finite and at most a few thousand a side once the extent
/// is within [`Limits::max_obstacle_extent_m`](crate::Limits) and the robot valid.
fn voxels_touched((min, max): ([f64; 3], [f64; 3]), robot: &Robot) -> u64 {
    let reach = reach_m(robot);
    (0..3)
        .map(|axis| ((max[axis] - min[axis] + 2.0 * reach) / RESOLUTION_M).ceil() as u64 + 1)
        .fold(1_u64, u64::saturating_mul)
}

/// Why a navigation's obstruction or cleared region of `bounds` may not be checked for its
/// `robot` within `limits`, naming the limit; `None` when it may. The same bounds as a
/// `ReportObstacle` or a `ClearRegion` of that box and robot.
pub(crate) fn over_cost(
    bounds: ([f64; 3], [f64; 3]),
    robot: &Robot,
    limits: &crate::Limits,
) -> Option<String> {
    if let Some((axis, extent_m)) = longer_than(bounds, limits.max_obstacle_extent_m) {
        return Some(format!(
            "{extent_m} m along {axis}, more than this server's limits.max_obstacle_extent_m of {} m",
            limits.max_obstacle_extent_m
        ));
    }
    let voxels = voxels_touched(bounds, robot);
    (voxels > limits.max_obstacle_voxels).then(|| {
        format!(
            "{voxels} voxels of {RESOLUTION_M} m within the robot's reach of {} m, more than this \
             server's limits.max_obstacle_voxels of {}",
            reach_m(robot),
            limits.max_obstacle_voxels
        )
    })
}

impl Obstacle {
    /// The obstacle, unless it is larger than `limit_m` along an axis.
    fn within(self, limit_m: f64) -> Result<Obstacle, RpcError> {
        match longer_than(self.shape.bounds(), limit_m) {
            Some((axis, extent_m)) => Err(RpcError::ObstacleTooLarge {
                message: self.message,
                field: self.field,
                axis,
                extent_m,
                limit_m,
            }),
            None => Ok(self),
        }
    }

    /// The obstacle, unless checking it for `robot` would touch more than `limit` voxels: those
    /// of its bounds grown on every side by the robot's reach, which the collision checks of
    /// the edges near it may read.
    fn touching_at_most(self, robot: &Robot, limit: u64) -> Result<Obstacle, RpcError> {
        let voxels = voxels_touched(self.shape.bounds(), robot);
        let reach = reach_m(robot);
        if voxels > limit {
            return Err(RpcError::OverLimit {
                message: self.message,
                field: self.field,
                cost: format!(
                    "{voxels} voxels of {RESOLUTION_M} m within the robot's reach of {reach} m"
                ),
                limit: "max_obstacle_voxels",
                value: limit,
            });
        }
        Ok(self)
    }

    /// What the geometric layer refused of it.
    fn refused(&self, source: spade_geometry::GeometryError) -> RpcError {
        RpcError::Geometry {
            message: self.message,
            field: self.field,
            source,
        }
    }
}

/// The traversable pose edges near `shape` whose stretch the robot, swept along it, would
/// collide with the shape; of status `wanted` only. Stops at the deadline.
fn edges_meeting(
    state: &State,
    obstacle: &Obstacle,
    robot: &Robot,
    deadline: Deadline,
    wanted: impl Fn(&TraversalStatus) -> bool,
) -> Result<Vec<spade_model::Edge>, RpcError> {
    let (min, max) = obstacle.shape.bounds();
    let centre = [0, 1, 2].map(|axis| 0.5 * (min[axis] + max[axis]));
    let half = [0, 1, 2].map(|axis| 0.5 * (max[axis] - min[axis]));
    let reach = reach_m(robot);
    let config = MapConfig {
        resolution_m: RESOLUTION_M,
        half_extents_m: half.map(|half| half + reach + 1.0),
        ..MapConfig::default()
    };
    let refused = |error| obstacle.refused(error);
    let mut map = OccupancyMap::new(config, centre).map_err(refused)?;
    match &obstacle.shape {
        Shape::Box(min, max) => map.insert_box(*min, *max).map_err(refused)?,
        Shape::Points(points) => map.insert_points(points).map_err(refused)?,
    };
    let index = state.index()?;
    let half_diagonal = half.iter().map(|half| half * half).sum::<f64>().sqrt();
    let radius = half_diagonal + state.limits.max_pose_edge_m;
    let most = state.limits.max_radius_results;
    let poses = index.nodes_within(centre, radius, Some(Layer::Pose), most.saturating_add(1));
    radius_results_within((obstacle.message, obstacle.field), poses.len(), most)?;
    let mut seen = BTreeSet::new();
    let mut meeting = Vec::new();
    for (pose, _) in poses {
        deadline.check_write(obstacle.message)?;
        for edge_id in state.store.edges_of(pose)? {
            if !seen.insert(edge_id) {
                continue;
            }
            let Some(edge) = state.store.edge(edge_id)? else {
                continue;
            };
            let Relation::Traversable { status, .. } = &edge.relation else {
                continue;
            };
            let ends = (index.pose(edge.src), index.pose(edge.dst));
            let (Some(src), Some(dst)) = ends else {
                continue;
            };
            // The map holds only the obstacle: a stretch whose swept box stays clear of it
            // needs no check (most edges near a large obstacle, and the costliest to check
            // for a large robot).
            if !wanted(status) || !may_meet([src.position, dst.position], (min, max), reach) {
                continue;
            }
            let check = map
                .check_route(robot, &[src.position, dst.position])
                .map_err(refused)?;
            if !check.is_free() {
                meeting.push(edge);
            }
        }
    }
    Ok(meeting)
}

/// Writes `status` on every edge in one batch, unless the deadline passes first; answers the
/// revision and the ids, sorted.
fn write_statuses(
    state: &State,
    edges: Vec<spade_model::Edge>,
    status_to: TraversalStatus,
    reason: &str,
    (deadline, message): (Deadline, &'static str),
) -> Result<v1::StatusChange, RpcError> {
    let mut batch = WriteBatch::new(STATUS_SESSION).with_reason(reason);
    let mut ids: Vec<EdgeId> = Vec::new();
    for mut edge in edges {
        if let Relation::Traversable { status, .. } = &mut edge.relation {
            *status = status_to;
        }
        ids.push(edge.id);
        batch.upsert_edge(edge);
    }
    ids.sort_unstable();
    let commit = state
        .store
        .apply_before(&batch, deadline.at)?
        .ok_or_else(|| deadline.write_timeout(message))?;
    Ok(v1::StatusChange {
        revision: commit.revision,
        edge_ids: ids.into_iter().map(|edge| edge.0).collect(),
    })
}

/// The obstacle of a report: a box, or a cloud of at most `max_points` points.
fn obstacle_from_wire(
    obstacle: &Option<ReportedObstacle>,
    max_points: usize,
) -> Result<Obstacle, RpcError> {
    const MESSAGE: &str = "ReportObstacleRequest";
    let (shape, field) = match obstacle {
        None => {
            return Err(RpcError::invalid(
                MESSAGE,
                "obstacle",
                "required: box or points",
            ));
        }
        Some(ReportedObstacle::Box(aabb)) => {
            let (min, max) = aabb_from_wire(&Some(*aabb), "box").in_request(MESSAGE)?;
            (Shape::Box(min, max), "box")
        }
        Some(ReportedObstacle::Points(cloud)) => {
            if cloud.points.len() > max_points {
                return Err(RpcError::TooManyPoints {
                    message: MESSAGE,
                    field: "points",
                    count: cloud.points.len(),
                    limit: max_points,
                });
            }
            if cloud.points.is_empty() {
                return Err(RpcError::invalid(MESSAGE, "points", "no points"));
            }
            let points = points_from_wire(cloud, "points").in_request(MESSAGE)?;
            (Shape::Points(points), "points")
        }
    };
    Ok(Obstacle {
        shape,
        message: MESSAGE,
        field,
    })
}

#[tonic::async_trait]
impl Obstructions for ObstructionsService {
    async fn set_edge_status(
        &self,
        request: Request<v1::SetEdgeStatusRequest>,
    ) -> Result<Response<v1::StatusChange>, Status> {
        const MESSAGE: &str = "SetEdgeStatusRequest";
        let deadline = Deadline::of(&request, self.state.limits.default_timeout_ms);
        let request = request.into_inner();
        let status_to = status_from_wire(request.status, "status", None).in_request(MESSAGE)?;
        reason_from_wire(&request.reason, "reason").in_request(MESSAGE)?;
        let edge_id = EdgeId(request.edge_id);
        let state = self.state.clone();
        let guard = state.write_guard();
        let change = blocking(move || {
            let _guard = guard;
            let before = state.store.revision()?;
            let write = StatusWrite {
                edge_id,
                status: status_to,
                reason: &request.reason,
            };
            let revision = state
                .store
                .set_edge_statuses_before(&[write], deadline.at)?
                .ok_or_else(|| deadline.write_timeout(MESSAGE))?;
            let changed = revision != before;
            Ok(v1::StatusChange {
                revision,
                edge_ids: if changed { vec![edge_id.0] } else { Vec::new() },
            })
        })
        .await?;
        Ok(Response::new(change))
    }

    async fn report_obstacle(
        &self,
        request: Request<v1::ReportObstacleRequest>,
    ) -> Result<Response<v1::StatusChange>, Status> {
        let limits = &self.state.limits;
        let deadline = Deadline::of(&request, limits.default_timeout_ms);
        let bytes = request.get_ref().encoded_len();
        let _held = self
            .state
            .hold_bytes("ReportObstacleRequest", bytes, deadline)
            .await?;
        let request = request.into_inner();
        let obstacle = obstacle_from_wire(&request.obstacle, limits.max_points_per_report)?
            .within(limits.max_obstacle_extent_m)?;
        let robot = robot(request.robot_radius_m, obstacle.message)?;
        let obstacle = obstacle.touching_at_most(&robot, limits.max_obstacle_voxels)?;
        let reason = reason_from_wire(&request.reason, "reason")
            .in_request(obstacle.message)?
            .unwrap_or("obstacle reported")
            .to_owned();
        let state = self.state.clone();
        let guard = state.write_guard();
        let change = blocking(move || {
            let _guard = guard;
            let blocked = |status: &TraversalStatus| *status != TraversalStatus::Blocked;
            let edges = edges_meeting(&state, &obstacle, &robot, deadline, blocked)?;
            let write = (deadline, obstacle.message);
            write_statuses(&state, edges, TraversalStatus::Blocked, &reason, write)
        })
        .await?;
        Ok(Response::new(change))
    }

    async fn clear_region(
        &self,
        request: Request<v1::ClearRegionRequest>,
    ) -> Result<Response<v1::StatusChange>, Status> {
        const MESSAGE: &str = "ClearRegionRequest";
        let limits = &self.state.limits;
        let deadline = Deadline::of(&request, limits.default_timeout_ms);
        let request = request.into_inner();
        let (min, max) = aabb_from_wire(&request.region, "region").in_request(MESSAGE)?;
        let region = Obstacle {
            shape: Shape::Box(min, max),
            message: MESSAGE,
            field: "region",
        }
        .within(limits.max_obstacle_extent_m)?;
        let robot = robot(request.robot_radius_m, MESSAGE)?;
        let region = region.touching_at_most(&robot, limits.max_obstacle_voxels)?;
        let reason = reason_from_wire(&request.reason, "reason")
            .in_request(MESSAGE)?
            .unwrap_or("region reported free")
            .to_owned();
        let state = self.state.clone();
        let guard = state.write_guard();
        let change = blocking(move || {
            let _guard = guard;
            let cleared = |status: &TraversalStatus| *status == TraversalStatus::Blocked;
            let edges = edges_meeting(&state, &region, &robot, deadline, cleared)?;
            let write = (deadline, MESSAGE);
            write_statuses(&state, edges, TraversalStatus::Traversable, &reason, write)
        })
        .await?;
        Ok(Response::new(change))
    }
}
