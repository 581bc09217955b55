//! The crate's error type.

use spade_geometry::GeometryError;
use spade_model::EdgeId;
use spade_planner::PlanError;

/// What a navigation session refuses or fails at. No way to the goal is not an error: it is
/// the session's [`Outcome::Unreachable`](crate::Outcome) with the edges found blocked.
#[derive(Debug, thiserror::Error)]
pub enum NavigationError {
    /// Planning failed for another reason than no path (a goal that does not resolve, a robot
    /// too far from the map, a scene that cannot be read).
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// An obstruction report or a robot pose the occupancy map refuses (not finite, inverted,
    /// too large), or a robot shape the detour search refuses.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// The status write of an edge failed. The writer's error is the source.
    #[error("writing the status of edge {edge_id} failed")]
    Write {
        /// The edge.
        edge_id: EdgeId,
        /// The writer's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A status write was committed (every read saw it, the route given after it included) but
    /// the flush meant to make it durable failed: a restart may lose it. The writer's error is
    /// the source.
    #[error(
        "the status write of revision {revision} (edge {edge_id}) was committed but not made durable"
    )]
    NotDurable {
        /// The revision the write created.
        revision: u64,
        /// The first edge it wrote.
        edge_id: EdgeId,
        /// The writer's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The session has ended (reached or unreachable): start a new one for a new goal.
    #[error("the navigation session has ended: {outcome}")]
    Ended {
        /// `reached` or `unreachable`.
        outcome: &'static str,
    },
    /// A route the planner returned contradicts itself (a pose reached without an edge).
    #[error("inconsistent route: {reason}")]
    Inconsistent {
        /// What is wrong.
        reason: String,
    },
}

/// The crate's result type.
pub type Result<T, E = NavigationError> = std::result::Result<T, E>;
