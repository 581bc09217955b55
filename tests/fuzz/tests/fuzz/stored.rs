//! A store with one damaged entry: a record, index entry, counter or cached layer snapshot of a
//! small stored scene with its value corrupted (bit flips, truncations, overwrites, splices),
//! its key damaged, or the entry gone; then every read a server makes, a planner of each kind
//! built over it, and a plan.
//!
//! Layer snapshots are read through the store's snapshot path on every call (not its in-memory
//! graph cache, which would keep serving the graph read before the damage), so a damaged
//! snapshot that still validates reaches the planner. Each case asserts no panic; each read
//! answers a value or a typed error, and the entry is put back before the next case.

use std::sync::Arc;

use proptest::prelude::*;
use spade_fuzz::{Corruption, DEFAULT_CASES, cases, corrupted, corruption, run};
use spade_model::read::{SceneChanges, SceneRead};
use spade_model::{CsrGraph, Edge, Node, NodeId, Scope, TaskMode};
use spade_planner::{PlanOptions, Planner, PlannerKind};
use spade_storage::keys::tree;
use spade_storage::{Error, RawTree, Store};

use crate::batch::scene;

/// The store read as a server's planner reads it, but with every local graph decoded from its
/// stored snapshot.
struct Uncached<'a>(&'a Store);

impl SceneRead for Uncached<'_> {
    type Error = Error;

    fn node(&self, node_id: NodeId) -> Result<Option<Node>, Error> {
        self.0.node(node_id)
    }

    fn children(&self, scope: Scope) -> Result<Vec<NodeId>, Error> {
        self.0.children(scope)
    }

    fn child_by_name(&self, scope: Scope, name: &str) -> Result<Option<NodeId>, Error> {
        self.0.child_by_name(scope, name)
    }

    fn nodes_by_class(&self, class: &str) -> Result<Vec<NodeId>, Error> {
        self.0.nodes_by_class(class)
    }

    fn local_graph(&self, scope: Scope, mode: TaskMode) -> Result<Arc<CsrGraph>, Error> {
        let snapshot = self.0.snapshot(scope, mode)?;
        rkyv::deserialize::<CsrGraph, rkyv::rancor::Error>(snapshot.graph()?)
            .map(Arc::new)
            .map_err(|error| Error::Corrupt {
                what: format!("layer snapshot of {scope}"),
                reason: error.to_string(),
            })
    }

    fn for_each_node(&self, visit: &mut dyn FnMut(&Node)) -> Result<(), Error> {
        SceneRead::for_each_node(self.0, visit)
    }

    fn for_each_edge(&self, visit: &mut dyn FnMut(&Edge)) -> Result<(), Error> {
        SceneRead::for_each_edge(self.0, visit)
    }

    fn revision(&self) -> Result<u64, Error> {
        self.0.revision()
    }

    fn changes_since(&self, revision: u64) -> Result<Option<SceneChanges>, Error> {
        self.0.changes_since(revision)
    }

    fn crossing_scopes(&self, mode: TaskMode) -> Result<Vec<Scope>, Error> {
        self.0.crossing_scopes(mode)
    }
}

/// One stored entry: in the records or the cache, which tree, its key and value.
struct Entry {
    cache: bool,
    tree: String,
    key: Vec<u8>,
    value: Vec<u8>,
}

fn open_tree(store: &Store, entry: &Entry) -> RawTree {
    let tree = if entry.cache {
        store.raw().cache_tree(&entry.tree)
    } else {
        store.raw().tree(&entry.tree)
    };
    tree.unwrap_or_else(|error| panic!("tree {}: {error}", entry.tree))
}

fn entries(store: &Store) -> Vec<Entry> {
    let mut entries = Vec::new();
    for name in store.raw().tree_names() {
        let tree = store.raw().tree(&name).expect("tree");
        for item in tree.iter() {
            let (key, value) = item.expect("entry");
            entries.push(Entry {
                cache: false,
                tree: name.clone(),
                key: key.to_vec(),
                value: value.to_vec(),
            });
        }
    }
    let snapshots = store.raw().cache_tree(tree::SNAPSHOTS).expect("snapshots");
    for item in snapshots.iter() {
        let (key, value) = item.expect("snapshot");
        entries.push(Entry {
            cache: true,
            tree: tree::SNAPSHOTS.to_owned(),
            key: key.to_vec(),
            value: value.to_vec(),
        });
    }
    entries
}

/// What happens to the entry.
#[derive(Debug, Clone)]
enum Damage {
    Value(Corruption),
    Key(Corruption),
    Removed,
}

fn damage() -> BoxedStrategy<Damage> {
    prop_oneof![
        6 => corruption().prop_map(Damage::Value),
        2 => corruption().prop_map(Damage::Key),
        1 => Just(Damage::Removed),
    ]
    .boxed()
}

