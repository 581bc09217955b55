//! Wire <-> model conversions. Wire to model is fallible and names the field at fault with its
//! full path from the request (`ops[3].upsert_node.fields`); model to wire always succeeds.
//!
//! Only what the wire cannot express is checked here (a missing `oneof`, an enum value out of
//! range, a field that must be set, the protos' bounds on free text: [`text`]); the model's own
//! rules (finite positions, costs >= 0,
//! relations allowed between layers) are the store's and the planner's to check, so that there is
//! one place each rule lives. What gRPC code a [`WireError`] answers is the server's choice.
//!
//! One module per kind of message: `geometry` (points, poses, boxes), `enums`, `scope`,
//! `nodes`, `edges`, `routes`, `failures` (a plan error as a `PlanFailure`) and `navigation`
//! (events and obstruction reports); their functions are re-exported here.

#[cfg(feature = "model")]
mod edges;
#[cfg(feature = "model")]
mod enums;
#[cfg(feature = "model")]
mod failures;
#[cfg(feature = "model")]
mod geometry;
#[cfg(feature = "model")]
mod navigation;
#[cfg(feature = "model")]
mod nodes;
#[cfg(feature = "model")]
mod routes;
#[cfg(feature = "model")]
mod scope;
pub mod text;

#[cfg(feature = "model")]
pub use edges::{edge_from_wire, edge_to_wire};
#[cfg(feature = "model")]
pub use enums::{
    layer_from_wire, layer_to_wire, mode_from_wire, mode_to_wire, planner_from_wire,
    planner_to_wire, status_from_wire,
};
#[cfg(feature = "model")]
pub use failures::{map_warning_to_wire, plan_failure};
#[cfg(feature = "model")]
pub use geometry::{
    aabb_from_wire, point_from_wire, point_to_wire, points_from_wire, required_point,
    robot_pose_from_wire,
};
#[cfg(feature = "model")]
pub use navigation::{event_to_wire, obstruction_from_wire};
#[cfg(feature = "model")]
pub use nodes::{node_from_wire, node_to_wire};
#[cfg(feature = "model")]
pub use routes::{global_route_to_wire, route_pose_to_wire, route_to_wire, segment_to_wire};
#[cfg(feature = "model")]
pub use scope::{optional_id, scope_from_wire, scope_to_wire};
pub use text::{MAX_TEXT_BYTES, bounded, reason_from_wire, session_from_wire, shown};

/// A wire message that does not convert: the field's path and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {kind}")]
pub struct WireError {
    /// The field's path from the request message (`start.position`, `ops[2].upsert_edge`).
    pub field: String,
    /// What is wrong with it.
    pub kind: WireErrorKind,
}

/// What is wrong with a field of a wire message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireErrorKind {
    /// A required field (or enum value other than UNSPECIFIED) is not set.
    #[error("required")]
    Missing,
    /// A `oneof` none of whose fields is set.
    #[error("required: one of {options}")]
    MissingOneOf {
        /// The fields of the `oneof`, comma-separated.
        options: &'static str,
    },
    /// A field required by the value of another (`custom` when the kind is CUSTOM).
    #[error("required when {condition}")]
    RequiredWhen {
        /// When it is required.
        condition: &'static str,
    },
    /// A field that only the value of another allows (`custom` unless the kind is CUSTOM).
    #[error("must be empty unless {condition}")]
    AllowedOnlyWhen {
        /// When it may be set.
        condition: &'static str,
    },
    /// A text longer than the protos allow.
    #[error("{len} bytes, at most {max}")]
    TooLong {
        /// Its length, bytes.
        len: usize,
        /// The most allowed, bytes.
        max: usize,
    },
    /// A coordinate or angle that is NaN or infinite.
    #[error("not finite ({value})")]
    NotFinite {
        /// The value given.
        value: f64,
    },
    /// An enum value that this build does not know.
    #[error("unknown value {value}")]
    UnknownValue {
        /// The value given.
        value: i32,
    },
    /// An id that must name something is 0.
    #[error("must be > 0")]
    ZeroId,
    /// A box whose minimum corner is greater than its maximum along one axis.
    #[error("greater than max.{axis} ({min} > {max})")]
    InvertedBox {
        /// `x`, `y` or `z`.
        axis: &'static str,
        /// The minimum corner's coordinate.
        min: f64,
        /// The maximum corner's coordinate.
        max: f64,
    },
}

/// The result of a conversion.
pub type WireResult<T> = Result<T, WireError>;

impl WireError {
    /// The error of `field`.
    pub fn new(field: impl Into<String>, kind: WireErrorKind) -> WireError {
        WireError {
            field: field.into(),
            kind,
        }
    }

    /// A required field (or `oneof`) that is not set.
    pub fn missing(field: impl Into<String>) -> WireError {
        WireError::new(field, WireErrorKind::Missing)
    }
}

/// `path.field` (or `field` at the root).
pub fn join(path: &str, field: &str) -> String {
    if path.is_empty() {
        field.to_owned()
    } else {
        format!("{path}.{field}")
    }
}

/// The value of a required message field.
#[cfg(feature = "model")]
fn required<'a, T>(value: &'a Option<T>, path: &str, field: &str) -> WireResult<&'a T> {
    value
        .as_ref()
        .ok_or_else(|| WireError::missing(join(path, field)))
}

/// `value`, if it is finite.
#[cfg(feature = "model")]
fn finite(value: f64, path: &str) -> WireResult<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(WireError::new(path, WireErrorKind::NotFinite { value }))
    }
}

/// An enum field's value, by its generated `TryFrom<i32>`; UNSPECIFIED (0) is the caller's to
/// refuse or default.
#[cfg(feature = "model")]
fn enum_value<E: TryFrom<i32>>(value: i32, path: &str) -> WireResult<E> {
    E::try_from(value).map_err(|_| WireError::new(path, WireErrorKind::UnknownValue { value }))
}
