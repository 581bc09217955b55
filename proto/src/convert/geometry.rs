//! Points, robot poses, boxes and point clouds, metres, map frame.

use super::{WireError, WireErrorKind, WireResult, finite, join, required};
use crate::v1;

/// A point, metres; every coordinate must be finite.
pub fn point_from_wire(point: &v1::Vec3, path: &str) -> WireResult<[f64; 3]> {
    Ok([
        finite(point.x, &join(path, "x"))?,
        finite(point.y, &join(path, "y"))?,
        finite(point.z, &join(path, "z"))?,
    ])
}

/// A required point field.
pub fn required_point(point: &Option<v1::Vec3>, path: &str) -> WireResult<[f64; 3]> {
    point_from_wire(required(point, "", path)?, path)
}

/// The position of a node as given: not checked for finiteness here (the store's
/// validation names `position[i]` and refuses the batch as a whole).
pub(super) fn position_from_wire(point: &Option<v1::Vec3>, path: &str) -> WireResult<[f64; 3]> {
    let point = required(point, path, "position")?;
    Ok([point.x, point.y, point.z])
}

/// A wire point.
pub fn point_to_wire(point: [f64; 3]) -> v1::Vec3 {
    let [x, y, z] = point;
    v1::Vec3 { x, y, z }
}

/// A robot pose as the planner takes it: `[x, y, z, yaw]`.
pub fn robot_pose_from_wire(pose: &Option<v1::RobotPose>, path: &str) -> WireResult<[f64; 4]> {
    let pose = required(pose, "", path)?;
    let [x, y, z] = required_point(&pose.position, &join(path, "position"))?;
    let yaw = finite(pose.yaw_rad, &join(path, "yaw_rad"))?;
    Ok([x, y, z, yaw])
}

/// An axis-aligned box: finite corners, min <= max on every axis.
pub fn aabb_from_wire(aabb: &Option<v1::Aabb>, path: &str) -> WireResult<([f64; 3], [f64; 3])> {
    let aabb = required(aabb, "", path)?;
    let min = required_point(&aabb.min, &join(path, "min"))?;
    let max = required_point(&aabb.max, &join(path, "max"))?;
    for (axis, name) in ["x", "y", "z"].iter().enumerate() {
        if min[axis] > max[axis] {
            return Err(WireError::new(
                join(path, &format!("min.{name}")),
                WireErrorKind::InvertedBox {
                    axis: name,
                    min: min[axis],
                    max: max[axis],
                },
            ));
        }
    }
    Ok((min, max))
}

/// A point cloud.
pub fn points_from_wire(cloud: &v1::PointCloud, path: &str) -> WireResult<Vec<[f64; 3]>> {
    cloud
        .points
        .iter()
        .enumerate()
        .map(|(index, point)| point_from_wire(point, &format!("{path}.points[{index}]")))
        .collect()
}