const GOALS: [&str; 6] = [
    "GoTo car-1",
    "Inspect window",
    "GoTo level-0 of building-1",
    "Inspect window-0 in level-0 of building-1",
    "GoTo #9",
    "Inspect #5",
];

fn kind() -> impl Strategy<Value = PlannerKind> {
    prop_oneof![
        Just(PlannerKind::Spade),
        Just(PlannerKind::Paper),
        Just(PlannerKind::Flat),
        Just(PlannerKind::FlatSubsampled)
    ]
}

/// Every read a server makes of the scene; results are dropped, panics are what is looked for.
fn read_everything(store: &Store) {
    let _ = store.revision();
    let _ = store.counts();
    let _ = store.stats();
    for id in 0..=10 {
        let _ = store.node(NodeId(id));
        let _ = store.edge(spade_model::EdgeId(id));
        let _ = store.edges_of(NodeId(id));
        let _ = store.change(id);
    }
    let _ = store.nodes().count();
    let _ = store.nodes_after(NodeId(3)).count();
    let _ = store.edges().count();
    let scopes = [
        Scope::Global,
        Scope::Within(NodeId(1)),
        Scope::Within(NodeId(2)),
        Scope::Within(NodeId(7)),
        Scope::between(NodeId(2), NodeId(7)),
    ];
    for scope in scopes {
        let _ = store.children(scope);
        let _ = store.child_by_name(scope, "level-0");
        for mode in [
            TaskMode::PathFinding,
            TaskMode::AnomalyDetection,
            TaskMode::SceneUnderstanding,
        ] {
            let _ = store.project(scope, mode);
            let _ = store.project_by_filter(scope, mode);
            let _ = store.projected_count(scope, mode);
            let _ = Uncached(store).local_graph(scope, mode);
        }
    }
    let _ = store.nodes_by_class("window");
    let _ = store.changes_since(0);
    let _ = store.crossing_scopes(TaskMode::PathFinding);
    let _ = store.check_consistency();
}

fn plan(store: &Store, kind: PlannerKind, goal: &str) {
    let scene = Uncached(store);
    if let Ok(mut planner) = Planner::new(&scene, kind) {
        let _ = planner.plan(&scene, [-5.0, 0.0, 1.5, 0.0], goal, &PlanOptions::default());
    }
}

/// Puts the entry back when dropped, also when a case panics, so that shrinking and the next
/// cases start from the same store.
struct Restore<'a> {
    tree: RawTree,
    entry: &'a Entry,
    moved_to: Option<Vec<u8>>,
}

impl Drop for Restore<'_> {
    fn drop(&mut self) {
        if let Some(key) = &self.moved_to {
            let _ = self.tree.remove(key);
        }
        let _ = self.tree.insert(&self.entry.key, &self.entry.value);
    }
}

fn damaged(
    store: &Store,
    entry: &Entry,
    damage: &Damage,
    kind: PlannerKind,
    goal: &str,
) -> Result<(), TestCaseError> {
    let fail = |error: Error| TestCaseError::fail(format!("{error:?}"));
    let mut restore = Restore {
        tree: open_tree(store, entry),
        entry,
        moved_to: None,
    };
    match damage {
        Damage::Value(corruption) => {
            let value = corrupted(&entry.value, corruption);
            restore.tree.insert(&entry.key, &value).map_err(fail)?;
        }
        Damage::Key(corruption) => {
            let key = corrupted(&entry.key, corruption);
            restore.tree.remove(&entry.key).map_err(fail)?;
            restore.tree.insert(&key, &entry.value).map_err(fail)?;
            restore.moved_to = Some(key);
        }
        Damage::Removed => restore.tree.remove(&entry.key).map_err(fail)?,
    }
    read_everything(store);
    plan(store, kind, goal);
    drop(restore);
    Ok(())
}

#[test]
fn a_damaged_entry_is_read_and_planned_over_without_a_panic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = spade_migrations::open(dir.path()).expect("open store");
    store.apply(&scene()).expect("scene");
    // Stores the snapshots the planners read, so that they are among the entries damaged.
    read_everything(&store);
    for kind in PlannerKind::ALL {
        for goal in GOALS {
            plan(&store, kind, goal);
        }
    }
    let entries = entries(&store);
    let count = entries.len();
    let strategy = (0..count, damage(), kind(), 0..GOALS.len());
    run(
        "stored",
        cases(DEFAULT_CASES),
        strategy,
        |(index, damage, kind, goal)| damaged(&store, &entries[index], &damage, kind, GOALS[goal]),
    );
    let report = store.check_consistency().expect("check");
    assert!(report.is_consistent(), "{report:?}");
}
