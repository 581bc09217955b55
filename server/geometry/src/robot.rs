//! The robot's shape, and the parry queries of it against one voxel.

use nalgebra::{Isometry3, Vector3};
use parry3d_f64::query::ShapeCastOptions;
use parry3d_f64::query::details::{
    cast_shapes_support_map_support_map, contact_support_map_support_map,
};
use parry3d_f64::shape::{Capsule, Cuboid, SupportMap};

use crate::error::{AXES, GeometryError, Result, finite, positive};

/// The robot's shape, centred on each waypoint.
///
/// Both shapes keep the map's axes: the capsule stands upright (z up) and the box does not turn
/// with the robot's heading, so a route's collision check does not depend on yaw. A robot whose
/// box footprint turns should be given as a box around its turning circle, or as a capsule.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum RobotShape {
    /// An upright capsule: `height_m` from the bottom of the lower cap to the top of the upper
    /// one, so at least `2 * radius_m` (equal: a ball).
    Capsule {
        /// Radius, metres.
        radius_m: f64,
        /// Total height, caps included, metres.
        height_m: f64,
    },
    /// A box aligned with the map axes.
    Cuboid {
        /// Half the box's size along x, y and z, metres.
        half_extents_m: [f64; 3],
    },
}

/// The robot as the collision check sees it: a shape and a safety margin.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Robot {
    shape: RobotShape,
    margin_m: f64,
}

impl Robot {
    /// An upright capsule of `radius_m` and total height `height_m`, no margin.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotPositive`] for a non-positive radius or height,
    /// [`GeometryError::OutOfRange`] for a height below twice the radius.
    pub fn capsule(radius_m: f64, height_m: f64) -> Result<Self> {
        at_most(positive(radius_m, || "radius_m".to_owned())?, || {
            "radius_m".to_owned()
        })?;
        at_most(positive(height_m, || "height_m".to_owned())?, || {
            "height_m".to_owned()
        })?;
        if height_m < 2.0 * radius_m {
            return Err(GeometryError::OutOfRange {
                field: "height_m".to_owned(),
                value: height_m,
                reason: "a capsule is at least twice its radius tall",
            });
        }
        Ok(Self {
            shape: RobotShape::Capsule { radius_m, height_m },
            margin_m: 0.0,
        })
    }

    /// A box of `half_extents_m` (x, y, z), aligned with the map axes, no margin.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotPositive`] naming the first non-positive half extent.
    pub fn cuboid(half_extents_m: [f64; 3]) -> Result<Self> {
        for (axis, half) in AXES.iter().zip(half_extents_m) {
            at_most(positive(half, || format!("half_extents_m.{axis}"))?, || {
                format!("half_extents_m.{axis}")
            })?;
        }
        Ok(Self {
            shape: RobotShape::Cuboid { half_extents_m },
            margin_m: 0.0,
        })
    }

    /// The same robot, kept at least `margin_m` from every occupied voxel.
    ///
    /// # Errors
    ///
    /// [`GeometryError::NotFinite`] or [`GeometryError::OutOfRange`] for a NaN or negative
    /// margin.
    pub fn with_margin_m(self, margin_m: f64) -> Result<Self> {
        finite(margin_m, || "margin_m".to_owned())?;
        at_most(margin_m, || "margin_m".to_owned())?;
        if margin_m < 0.0 {
            return Err(GeometryError::OutOfRange {
                field: "margin_m".to_owned(),
                value: margin_m,
                reason: "a margin is zero or positive",
            });
        }
        Ok(Self { margin_m, ..self })
    }

    /// The shape.
    pub fn shape(&self) -> RobotShape {
        self.shape
    }

    /// The safety margin, metres.
    pub fn margin_m(&self) -> f64 {
        self.margin_m
    }

    /// Half the size of the shape's bounding box, metres, margin not included.
    pub fn half_extents_m(&self) -> [f64; 3] {
        match self.shape {
            RobotShape::Capsule { radius_m, height_m } => [radius_m, radius_m, height_m / 2.0],
            RobotShape::Cuboid { half_extents_m } => half_extents_m,
        }
    }

