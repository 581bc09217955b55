//! SPADE's navigation session: one goal at a time, the current segment's route, obstruction
//! reports at any time, and the replanning cascade of DESIGN.md step 7.
//!
//! Pure: no I/O, no async. The session owns a [`Planner`](spade_planner::Planner) and the
//! local [`OccupancyMap`](spade_geometry::OccupancyMap); the scene is passed to each call and
//! every status change goes through [`SceneWrite`](spade_model::read::SceneWrite), so on a
//! store each is a versioned write with its reason, made durable beside the route it leads to
//! (below).
//!
//! # The cascade
//!
//! When the current segment's polyline (its poses, detours in place) meets an occupied voxel
//! with the robot's shape:
//!
//! 1. **Geometric detour**: [`find_detour`](spade_geometry::OccupancyMap::find_detour) for the
//!    blocked stretch, inside the window and between the stretch's heights. Found: the detour
//!    replaces the stretch ([`EventKind::GeometricDetour`]); the graph is unchanged.
//! 2. **Local replan**: else only the current segment is replanned into the same next
//!    target, over that segment's local graphs and no global route, with the pose edge
//!    treated as Blocked in memory ([`Planner::plan_segment_avoiding`](spade_planner::Planner::plan_segment_avoiding)).
//!    Found: the pose edge is marked Blocked (the reason names the obstruction) and the new
//!    segment taken ([`EventKind::LocalReplan`]).
//! 3. **Global replan**: else (no local route into that target, or this is the terminal
//!    segment) the pose edge is marked Blocked and the whole route replanned from the robot
//!    ([`EventKind::GlobalReplan`]); only the new route's first segment's local graphs are
//!    unpacked, the later ones as the robot advances. No route: [`EventKind::Unreachable`]
//!    with every edge the session blocked.
//!    * With the exact planner (kind `spade`, the default) the replan is exact from here and
//!      the pose edge is the only write (`blocked_target_edge: None`): the exact planner routes
//!      on pose edges alone, and a Target-Target edge marked Blocked would often be false (the
//!      two targets may still be joined by other crossings, from another piece of a Level-0).
//!      The flat baselines do the same.
//!    * With the paper's walk (kind `paper`), which routes on the target graph, the segment's
//!      Target-Target edge is marked Blocked with the pose edge, in the same write, and the
//!      route replanned on `G_T` from the current target.
//!
//! # Writes and durability
//!
//! Each decision is one versioned write ([`SceneWrite::commit_edge_statuses`](spade_model::read::SceneWrite::commit_edge_statuses),
//! its edges in one batch, each with its reason): the pose edge alone, or for the paper's walk
//! both edges. The write is committed before the robot is given the route it follows from, so
//! every read (the replan's own, other sessions') sees it, and the route is returned as soon as
//! it is planned: the session does not wait for the write to be durable. The event carries the
//! write's revision ([`Event::pending_durable`]); the host takes the pending writes
//! ([`Navigation::take_pending_durable`]) and waits for each ([`PendingDurable::wait`], on a
//! store while its background flush runs beside the robot acting on the route), then tells the
//! robot the revision is durable, or that the flush failed
//! ([`NavigationError::NotDurable`]). A write no route follows from (an edge reported blocked
//! off the route, a clear) is durable before its call returns.
//!
//! Every event says what its plans touched, failed ones included ([`Event::edges_exposed`]),
//! and where its time went ([`EventTiming`]: detour searches, status writes, plans).
//!
//! The new segment is checked again, so one report can cause several repairs (bounded by
//! [`NavigationConfig::max_repairs_per_report`]). [`Navigation::report_clear`] clears voxels
//! and sets the edges whose way is free again Traversable; the next plan uses them.
//!
//! # The session
//!
//! Plans go one segment ahead ([`NavigationConfig::for_robot`] sets
//! [`PlanOptions::eager_segments`](spade_planner::PlanOptions::eager_segments) to 1).
//! [`Navigation::start`] plans the first segment ([`EventKind::Plan`]);
//! [`Navigation::robot_localised`] advances along it, and into the next target plans the
//! next segment (the paper: a segment is done once the robot is localised in the local layers
//! of the next target); at the terminal pose the session ends [`Outcome::Reached`]. While
//! nothing was written since the last plan, the exact planner answers that segment plan with the
//! rest of the route it already found, without a search ([`Event::plan_steps`] shows it).
//!
//! ```
//! use spade_geometry::Robot;
//! use spade_model::{Edge, EdgeId, InspectionStatus, LayerFields, Node, NodeId, Relation};
//! use spade_navigation::{EventKind, Navigation, NavigationConfig, Obstruction, Outcome};
//! use spade_planner::{MemoryScene, Planner, PlannerKind};
//!
//! // One kiosk, one level, three poses along y = 0 joined 3 - 4 - 5.
//! let fields = LayerFields::Target {
//!     inspection: InspectionStatus::Pending,
//!     transition_level: Some(NodeId(2)),
//! };
//! let nodes = vec![
//!     Node::with_fields(NodeId(1), None, "kiosk", "kiosk", [0.0, 0.0, 0.0], fields),
//!     Node::level(NodeId(2), NodeId(1), "level-0", 0, [0.0, 0.0, 0.0]),
//!     Node::pose(NodeId(3), NodeId(2), "pose-0", [0.0, 0.0, 1.0], 0.0),
//!     Node::pose(NodeId(4), NodeId(2), "pose-1", [8.0, 0.0, 1.0], 0.0),
//!     Node::pose(NodeId(5), NodeId(2), "pose-2", [16.0, 0.0, 1.0], 0.0),
//! ];
//! let edge = |id: u64, a: u64, b: u64| {
//!     Edge::new(EdgeId(id), NodeId(a), NodeId(b), Relation::traversable(8.0))
//! };
//! let mut scene = MemoryScene::new(nodes, vec![edge(1, 3, 4), edge(2, 4, 5)])?;
//! let planner = Planner::new(&scene, PlannerKind::Spade)?;
//! let config = NavigationConfig::for_robot(Robot::capsule(0.3, 1.2)?);
//!
//! let start = [0.0, 0.0, 1.0, 0.0];
//! let mut navigation = Navigation::start(&mut scene, planner, config, "GoTo #5", start)?;
//! // A crate on the way, with room to pass it.
//! let crate_box = Obstruction::Box { min_m: [3.0, -0.5, 0.0], max_m: [4.0, 0.5, 2.0] };
//! let events = navigation.report_obstruction(&mut scene, &crate_box)?;
//! assert!(matches!(events[0].kind, EventKind::GeometricDetour { edge_id: EdgeId(1), .. }));
//! navigation.robot_localised(&mut scene, [8.0, 0.0, 1.0, 0.0])?;
//! navigation.robot_localised(&mut scene, [16.0, 0.0, 1.0, 0.0])?;
//! assert_eq!(navigation.outcome(), Some(&Outcome::Reached { pose: NodeId(5) }));
//! let kinds: Vec<_> = navigation.events().iter().map(|event| event.kind.name()).collect();
//! assert_eq!(kinds, ["plan", "geometric-detour", "reached"]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod error;
mod event;
mod session;

pub use error::{NavigationError, Result};
pub use event::{Event, EventKind, EventTiming};
pub use session::{
    BlockedEdge, Navigation, NavigationConfig, Obstruction, Outcome, PendingDurable,
};
