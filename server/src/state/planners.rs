//! Planners between plans: the idle ones kept for their search buffers, and the flat baselines'
//! planners whose graph of the whole pose layer is built once per index.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use spade_model::read::SceneRead;
use spade_planner::{Overlay, PlanError, Planner, PlannerKind, PoseIndex};

/// The most planners kept between plans: as many as plan at once on a busy server of a few
/// cores; each keeps search buffers the size of the largest graph it has searched.
pub(crate) const IDLE_PLANNERS: usize = 8;

/// `mutex`, locked; a panic while it was held left it consistent (the lists are only pushed to,
/// filtered and popped).
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The planners kept between plans.
#[derive(Default)]
pub(crate) struct Planners {
    /// The flat baselines' planners, one per kind over the current index; each plan takes a
    /// clone (shared graph, own search state).
    flat: Mutex<Vec<Planner>>,
    /// Planners given back after their plan: the next plan reuses one's search buffers instead
    /// of allocating and zeroing them anew, which pays in the gRPC suite's Plan latency
    /// (BENCHMARKS.md).
    idle: Mutex<Vec<Planner>>,
}

impl Planners {
    /// A planner of `kind` over `index`, `overlay` and `scene`: an idle one if one is over that
    /// index (planning on `overlay` if it is newer than its own), else a new one. Give it back
    /// when its plan is done.
    ///
    /// # Errors
    /// As [`Planner::with_parts`]: for a flat baseline's first planner over an index, as
    /// [`FlatGraph::build`](spade_planner::FlatGraph::build).
    pub fn take<S: SceneRead>(
        &self,
        scene: &S,
        index: Arc<PoseIndex>,
        overlay: &Arc<Overlay>,
        kind: PlannerKind,
    ) -> Result<Planner, PlanError> {
        {
            let mut idle = lock(&self.idle);
            idle.retain(|planner| Arc::ptr_eq(planner.index(), &index));
            if let Some(at) = idle.iter().position(|planner| planner.kind() == kind) {
                let mut planner = idle.swap_remove(at);
                planner.adopt_overlay(overlay);
                return Ok(planner);
            }
        }
        if kind.is_hierarchical() {
            return Planner::with_parts(scene, index, Some(overlay.clone()), kind);
        }
        let mut flat = lock(&self.flat);
        flat.retain(|planner| Arc::ptr_eq(planner.index(), &index));
        if let Some(planner) = flat.iter().find(|planner| planner.kind() == kind) {
            return Ok(planner.clone());
        }
        let planner = Planner::with_parts(scene, index, None, kind)?;
        flat.push(planner.clone());
        Ok(planner)
    }

    /// Keeps `planner` for the next plan of its kind, unless its index is not `current` or
    /// [`IDLE_PLANNERS`] are kept already.
    pub fn give_back(&self, planner: Planner, current: Option<Arc<PoseIndex>>) {
        if current.is_some_and(|index| Arc::ptr_eq(planner.index(), &index)) {
            let mut idle = lock(&self.idle);
            if idle.len() < IDLE_PLANNERS {
                idle.push(planner);
            }
        }
    }

    /// How many planners are idle.
    #[cfg(test)]
    pub fn idle_count(&self) -> usize {
        lock(&self.idle).len()
    }
}
