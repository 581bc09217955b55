//! A status write a replan follows is committed, read by the replan while the store flushes
//! it, and handed to the host: the route comes back before the write is durable, and the host's
//! wait is for that write's revision (a failed flush says so).

use std::cell::RefCell;
use std::convert::Infallible;
use std::io;
use std::sync::Arc;

use spade_model::read::{SceneRead, SceneWrite, StatusWrite};
use spade_model::{CsrGraph, Edge, EdgeId, Node, NodeId, Scope, TaskMode};
use spade_navigation::{EventKind, Navigation, NavigationError, Obstruction};
use spade_planner::{Planner, PlannerKind};

use crate::scenes::{HUB_START, STREET_START, config, hub, street};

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
/// once and durable only once waited for; it logs every write, wait and graph read. With
/// `flush_fails`, every wait fails as a store's failed flush would.
struct Deferred {
    scene: spade_planner::MemoryScene,
    calls: RefCell<Vec<Call>>,
    durable: u64,
    flush_fails: bool,
}

impl Deferred {
    fn new(scene: spade_planner::MemoryScene) -> Deferred {
        Deferred {
            scene,
            calls: RefCell::new(Vec::new()),
            durable: 0,
            flush_fails: false,
        }
    }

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
    type WriteError = io::Error;

    fn set_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> io::Result<u64> {
        let revision = self
            .scene
            .set_edge_statuses(writes)
            .map_err(io::Error::other)?;
        self.durable = revision;
        self.calls.borrow_mut().push(Call::Durable(revision));
        Ok(revision)
    }

