//! What every handler shares: the store, the planner's index, the limits, and the counters that
//! let shutdown wait for in-flight writes and tests see that no navigation is left behind.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, RwLock};

use spade_model::read::{SceneRead, SceneWrite, StatusWrite};
use spade_model::{CsrGraph, Edge, Node, NodeId, Scope, TaskMode};
use spade_planner::{PlanError, Planner, PlannerKind, PoseIndex};
use spade_storage::Store;
use tokio::sync::{Notify, watch};

use crate::config::Limits;
use crate::pose_index::load_or_build_index;

/// The planner's index of the map's nodes, and the node generation it was built at.
struct IndexEntry {
    generation: u64,
    index: Arc<PoseIndex>,
}

/// The most planners kept between plans: as many as plan at once on a busy server of a few
/// cores. A planner keeps 28 bytes per node of the largest graph it has searched: about 280 KB
/// for a spade planner on a city of 10,000 targets (its target graph), more for a flat one (the
/// whole pose layer).
const IDLE_PLANNERS: usize = 8;

/// `mutex`, locked; a panic while it was held left it consistent (the lists are only pushed to,
/// filtered and popped).
fn lock<T>(mutex: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The state of one server.
pub(crate) struct State {
    pub store: Store,
    pub limits: Limits,
    /// Bumped after every batch that changed a node: the index is rebuilt on the next plan.
    /// Status writes change no node and keep the index.
    node_generation: AtomicU64,
    index: RwLock<Arc<IndexEntry>>,
    /// Held while the index is rebuilt, so that concurrent plans wait for one rebuild.
    rebuilding: Mutex<()>,
    /// The flat baselines' planners, whose graph of the whole pose layer is built once per
    /// index; each plan takes a clone (shared graph, own search state).
    flat_planners: Mutex<Vec<Planner>>,
    /// Planners between two plans ([`State::planner`], [`State::give_back`]): a plan reuses one's
    /// search buffers, sized to the largest graph it has searched, instead of allocating and
    /// zeroing them anew (a fresh spade planner's plan took 117 against 109 µs at 1,000 targets,
    /// 1,003 against 969 µs at 10,000: BENCHMARKS.md).
    idle_planners: Mutex<Vec<Planner>>,
    writes_in_flight: AtomicUsize,
    writes_done: Notify,
    pub navigations: AtomicUsize,
    /// How many plans may run on an async worker at once ([`State::inline_plan`]).
    inline_plans: tokio::sync::Semaphore,
    /// Turns true when the server starts shutting down: navigation streams end.
    pub shutdown: watch::Receiver<bool>,
}

impl State {
    /// The state over an open store, with its index loaded from the store's current copy of
    /// its parts, or built (and the copy written).
    ///
    /// # Errors
    /// As [`load_or_build_index`].
    pub fn new(
        store: Store,
        limits: Limits,
        shutdown: watch::Receiver<bool>,
        inline_plans: usize,
    ) -> Result<State, PlanError> {
        let (index, source) = load_or_build_index(&store)?;
        tracing::info!(?source, poses = index.pose_count(), "pose index ready");
        let index = Arc::new(index);
        Ok(State {
            store,
            limits,
            node_generation: AtomicU64::new(0),
            index: RwLock::new(Arc::new(IndexEntry {
                generation: 0,
                index,
            })),
            rebuilding: Mutex::new(()),
            flat_planners: Mutex::new(Vec::new()),
            idle_planners: Mutex::new(Vec::new()),
            writes_in_flight: AtomicUsize::new(0),
            writes_done: Notify::new(),
            navigations: AtomicUsize::new(0),
            inline_plans: tokio::sync::Semaphore::new(inline_plans),
            shutdown,
        })
    }

    /// The store as the planner reads and the navigation writes it.
    pub fn scene(&self) -> SharedScene<'_> {
        SharedScene(&self.store)
    }

    /// Records that nodes changed: the next plan rebuilds the index.
    pub fn nodes_changed(&self) {
        self.node_generation.fetch_add(1, Ordering::SeqCst);
    }

    /// The index of the current nodes, rebuilt first if a batch changed nodes since it was
    /// built (one rebuild however many plans ask at once).
    ///
    /// # Errors
    /// As [`PoseIndex::build`].
    pub fn index(&self) -> Result<Arc<PoseIndex>, PlanError> {
        let wanted = self.node_generation.load(Ordering::SeqCst);
        if let Some(index) = self.current_index(wanted) {
            return Ok(index);
        }
        let _rebuilding = self
            .rebuilding
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let wanted = self.node_generation.load(Ordering::SeqCst);
        if let Some(index) = self.current_index(wanted) {
            return Ok(index);
        }
        let index = Arc::new(PoseIndex::build(&self.scene())?);
        let entry = Arc::new(IndexEntry {
            generation: wanted,
            index: index.clone(),
        });
        *self
            .index
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = entry;
        tracing::debug!(generation = wanted, "pose index rebuilt");
        Ok(index)
    }

    /// A planner of `kind` over the current index. Spade's is built fresh (it keeps nothing
    /// but the index); a flat baseline's is cloned from the one kept for this index.
    ///
    /// # Errors
    /// As [`Planner::with_index`] and [`State::index`].
    pub fn planner(&self, kind: PlannerKind) -> Result<Planner, PlanError> {
        self.planner_over(self.index()?, kind)
    }

    /// A planner of `kind` over `index`: an idle one if one is over that index, else a new one.
    /// Give it back when its plan is done.
    ///
    /// # Errors
    /// As [`FlatGraph::build`](spade_planner::FlatGraph::build) for a flat baseline's first
    /// planner over an index.
    pub fn planner_over(
        &self,
        index: Arc<PoseIndex>,
        kind: PlannerKind,
    ) -> Result<Planner, PlanError> {
        {
            let mut idle = lock(&self.idle_planners);
            idle.retain(|planner| Arc::ptr_eq(planner.index(), &index));
            if let Some(at) = idle.iter().position(|planner| planner.kind() == kind) {
                return Ok(idle.swap_remove(at));
            }
        }
        if kind == PlannerKind::Spade {
            return Planner::with_index(&self.scene(), index, kind);
        }
        let mut planners = lock(&self.flat_planners);
        planners.retain(|planner| Arc::ptr_eq(planner.index(), &index));
        if let Some(planner) = planners.iter().find(|planner| planner.kind() == kind) {
            return Ok(planner.clone());
        }
        let planner = Planner::with_index(&self.scene(), index, kind)?;
        planners.push(planner.clone());
        Ok(planner)
    }

    /// Keeps `planner` for the next plan of its kind, unless its index is no longer current or
    /// [`IDLE_PLANNERS`] are kept already.
    pub fn give_back(&self, planner: Planner) {
        let current = self.current_index(self.node_generation.load(Ordering::SeqCst));
        if current.is_some_and(|index| Arc::ptr_eq(planner.index(), &index)) {
            let mut idle = lock(&self.idle_planners);
            if idle.len() < IDLE_PLANNERS {
                idle.push(planner);
            }
        }
    }

    /// Leave to plan with spade on the async worker that took the request, with the current
    /// index, or `None`: every inline slot is taken, or the index must be rebuilt first (seconds
    /// on a big map), and the plan goes to the blocking pool.
    ///
    /// Why plans may run inline at all: handing a plan to another thread and back costs two
    /// thread wake-ups, and on an idle VM each wakes a halted vCPU. `spade bench --suite grpc
    /// --quick` (100 targets, 1 client) on a quiet machine: p50 112-757 us inline against
    /// 146-873 us on the blocking pool, lower in five of seven pairs; at 1,000 and 10,000
    /// targets the difference was within the noise (BENCHMARKS.md). A spade plan is 0.03-2 ms; the slots
    /// are one fewer than the workers, so one worker is always free for I/O, health and streams
    /// however many plans run.
    pub fn inline_plan(&self) -> Option<(tokio::sync::SemaphorePermit<'_>, Arc<PoseIndex>)> {
        let permit = self.inline_plans.try_acquire().ok()?;
        let index = self.current_index(self.node_generation.load(Ordering::SeqCst))?;
        Some((permit, index))
    }

    fn current_index(&self, wanted: u64) -> Option<Arc<PoseIndex>> {
        let entry = self
            .index
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone();
        (entry.generation == wanted).then(|| entry.index.clone())
    }

    /// Counts a write in flight until the guard drops: shutdown waits for it.
    pub fn write_guard(self: &Arc<State>) -> WriteGuard {
        self.writes_in_flight.fetch_add(1, Ordering::SeqCst);
        WriteGuard(self.clone())
    }

    /// Waits until no write is in flight.
    pub async fn writes_finished(&self) {
        loop {
            let notified = self.writes_done.notified();
            if self.writes_in_flight.load(Ordering::SeqCst) == 0 {
                return;
            }
            notified.await;
        }
    }
}

