//! A status write a replan follows is committed, read by the replan while the store flushes
//! it, and waited for before the report returns: never told before it is durable.

use std::cell::RefCell;
use std::convert::Infallible;
use std::sync::Arc;

use spade_model::read::{SceneRead, SceneWrite, StatusWrite};
use spade_model::{CsrGraph, Edge, Node, NodeId, Scope, TaskMode};
use spade_navigation::{EventKind, Navigation, Obstruction};
use spade_planner::{MemorySceneError, Planner, PlannerKind};

use crate::scenes::{HUB_START, config, hub};

/// What the session did to the scene, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Call {
    /// A write committed, not yet durable.
    Commit(u64),
    /// A write committed and durable at once.
    Durable(u64),
    /// A local graph read.
    Read,
    /// A wait for the commit of this revision to be durable.
    Wait(u64),
}

/// A [`MemoryScene`](spade_planner::MemoryScene) whose commits, like a store's, are visible at
/// once and durable only once waited for; it logs every write, wait and graph read.
struct Deferred {
    scene: spade_planner::MemoryScene,
    calls: RefCell<Vec<Call>>,
    durable: u64,
}

impl Deferred {
    fn calls(&self) -> Vec<Call> {
        self.calls.borrow().clone()
    }
}

impl SceneRead for Deferred {
    type Error = Infallible;

    fn node(&self, node_id: NodeId) -> Result<Option<Node>, Infallible> {
        self.scene.node(node_id)
    }

    fn children(&self, scope: Scope) -> Result<Vec<NodeId>, Infallible> {
        self.scene.children(scope)
    }

    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>, Infallible> {
        self.scene.child_by_name(scope, name)
    }

    fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>, Infallible> {
        self.scene.nodes_by_class(class)
    }

    fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<Arc<CsrGraph>, Infallible> {
        self.calls.borrow_mut().push(Call::Read);
        self.scene.local_graph(scope, mode)
    }

    fn for_each_node(&self, visit: &mut dyn FnMut(&Node)) -> Result<(), Infallible> {
        self.scene.for_each_node(visit)
    }

    fn for_each_edge(&self, visit: &mut dyn FnMut(&Edge)) -> Result<(), Infallible> {
        self.scene.for_each_edge(visit)
    }

    fn revision(&self) -> Result<u64, Infallible> {
        SceneRead::revision(&self.scene)
    }
}

impl SceneWrite for Deferred {
    type WriteError = MemorySceneError;

    fn set_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> Result<u64, MemorySceneError> {
        let revision = self.scene.set_edge_statuses(writes)?;
        self.durable = revision;
        self.calls.borrow_mut().push(Call::Durable(revision));
        Ok(revision)
    }

    fn commit_edge_statuses(
        &mut self,
        writes: &[StatusWrite<'_>],
    ) -> Result<u64, MemorySceneError> {
        let revision = self.scene.set_edge_statuses(writes)?;
        self.calls.borrow_mut().push(Call::Commit(revision));
        Ok(revision)
    }

    fn wait_flushed(&mut self, revision: u64) -> Result<(), MemorySceneError> {
        self.durable = self.durable.max(revision);
        self.calls.borrow_mut().push(Call::Wait(revision));
        Ok(())
    }
}

#[test]
fn each_global_replan_reads_its_write_while_it_flushes_and_waits_for_it_before_returning() {
    let mut scene = Deferred {
        scene: hub(),
        calls: RefCell::new(Vec::new()),
        durable: 0,
    };
    let planner = Planner::new(&scene, PlannerKind::Spade).expect("a planner");
    let mut navigation =
        Navigation::start(&mut scene, planner, config(), "GoTo #152", HUB_START).expect("started");
    let west = Obstruction::Box {
        min_m: [-15.2, -50.0, 0.0],
        max_m: [-14.8, 50.0, 3.0],
    };
    let north = Obstruction::Box {
        min_m: [-50.0, 14.8, 0.0],
        max_m: [50.0, 15.2, 3.0],
    };
    let east = Obstruction::Box {
        min_m: [14.8, -50.0, 0.0],
        max_m: [15.2, 50.0, 3.0],
    };
    for wall in [&north, &west] {
        navigation
            .report_obstruction(&mut scene, wall)
            .expect("report");
    }
    scene.calls.borrow_mut().clear();
    let events = navigation
        .report_obstruction(&mut scene, &east)
        .expect("report");
    let replans = events
        .iter()
        .filter(|event| matches!(event.kind, EventKind::GlobalReplan { .. }))
        .count();
    assert_eq!(replans, 3, "{events:?}");

    // Durable before the report returns: every commit was waited for.
    let calls = scene.calls();
    let last = SceneRead::revision(&scene).expect("revision");
    assert_eq!(scene.durable, last, "{calls:?}");
    // Each global replan's one write: committed, then the replan's reads, then the wait for
    // that very revision, before anything else is written.
    let writes: Vec<(usize, u64)> = calls
        .iter()
        .enumerate()
        .filter_map(|(at, call)| match call {
            Call::Commit(revision) => Some((at, *revision)),
            Call::Durable(_) | Call::Read | Call::Wait(_) => None,
        })
        .collect();
    assert_eq!(writes.len(), 3, "{calls:?}");
    assert!(
        !calls.iter().any(|call| matches!(call, Call::Durable(_))),
        "{calls:?}"
    );
    for (at, revision) in writes {
        let rest = calls.get(at + 1..).unwrap_or_default();
        let wait = rest
            .iter()
            .position(|call| *call == Call::Wait(revision))
            .expect("the commit is waited for");
        let between = rest.get(..wait).unwrap_or_default();
        assert!(between.contains(&Call::Read), "{calls:?}");
        assert!(
            between.iter().all(|call| *call == Call::Read),
            "only the replan's reads between commit and wait: {calls:?}"
        );
    }
}