    fn commit_edge_statuses(&mut self, writes: &[StatusWrite<'_>]) -> io::Result<u64> {
        let revision = self
            .scene
            .set_edge_statuses(writes)
            .map_err(io::Error::other)?;
        self.calls.borrow_mut().push(Call::Commit(revision));
        Ok(revision)
    }

    fn wait_flushed(&mut self, revision: u64) -> io::Result<()> {
        self.calls.borrow_mut().push(Call::Wait(revision));
        if self.flush_fails {
            return Err(io::Error::other("the disk is full"));
        }
        self.durable = self.durable.max(revision);
        Ok(())
    }
}

/// The east, north and west streets out of the hub, each closed across its whole width.
fn walls() -> [Obstruction; 3] {
    let wall = |min_m, max_m| Obstruction::Box { min_m, max_m };
    [
        wall([14.8, -50.0, 0.0], [15.2, 50.0, 3.0]),
        wall([-50.0, 14.8, 0.0], [50.0, 15.2, 3.0]),
        wall([-15.2, -50.0, 0.0], [-14.8, 50.0, 3.0]),
    ]
}

fn start(scene: &mut Deferred, goal: &str, at: [f64; 4]) -> Navigation {
    let planner = Planner::new(&*scene, PlannerKind::Spade).expect("a planner");
    Navigation::start(scene, planner, config(), goal, at).expect("started")
}

#[test]
fn each_global_replan_gives_its_route_before_its_write_is_durable() {
    let mut scene = Deferred::new(hub());
    let mut navigation = start(&mut scene, "GoTo #152", HUB_START);
    let [east, north, west] = walls();
    for wall in [&north, &west] {
        navigation
            .report_obstruction(&mut scene, wall)
            .expect("report");
    }
    scene.calls.borrow_mut().clear();
    let events = navigation
        .report_obstruction(&mut scene, &east)
        .expect("report")
        .to_vec();
    let replans: Vec<_> = events
        .iter()
        .filter(|event| matches!(event.kind, EventKind::GlobalReplan { .. }))
        .collect();
    assert_eq!(replans.len(), 3, "{events:?}");

    // The report returned with the route and nothing waited for: the writes are committed
    // (the replans read them) but not yet durable.
    let calls = scene.calls();
    assert_eq!(scene.durable, 0, "{calls:?}");
    assert!(
        !calls
            .iter()
            .any(|call| matches!(call, Call::Wait(_) | Call::Durable(_))),
        "{calls:?}"
    );
    // Each global replan's one write: committed, then only the replan's reads before the next.
    let commits: Vec<(usize, u64)> = calls
        .iter()
        .enumerate()
        .filter_map(|(at, call)| match call {
            Call::Commit(revision) => Some((at, *revision)),
            Call::Durable(_) | Call::Read | Call::Wait(_) => None,
        })
        .collect();
    assert_eq!(commits.len(), 3, "{calls:?}");
    for (at, _) in &commits {
        assert_eq!(calls.get(at + 1), Some(&Call::Read), "{calls:?}");
    }
    // Each event carries its own write's revision, and the host waits for exactly those.
    let carried: Vec<Option<u64>> = replans.iter().map(|event| event.pending_durable).collect();
    let committed: Vec<Option<u64>> = commits
        .iter()
        .map(|(_, revision)| Some(*revision))
        .collect();
    assert_eq!(carried, committed);
    let pending = navigation.take_pending_durable();
    let revisions: Vec<Option<u64>> = pending.iter().map(|write| Some(write.revision)).collect();
    assert_eq!(revisions, committed);
    let steps: Vec<Option<u64>> = pending.iter().map(|write| write.step).collect();
    let event_steps: Vec<Option<u64>> = replans.iter().map(|event| Some(event.step)).collect();
    assert_eq!(steps, event_steps);
    for write in &pending {
        write.wait(&mut scene).expect("durable");
    }
    let last = SceneRead::revision(&scene).expect("revision");
    assert_eq!(scene.durable, last);
    let waits: Vec<Call> = scene
        .calls()
        .into_iter()
        .filter(|call| matches!(call, Call::Wait(_)))
        .collect();
    let expected: Vec<Call> = commits
        .iter()
        .map(|(_, revision)| Call::Wait(*revision))
        .collect();
    assert_eq!(waits, expected);
    assert!(navigation.take_pending_durable().is_empty(), "taken once");
}

#[test]
fn the_durable_revision_is_the_one_the_status_write_created() {
    let mut scene = Deferred::new(street());
    let mut navigation = start(&mut scene, "GoTo #33", STREET_START);
    navigation
        .robot_localised(&mut scene, [35.0, 0.0, 1.0, 0.0])
        .expect("localised");
    assert!(
        navigation.take_pending_durable().is_empty(),
        "a plan writes nothing"
    );
    let across = Obstruction::Box {
        min_m: [39.8, -50.0, 0.0],
        max_m: [40.2, 50.0, 3.0],
    };
    let events = navigation
        .report_obstruction(&mut scene, &across)
        .expect("report")
        .to_vec();
    let [local] = events.as_slice() else {
        panic!("one local replan: {events:?}");
    };
    assert_eq!(
        local.kind,
        EventKind::LocalReplan {
            blocked_edge: EdgeId(2)
        }
    );
    let log = scene.scene.status_log().to_vec();
    assert_eq!(log.len(), 1);
    assert_eq!(local.pending_durable, Some(log[0].revision));
    let pending = navigation.take_pending_durable();
    let [write] = pending.as_slice() else {
        panic!("one pending write: {pending:?}");
    };
    assert_eq!(write.revision, log[0].revision);
    assert_eq!(write.edges, [EdgeId(2)]);
    assert_eq!(write.step, Some(local.step));
    assert!(!scene.calls().contains(&Call::Wait(write.revision)));
    let micros = write.wait(&mut scene).expect("durable");
    assert!(micros >= local.micros, "{micros} < {}", local.micros);
    assert_eq!(scene.durable, log[0].revision);
}

#[test]
fn a_failed_flush_is_reported_as_a_write_not_made_durable() {
    let mut scene = Deferred::new(hub());
    scene.flush_fails = true;
    let mut navigation = start(&mut scene, "GoTo #152", HUB_START);
    let [east, ..] = walls();
    navigation
        .report_obstruction(&mut scene, &east)
        .expect("the route comes back before the flush");
    let pending = navigation.take_pending_durable();
    let [write] = pending.as_slice() else {
        panic!("one pending write: {pending:?}");
    };
    let error = write.wait(&mut scene).expect_err("the flush fails");
    let NavigationError::NotDurable {
        revision, edge_id, ..
    } = &error
    else {
        panic!("not NotDurable: {error:?}");
    };
    assert_eq!((*revision, *edge_id), (write.revision, EdgeId(11)));
    assert!(error.to_string().contains("not made durable"), "{error}");
    let source = std::error::Error::source(&error).expect("the writer's error");
    assert!(source.to_string().contains("disk is full"), "{source}");
    // The write stays committed: the session counts the edge blocked and goes on.
    assert_eq!(navigation.blocked_edges(), [EdgeId(11)]);
    assert!(navigation.outcome().is_none());
}