/// A write in flight ([`State::write_guard`]).
pub(crate) struct WriteGuard(Arc<State>);

impl Drop for WriteGuard {
    fn drop(&mut self) {
        if self.0.writes_in_flight.fetch_sub(1, Ordering::SeqCst) == 1 {
            self.0.writes_done.notify_waiters();
        }
    }
}

/// A navigation stream open ([`State::navigations`]) until it drops.
pub(crate) struct NavigationSlot(Arc<State>);

impl NavigationSlot {
    /// Takes a slot, or `None` when [`Limits::max_navigations`] are open.
    pub fn take(state: &Arc<State>) -> Option<NavigationSlot> {
        let limit = state.limits.max_navigations;
        state
            .navigations
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |open| {
                (open < limit).then_some(open + 1)
            })
            .ok()
            .map(|_| NavigationSlot(state.clone()))
    }
}

impl Drop for NavigationSlot {
    fn drop(&mut self) {
        self.0.navigations.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The shared store as a scene: the planner reads it and navigation writes statuses through it
/// (the store's methods take `&self`; the traits' writer takes `&mut`, which this handle lends
/// without owning the store).
pub(crate) struct SharedScene<'a>(pub &'a Store);

impl SceneRead for SharedScene<'_> {
    type Error = spade_storage::Error;

