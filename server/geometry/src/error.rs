//! The crate's error type.

/// What the geometric layer refuses. Every variant names the offending input field the way a
/// caller spells it (`points[3].y`, `max_m.z`, `config.resolution_m`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// A coordinate or length is NaN or infinite.
    #[error("{field}: not finite")]
    NotFinite {
        /// The field, e.g. `points[3].y`.
        field: String,
    },
    /// A length that must be positive is zero or negative.
    #[error("{field}: must be positive, got {value}")]
    NotPositive {
        /// The field, e.g. `config.resolution_m`.
        field: String,
        /// The value given.
        value: f64,
    },
    /// A box whose minimum corner exceeds its maximum along one axis.
    #[error("{field}: box is inverted, min {min_m} > max {max_m} (metres)")]
    InvertedBox {
        /// The maximum corner's coordinate, e.g. `max_m.y`.
        field: String,
        /// The minimum corner's coordinate along that axis, metres.
        min_m: f64,
        /// The maximum corner's coordinate along that axis, metres.
        max_m: f64,
    },
    /// One update or one robot shape would cover more voxels than allowed.
    #[error("{field}: covers {voxels} voxels, more than the limit of {limit}")]
    TooManyVoxels {
        /// The input, e.g. `box` or `robot`.
        field: String,
        /// How many voxels it would cover.
        voxels: u64,
        /// The limit ([`MapConfig::max_voxels_per_update`](crate::MapConfig), or the robot
        /// stencil limit).
        limit: u64,
    },
    /// A value is finite but outside what the map can index or the shape allows.
    #[error("{field}: {value} is out of range: {reason}")]
    OutOfRange {
        /// The field, e.g. `centre_m.x`.
        field: String,
        /// The value given.
        value: f64,
        /// What the range is.
        reason: &'static str,
    },
    /// A route without waypoints.
    #[error("{field}: a route needs at least one waypoint")]
    EmptyRoute {
        /// The route field, `route_m`.
        field: String,
    },
}

/// The crate's result type.
pub type Result<T, E = GeometryError> = std::result::Result<T, E>;

pub(crate) const AXES: [&str; 3] = ["x", "y", "z"];

/// `value`, if it is finite; else [`GeometryError::NotFinite`] naming `field`.
pub(crate) fn finite(value: f64, field: impl FnOnce() -> String) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(GeometryError::NotFinite { field: field() })
    }
}

/// `value`, if it is finite and positive.
pub(crate) fn positive(value: f64, field: impl Fn() -> String) -> Result<f64> {
    let value = finite(value, &field)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(GeometryError::NotPositive {
            field: field(),
            value,
        })
    }
}

/// `point`, if every coordinate is finite; `name` is the field (`centre_m`, `points[3]`).
pub(crate) fn finite_point(point: [f64; 3], name: impl Fn() -> String) -> Result<[f64; 3]> {
    for (axis, value) in AXES.iter().zip(point) {
        finite(value, || format!("{}.{axis}", name()))?;
    }
    Ok(point)
}

/// `(min, max)`, if both are finite and `min <= max` on every axis; fields are named
/// `{prefix}min_m.x` and so on.
pub(crate) fn finite_box(
    min_m: [f64; 3],
    max_m: [f64; 3],
    prefix: &str,
) -> Result<([f64; 3], [f64; 3])> {
    finite_point(min_m, || format!("{prefix}min_m"))?;
    finite_point(max_m, || format!("{prefix}max_m"))?;
    for ((axis, lo), hi) in AXES.iter().zip(min_m).zip(max_m) {
        if lo > hi {
            return Err(GeometryError::InvertedBox {
                field: format!("{prefix}max_m.{axis}"),
                min_m: lo,
                max_m: hi,
            });
        }
    }
    Ok((min_m, max_m))
}
