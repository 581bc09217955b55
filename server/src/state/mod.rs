//! What every handler shares, one mechanism per module: the store and the limits here; the
//! planner's index of the nodes ([`index_cache`]); the newest overlay of the exact planner
//! ([`overlay_cache`]); the planners kept between plans
//! ([`planners`]); the slots of plans on the async workers ([`inline_plans`]); the writes in
//! flight that shutdown waits for ([`writes`]); the navigation streams open ([`navigations`]);
//! the memory budget for requests in flight ([`budget`]); and the store as the planner's scene
//! ([`scene`]).

mod budget;
mod index_cache;
mod inline_plans;
mod navigations;
mod overlay_cache;
mod planners;
mod scene;
mod writes;

use std::sync::Arc;

use spade_planner::{PlanError, Planner, PlannerKind, PoseIndex};
use spade_storage::Store;
use tokio::sync::{SemaphorePermit, watch};

use crate::config::Limits;
use crate::deadline::Deadline;
use crate::error::RpcError;
use crate::overlay::{OverlaySource, load_or_build_overlay, save_overlay};
use crate::pose_index::{IndexSource, load_or_build_index};
use budget::Budget;
pub(crate) use budget::BudgetHold;
use index_cache::{IndexCache, NodeChanges};
use inline_plans::InlinePlans;
pub(crate) use navigations::NavigationSlot;
use navigations::Navigations;
use overlay_cache::OverlayCache;
use planners::Planners;
pub(crate) use scene::SharedScene;
pub(crate) use writes::WriteGuard;
use writes::Writes;

/// The state of one server.
pub(crate) struct State {
    pub store: Store,
    pub limits: Limits,
    index: IndexCache,
    overlay: OverlayCache,
    planners: Planners,
    inline_plans: InlinePlans,
    writes: Writes,
    navigations: Navigations,
    budget: Budget,
    /// Turns true when the server starts shutting down: navigation streams end.
    pub shutdown: watch::Receiver<bool>,
    /// How the stored caches were found at open (cache, outcome), counted once the metrics
    /// recorder is installed.
    pub loaded: [(&'static str, &'static str); 2],
    /// Whether the store tells the index of its node changes (else each batch that changes
    /// nodes says so: [`State::batch_changed_nodes`]).
    listening: bool,
}

impl State {
    /// The state over an open store, with its index and the exact planner's overlay loaded from
    /// the store's copies (an overlay's brought up to date), or built (and the copies written);
    /// at most `inline_plans` plans on the async workers at once.
    ///
    /// # Errors
    /// As [`load_or_build_index`] and [`load_or_build_overlay`].
    pub fn new(
        store: Store,
        limits: Limits,
        shutdown: watch::Receiver<bool>,
        inline_plans: usize,
    ) -> Result<State, PlanError> {
        store.keep_free(limits.min_free_disk_bytes);
        // Before the index is read: a batch that commits meanwhile is queued for it.
        let changes = Arc::new(NodeChanges::default());
        let listener = changes.clone();
        let listening = store.on_node_changes(Box::new(move |_revision, nodes| {
            listener.committed(nodes);
        }));
        if !listening {
            tracing::error!(
                "the store already tells another of its node changes; every batch that changes nodes rebuilds the planner's index"
            );
        }
        let (index, source) = load_or_build_index(&store)?;
        tracing::info!(?source, poses = index.pose_count(), "pose index ready");
        let index_loaded = match source {
            IndexSource::Stored => "hit",
            IndexSource::Built => "built",
        };
        let (overlay, source) = load_or_build_overlay(&store)?;
        let overlay_loaded = match source {
            OverlaySource::Stored => "hit",
            OverlaySource::Updated { .. } => "updated",
            OverlaySource::Built => "built",
        };
        tracing::info!(
            ?source,
            cells = overlay.cells().len(),
            nodes = overlay.nodes().node_count(),
            "overlay ready"
        );
        let navigations = Navigations::new(limits.max_navigations);
        let budget = Budget::new(limits.max_inflight_bytes);
        Ok(State {
            store,
            limits,
            index: IndexCache::new(index, changes),
            listening,
            overlay: OverlayCache::new(overlay),
            planners: Planners::default(),
            inline_plans: InlinePlans::new(inline_plans),
            writes: Writes::default(),
            navigations,
            budget,
            shutdown,
            loaded: [
                ("stored_pose_index", index_loaded),
                ("stored_overlay", overlay_loaded),
            ],
        })
    }