    fn node(&self, node_id: NodeId) -> Result<Option<Node>, Self::Error> {
        self.0.node(node_id)
    }

    fn children(&self, scope: Scope) -> Result<Vec<NodeId>, Self::Error> {
        self.0.children(scope)
    }

    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>, Self::Error> {
        self.0.child_by_name(scope, name)
    }

    fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>, Self::Error> {
        self.0.nodes_by_class(class)
    }

    fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<Arc<CsrGraph>, Self::Error> {
        self.0.local_graph(scope, mode)
    }

    fn for_each_node(&self, visit: &mut dyn FnMut(&Node)) -> Result<(), Self::Error> {
        SceneRead::for_each_node(self.0, visit)
    }

    fn for_each_edge(&self, visit: &mut dyn FnMut(&Edge)) -> Result<(), Self::Error> {
        SceneRead::for_each_edge(self.0, visit)
    }

    fn revision(&self) -> Result<u64, Self::Error> {
        self.0.revision()
    }
}

impl SceneWrite for SharedScene<'_> {
    type WriteError = spade_storage::Error;

    fn set_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> Result<u64, Self::WriteError> {
        self.0.set_edge_statuses(writes)
    }

    fn commit_edge_statuses(
        &mut self,
        writes: &[StatusWrite<'_>],
    ) -> Result<u64, Self::WriteError> {
        self.0.commit_edge_statuses(writes)
    }

    fn wait_flushed(&mut self, revision: u64) -> Result<(), Self::WriteError> {
        self.0.wait_flushed(revision)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(dir: &std::path::Path) -> State {
        let store = spade_migrations::open(dir).expect("a new store");
        let (_stop, stopping) = watch::channel(false);
        State::new(store, Limits::default(), stopping, 1).expect("the state of an empty map")
    }

    fn idle(state: &State) -> usize {
        lock(&state.idle_planners).len()
    }

    #[test]
    fn a_planner_given_back_is_taken_again_by_the_next_plan_of_its_kind() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let state = state(dir.path());
        let spade = state.planner(PlannerKind::Spade).expect("a spade planner");
        let flat = state.planner(PlannerKind::Flat).expect("a flat planner");
        state.give_back(spade);
        state.give_back(flat);
        assert_eq!(idle(&state), 2);

        let again = state
            .planner(PlannerKind::Flat)
            .expect("the idle flat planner");
        assert_eq!(again.kind(), PlannerKind::Flat);
        assert_eq!(
            idle(&state),
            1,
            "the flat planner was taken, the spade one left"
        );
        let again = state
            .planner(PlannerKind::Spade)
            .expect("the idle spade planner");
        assert_eq!(again.kind(), PlannerKind::Spade);
        assert_eq!(idle(&state), 0);
    }

    #[test]
    fn a_planner_over_an_old_index_is_not_kept() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let state = state(dir.path());
        let old = state.planner(PlannerKind::Spade).expect("a spade planner");
        let kept = state
            .planner(PlannerKind::Spade)
            .expect("a second spade planner");
        state.give_back(kept);
        state.nodes_changed();
        // Not current until the next plan rebuilds the index: neither kept nor handed out.
        state.give_back(old);
        assert_eq!(idle(&state), 1);
        let fresh = state
            .planner(PlannerKind::Spade)
            .expect("a planner over the new index");
        assert_eq!(
            idle(&state),
            0,
            "the idle planner over the old index was dropped"
        );
        assert!(Arc::ptr_eq(
            fresh.index(),
            &state.index().expect("the rebuilt index")
        ));
    }

    #[test]
    fn at_most_idle_planners_are_kept() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let state = state(dir.path());
        let planners: Vec<Planner> = (0..IDLE_PLANNERS + 3)
            .map(|_| state.planner(PlannerKind::Spade).expect("a spade planner"))
            .collect();
        for planner in planners {
            state.give_back(planner);
        }
        assert_eq!(idle(&state), IDLE_PLANNERS);
    }
}
