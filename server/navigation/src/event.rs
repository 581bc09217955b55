//! What a navigation session reports: one event per planning or repair decision.

use std::fmt;
use std::time::Instant;

use spade_model::{EdgeId, NodeId};
use spade_planner::Step;

/// What happened.
#[derive(Clone, Debug, PartialEq)]
pub enum EventKind {
    /// A route for a segment was planned: at the start, when the robot entered the next
    /// target, or when it was localised off its route.
    Plan {
        /// The target the segment leaves.
        from_target: NodeId,
        /// The target it enters (equal for the terminal segment).
        to_target: NodeId,
    },
    /// The geometric layer found a way around an obstruction on a pose edge; the graph is
    /// unchanged.
    GeometricDetour {
        /// The pose edge whose stretch is detoured.
        edge_id: EdgeId,
        /// Length of the detour's waypoints, metres.
        length_m: f64,
    },
    /// A pose edge was marked Blocked and the segment replanned inside the local layer graphs,
    /// into the same next target.
    LocalReplan {
        /// The pose edge marked Blocked.
        blocked_edge: EdgeId,
    },
    /// The local layers had no way around: the whole route was replanned from the robot (with
    /// the paper's walk, after the segment's Target-Target edge was marked Blocked, from the
    /// current target on the global layer).
    GlobalReplan {
        /// The pose edge marked Blocked first, if the repair started from one.
        blocked_pose_edge: Option<EdgeId>,
        /// The Target-Target edge marked Blocked: only by a planner that routes on the target
        /// graph (the paper's walk; none for the terminal segment, which has no Target-Target
        /// edge), or when the edge itself was reported blocked. The exact planner routes on pose
        /// edges alone, and two targets may still be joined by other crossings, so it marks none.
        blocked_target_edge: Option<EdgeId>,
    },
    /// The robot was localised at the goal's terminal pose.
    Reached {
        /// The terminal pose.
        pose: NodeId,
    },
    /// No route to the goal is left.
    Unreachable {
        /// Every edge this session found blocked and marked so, by id.
        blocked_edges: Vec<EdgeId>,
        /// Why, as the planner said it.
        reason: String,
    },
}

impl EventKind {
    /// The kind's name as `spade simulate --json` spells it: `plan`, `geometric-detour`,
    /// `local-replan`, `global-replan`, `reached`, `unreachable`.
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::Plan { .. } => "plan",
            EventKind::GeometricDetour { .. } => "geometric-detour",
            EventKind::LocalReplan { .. } => "local-replan",
            EventKind::GlobalReplan { .. } => "global-replan",
            EventKind::Reached { .. } => "reached",
            EventKind::Unreachable { .. } => "unreachable",
        }
    }

    /// Whether the event repaired a route (a detour or a replan).
    pub fn is_repair(&self) -> bool {
        match self {
            EventKind::GeometricDetour { .. }
            | EventKind::LocalReplan { .. }
            | EventKind::GlobalReplan { .. } => true,
            EventKind::Plan { .. } | EventKind::Reached { .. } | EventKind::Unreachable { .. } => {
                false
            }
        }
    }
}

impl fmt::Display for EventKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where an event's wall time went, microseconds. The parts do not sum to
/// [`Event::micros`] exactly: localisation, the route check against the occupancy map and
/// bookkeeping are in none of them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EventTiming {
    /// Geometric detour searches in the local voxel map (a failed one precedes every replan
    /// of an obstruction).
    pub detour_micros: u64,
    /// Status writes: committing them (on a store one batch each, visible to every read). The
    /// flush that makes a write the robot's route follows from durable runs beside the event and
    /// is not in it ([`PendingDurable::wait`](crate::PendingDurable::wait) times it); a write no
    /// route follows from is durable here.
    pub write_micros: u64,
    /// Planner calls, failed ones included: reading the local graphs and searching them.
    pub plan_micros: u64,
}

impl EventTiming {
    /// Adds `other`'s parts to this one's.
    pub fn add(&mut self, other: &EventTiming) {
        self.detour_micros += other.detour_micros;
        self.write_micros += other.write_micros;
        self.plan_micros += other.plan_micros;
    }
}

/// Microseconds since `started`, for an [`EventTiming`] part or an [`Event::micros`].
pub(crate) fn micros_since(started: Instant) -> u64 {
    u64::try_from(started.elapsed().as_micros()).unwrap_or(u64::MAX)
}

/// One event of a session's log.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    /// Its position in the log, from 0.
    pub step: u64,
    /// What happened.
    pub kind: EventKind,
    /// Edges of the graphs the plans of this event loaded (the planner's
    /// `Touched::edges_exposed`, summed over every plan of the event, failed ones included;
    /// 0 for a geometric detour).
    pub edges_exposed: u64,
    /// Wall time of the decision, microseconds (with `timing`, the only part of the log that
    /// is not deterministic).
    pub micros: u64,
    /// Where `micros` went.
    pub timing: EventTiming,
    /// The revision of the status write this event follows from, when the write was committed
    /// (every read, the event's plans included, sees it) but not yet known durable as the event
    /// was logged: the route is given to the robot at once, and the host waits for the write
    /// ([`Navigation::take_pending_durable`](crate::Navigation::take_pending_durable)) and says
    /// when it is durable. `None` when the event wrote nothing.
    pub pending_durable: Option<u64>,
    /// The planner steps of the event's plans that returned a route, in order: a search shows
    /// its steps ([`Step::Cells`] and [`Step::Overlay`] for the exact planner), a plan that
    /// reused the rest of the previous route only [`Step::Unpack`].
    pub plan_steps: Vec<Step>,
}