    /// The store as the planner reads and the navigation writes it.
    pub fn scene(&self) -> SharedScene<'_> {
        SharedScene(&self.store)
    }

    /// Records that nodes changed: the next plan rebuilds the index.
    pub fn nodes_changed(&self) {
        self.index.nodes_changed();
    }

    /// How many times the planner's index was brought up to date by applying feature changes,
    /// and by a rebuild.
    pub fn index_updates(&self) -> (u64, u64) {
        self.index.updates()
    }

    /// A batch changed nodes: the index follows the store's own report of them, or, without
    /// it, is rebuilt by the next plan.
    pub fn batch_changed_nodes(&self) {
        if !self.listening {
            self.nodes_changed();
        }
    }

    /// The index of the current nodes, rebuilt first if a batch changed nodes since it was
    /// built (one rebuild however many plans ask at once).
    ///
    /// # Errors
    /// As [`PoseIndex::build`].
    pub fn index(&self) -> Result<Arc<PoseIndex>, PlanError> {
        self.index.get(|| PoseIndex::build(&self.scene()))
    }

    /// A planner of `kind` over the current index: an idle one, or a new one (a flat baseline's
    /// cloned from the one kept for this index). Give it back when its plan is done.
    ///
    /// # Errors
    /// As [`State::index`] and [`State::planner_over`].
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
        self.planners
            .take(&self.scene(), index, &self.overlay.newest(), kind)
    }

    /// Keeps `planner` for the next plan of its kind, unless its index is no longer current or
    /// enough planners are kept already; keeps its overlay if it is the newest.
    pub fn give_back(&self, planner: Planner) {
        if let Some(overlay) = planner.overlay() {
            self.overlay.offer(overlay);
        }
        self.planners.give_back(planner, self.index.current());
    }

    /// Offers the overlay of a planner that is not given back (a navigation's, as its session
    /// goes on) to the next plans.
    pub fn offer_overlay(&self, planner: &Planner) {
        if let Some(overlay) = planner.overlay() {
            self.overlay.offer(overlay);
        }
    }

    /// Writes the newest overlay to the store's cache (the next open reads it).
    pub fn save_overlay(&self) {
        save_overlay(&self.store, &self.overlay.newest());
    }

    /// Leave to plan with spade on the async worker that took the request, with the current
    /// index, or `None`: every inline slot is taken, or the index must be rebuilt first (seconds
    /// on a big map), and the plan goes to the blocking pool.
    pub fn inline_plan(&self) -> Option<(SemaphorePermit<'_>, Arc<PoseIndex>)> {
        let permit = self.inline_plans.try_take()?;
        let index = self.index.current()?;
        crate::telemetry::cache("pose_index", "hit");
        // An overlay behind the store must be customised first: not on an async worker.
        let revision = self.store.revision().ok()?;
        (self.overlay.newest().revision() == revision).then_some((permit, index))
    }

    /// Counts a write in flight until the guard drops: shutdown waits for it.
    pub fn write_guard(&self) -> WriteGuard {
        self.writes.guard()
    }

    /// Waits until no write is in flight.
    pub async fn writes_finished(&self) {
        self.writes.finished().await;
    }

    /// A navigation slot, or `None` when [`Limits::max_navigations`] streams are open.
    pub fn navigation_slot(&self) -> Option<NavigationSlot> {
        self.navigations.take()
    }

    /// How many navigation streams are open now.
    pub fn navigations_open(&self) -> usize {
        self.navigations.open()
    }

    /// The most navigation streams open at once.
    pub fn navigations_limit(&self) -> usize {
        self.navigations.limit()
    }

    /// Holds `bytes` of [`Limits::max_inflight_bytes`] for a request `message` until the hold
    /// drops, waiting for room until `deadline`.
    ///
    /// # Errors
    /// [`RpcError::OverBudget`] when they do not fit, alone or in time.
    pub async fn hold_bytes(
        &self,
        message: &'static str,
        bytes: usize,
        deadline: Deadline,
    ) -> Result<BudgetHold, RpcError> {
        self.budget.hold(message, bytes, deadline.at).await
    }

    /// The bytes of requests held in the budget now.
    pub fn inflight_bytes(&self) -> usize {
        self.budget.held_bytes()
    }

    /// The most bytes of requests held in the budget at once so far.
    pub fn peak_inflight_bytes(&self) -> usize {
        self.budget.peak_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::planners::IDLE_PLANNERS;
    use super::*;

    fn state(dir: &std::path::Path) -> State {
        let store = spade_migrations::open(dir).expect("a new store");
        let (_stop, stopping) = watch::channel(false);
        State::new(store, Limits::default(), stopping, 1).expect("the state of an empty map")
    }

    fn idle(state: &State) -> usize {
        state.planners.idle_count()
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