    /// Half the size of the bounding box of the shape grown by the margin, metres.
    pub(crate) fn reach_m(&self) -> [f64; 3] {
        self.half_extents_m().map(|h| h + self.margin_m)
    }

    pub(crate) fn parry(&self) -> ParryShape {
        match self.shape {
            RobotShape::Capsule { radius_m, height_m } => {
                let half_height = (height_m / 2.0 - radius_m).max(0.0);
                ParryShape::Capsule(Capsule::new_z(half_height, radius_m))
            }
            RobotShape::Cuboid { half_extents_m } => {
                ParryShape::Cuboid(Cuboid::new(Vector3::from(half_extents_m)))
            }
        }
    }
}

/// The largest robot dimension or margin, metres: a robot is not a building, and a stencil of
/// voxel offsets must stay small.
pub const MAX_ROBOT_EXTENT_M: f64 = 100.0;

fn at_most(value: f64, field: impl FnOnce() -> String) -> Result<f64> {
    if value > MAX_ROBOT_EXTENT_M {
        return Err(GeometryError::OutOfRange {
            field: field(),
            value,
            reason: "a robot dimension is at most 100 m",
        });
    }
    Ok(value)
}

/// The robot's parry shape.
pub(crate) enum ParryShape {
    Capsule(Capsule),
    Cuboid(Cuboid),
}

/// Where and when the robot first meets a voxel, relative to the robot's start.
#[derive(Copy, Clone, Debug)]
pub(crate) struct VoxelHit {
    /// Fraction of the motion at first contact, in `[0, 1]`.
    pub(crate) fraction: f64,
    /// The contact point on the voxel, relative to the voxel's centre, metres.
    pub(crate) on_voxel_m: [f64; 3],
}

impl ParryShape {
    /// The robot starting at the origin and moving by `motion_m` against the voxel cube of
    /// half edge `half_voxel_m` centred at `voxel_m`: the first time they come within
    /// `margin_m`, if they do. A zero motion tests the start alone.
    pub(crate) fn sweep(
        &self,
        motion_m: [f64; 3],
        voxel_m: [f64; 3],
        half_voxel_m: f64,
        margin_m: f64,
    ) -> Option<VoxelHit> {
        match self {
            ParryShape::Capsule(capsule) => {
                sweep(capsule, motion_m, voxel_m, half_voxel_m, margin_m)
            }
            ParryShape::Cuboid(cuboid) => sweep(cuboid, motion_m, voxel_m, half_voxel_m, margin_m),
        }
    }
}

fn sweep<G: SupportMap>(
    robot: &G,
    motion_m: [f64; 3],
    voxel_m: [f64; 3],
    half_voxel_m: f64,
    margin_m: f64,
) -> Option<VoxelHit> {
    let voxel = Cuboid::new(Vector3::repeat(half_voxel_m));
    let pos12 = Isometry3::translation(voxel_m[0], voxel_m[1], voxel_m[2]);
    let length_sq: f64 = motion_m.iter().map(|m| m * m).sum();
    if length_sq <= 1e-18 {
        // Not moving: GJK's directional distance needs a direction, so ask for a contact.
        let contact = contact_support_map_support_map(&pos12, robot, &voxel, margin_m)?;
        if contact.dist > margin_m {
            return None;
        }
        return Some(VoxelHit {
            fraction: 0.0,
            on_voxel_m: [contact.point2.x, contact.point2.y, contact.point2.z],
        });
    }
    // In the robot's frame the voxel moves by -motion.
    let vel12 = -Vector3::from(motion_m);
    let options = ShapeCastOptions {
        max_time_of_impact: 1.0,
        target_distance: margin_m,
        stop_at_penetration: true,
        compute_impact_geometry_on_penetration: true,
    };
    let hit = cast_shapes_support_map_support_map(&pos12, &vel12, robot, &voxel, options)?;
    Some(VoxelHit {
        fraction: hit.time_of_impact.clamp(0.0, 1.0),
        on_voxel_m: [hit.witness2.x, hit.witness2.y, hit.witness2.z],
    })
}
