//! Navigation events and obstruction reports.

use spade_model as m;
use spade_navigation as nav;

use super::geometry::{aabb_from_wire, points_from_wire};
use super::{WireError, WireErrorKind, WireResult, join};
use crate::v1;

/// A wire navigation event.
pub fn event_to_wire(event: &nav::Event) -> v1::NavigationEvent {
    let mut wire = v1::NavigationEvent {
        step: event.step,
        edges_exposed: event.edges_exposed,
        micros: event.micros,
        pending_revision: event.pending_durable.unwrap_or(0),
        ..v1::NavigationEvent::default()
    };
    let kind = match &event.kind {
        nav::EventKind::Plan {
            from_target,
            to_target,
        } => {
            wire.from_target_id = from_target.0;
            wire.to_target_id = to_target.0;
            v1::EventKind::Plan
        }
        nav::EventKind::GeometricDetour { edge_id, length_m } => {
            wire.pose_edge_id = edge_id.0;
            wire.detour_length_m = *length_m;
            v1::EventKind::GeometricDetour
        }
        nav::EventKind::LocalReplan { blocked_edge } => {
            wire.pose_edge_id = blocked_edge.0;
            v1::EventKind::LocalReplan
        }
        nav::EventKind::GlobalReplan {
            blocked_pose_edge,
            blocked_target_edge,
        } => {
            wire.pose_edge_id = blocked_pose_edge.map_or(0, |edge| edge.0);
            wire.target_edge_id = blocked_target_edge.map_or(0, |edge| edge.0);
            v1::EventKind::GlobalReplan
        }
        nav::EventKind::Reached { .. } => v1::EventKind::Reached,
        nav::EventKind::Unreachable { .. } => v1::EventKind::Unreachable,
    };
    wire.kind = kind.into();
    wire
}

/// An obstruction report.
pub fn obstruction_from_wire(
    report: &v1::ObstructionReport,
    path: &str,
) -> WireResult<nav::Obstruction> {
    let Some(obstruction) = &report.obstruction else {
        return Err(WireError::new(
            path,
            WireErrorKind::MissingOneOf {
                options: "box, points, edge_id",
            },
        ));
    };
    Ok(match obstruction {
        v1::obstruction_report::Obstruction::Box(aabb) => {
            let (min_m, max_m) = aabb_from_wire(&Some(*aabb), &join(path, "box"))?;
            nav::Obstruction::Box { min_m, max_m }
        }
        v1::obstruction_report::Obstruction::Points(cloud) => {
            nav::Obstruction::Points(points_from_wire(cloud, &join(path, "points"))?)
        }
        v1::obstruction_report::Obstruction::EdgeId(edge) => {
            if *edge == 0 {
                return Err(WireError::new(join(path, "edge_id"), WireErrorKind::ZeroId));
            }
            nav::Obstruction::Edge(m::EdgeId(*edge))
        }
    })
}
