//! The consistency check of every index against the primary data, and the index rebuild.

use std::collections::{BTreeMap, HashMap};

use spade_model::{Edge, Node, NodeId, Scope};

use crate::batch::{IndexEntry, edge_index_entries, node_index_entries};
use crate::codec::decode;
use crate::keys::{self, meta, tree};
use crate::{Counts, Result, Store};

/// Index trees derived from the primary `nodes` and `edges` trees.
const INDEX_TREES: [&str; 5] = [
    tree::CHILDREN,
    tree::NAMES,
    tree::CLASSES,
    tree::INCIDENCE,
    tree::PROJECTION,
];

/// Mismatches listed in a report, per index; the counts are always complete.
const LISTED_PER_INDEX: usize = 20;

/// One index entry that disagrees with the primary data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IndexMismatch {
    /// The index tree.
    pub index: &'static str,
    /// The key.
    pub key: Vec<u8>,
    /// `missing`, `extra` or `wrong value`.
    pub problem: &'static str,
}

/// What [`Store::check_consistency`] found.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ConsistencyReport {
    /// Nodes read.
    pub nodes: u64,
    /// Edges read.
    pub edges: u64,
    /// Mismatching entries per index tree (every index listed, zeros included).
    pub mismatches_per_index: BTreeMap<&'static str, u64>,
    /// The first mismatches of each index.
    pub mismatches: Vec<IndexMismatch>,
    /// Problems of the primary data itself: a node whose parent is missing, an edge whose end
    /// is missing, counters that disagree with the data.
    pub problems: Vec<String>,
}

impl ConsistencyReport {
    /// Whether everything agrees.
    pub fn is_consistent(&self) -> bool {
        self.problems.is_empty() && self.mismatches_per_index.values().all(|&count| count == 0)
    }
}

/// Sorted (key, value) entries per index tree.
type EntriesByTree = BTreeMap<&'static str, Vec<(Vec<u8>, Vec<u8>)>>;

/// Every index entry and the counts, recomputed from the primary data.
struct Expected {
    entries: EntriesByTree,
    counts: Counts,
    scopes: Vec<Scope>,
    problems: Vec<String>,
    nodes: u64,
    edges: u64,
}

fn recompute(store: &Store) -> Result<Expected> {
    let mut entries: EntriesByTree = BTreeMap::new();
    let mut push =
        |(tree, key, value): IndexEntry| entries.entry(tree).or_default().push((key, value));
    let mut counts = Counts::default();
    let mut parents: HashMap<NodeId, Option<NodeId>> = HashMap::new();
    let mut problems = Vec::new();
    let mut nodes = 0;
    for node in store.nodes() {
        let node: Node = node?;
        nodes += 1;
        counts.add_node(node.layer());
        parents.insert(node.id, node.parent);
        node_index_entries(&node).into_iter().for_each(&mut push);
    }
    for (&node_id, parent) in &parents {
        if let Some(parent) = parent
            && !parents.contains_key(parent)
        {
            problems.push(format!("node {node_id}: parent {parent} does not exist"));
        }
    }
    let ancestry =
        |node_id: NodeId| Scope::ancestry(node_id, |node| parents.get(&node).copied().flatten());
    let mut scopes = Vec::new();
    let mut edges = 0;
    for entry in store.trees().edges.iter() {
        let (key, value) = entry?;
        let edge: Edge = decode(&value, &|| format!("edge key {key:?}"))?;
        edges += 1;
        counts.add_edge(edge.relation.kind());
        for (end, node_id) in [("src", edge.src), ("dst", edge.dst)] {
            if !parents.contains_key(&node_id) {
                problems.push(format!(
                    "edge {}: {end} node {node_id} does not exist",
                    edge.id
                ));
            }
        }
        let Some(scope) = Scope::of_edge(&ancestry(edge.src), &ancestry(edge.dst)) else {
            problems.push(format!("edge {}: is a self-loop", edge.id));
            continue;
        };
        scopes.push(scope);
        edge_index_entries(&edge, scope, value.to_vec())
            .into_iter()
            .for_each(&mut push);
    }
    for list in entries.values_mut() {
        list.sort_unstable();
    }
    scopes.sort_unstable();
    scopes.dedup();
    Ok(Expected {
        entries,
        counts,
        scopes,
        problems,
        nodes,
        edges,
    })
}

impl Store {
    /// Recomputes every index from the primary data and compares it with the stored one,
    /// entry by entry, and the counters with the data.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure, [`crate::Error::Corrupt`] if a primary
    /// value does not decode.
    pub fn check_consistency(&self) -> Result<ConsistencyReport> {
        // No batch may commit between reading the primary data and the indexes.
        let _writer = self.lock_writer();
        let expected = recompute(self)?;
        let mut report = ConsistencyReport {
            nodes: expected.nodes,
            edges: expected.edges,
            problems: expected.problems,
            ..ConsistencyReport::default()
        };
        let stored_counts = self.counts()?;
        if stored_counts != expected.counts {
            report.problems.push(format!(
                "counters {stored_counts:?} disagree with the data {:?}",
                expected.counts
            ));
        }
        let empty = Vec::new();
        for index in INDEX_TREES {
            let want = expected.entries.get(index).unwrap_or(&empty);
            let mut found = 0u64;
            let mut note = |key: &[u8], problem: &'static str| {
                found += 1;
                if found as usize <= LISTED_PER_INDEX {
                    report.mismatches.push(IndexMismatch {
                        index,
                        key: key.to_vec(),
                        problem,
                    });
                }
            };
            let tree = self.raw().tree(index)?;
            let mut want_iter = want.iter().peekable();
            for entry in tree.iter() {
                let (key, value) = entry?;
                while let Some((want_key, _)) = want_iter.next_if(|(want_key, _)| *want_key < key) {
                    note(want_key, "missing");
                }
                match want_iter.next_if(|(want_key, _)| *want_key == key) {
                    Some((_, want_value)) if *want_value == value => {}
                    Some(_) => note(&key, "wrong value"),
                    None => note(&key, "extra"),
                }
            }
            for (want_key, _) in want_iter {
                note(want_key, "missing");
            }
            report.mismatches_per_index.insert(index, found);
        }
        Ok(report)
    }

    /// Rebuilds every index, the counters and the snapshots from the primary data. Runs under
    /// the write lock; a crash midway leaves a marker that makes the next open rebuild again.
    ///
    /// # Errors
    /// As [`Store::check_consistency`].
    pub fn rebuild_indexes(&self) -> Result<()> {
        // Projections and snapshots would read the trees half rebuilt: keep them out. (Lock
        // order, everywhere: maintenance before writer.)
        let _exclusive = self.lock_exclusive();
        let _writer = self.lock_writer();
        let meta_tree = self.raw().tree(tree::META)?;
        meta_tree.insert(meta::REBUILDING, &[1])?;
        self.raw().flush()?;
        let expected = recompute(self)?;
        // Caches go too: whatever damage made a rebuild necessary may have reached them.
        for index in INDEX_TREES {
            self.raw().tree(index)?.clear()?;
        }
        for cache in [tree::SNAPSHOTS, tree::DERIVED] {
            self.raw().cache_tree(cache)?.clear()?;
        }
        for (index, entries) in expected.entries {
            let tree = self.raw().tree(index)?;
            for chunk in entries.chunks(10_000) {
                tree.apply(
                    chunk
                        .iter()
                        .map(|(key, value)| (key.clone(), Some(value.clone()))),
                )?;
            }
        }
        // Every stored snapshot is gone; stamp each scope so that readers rebuild theirs.
        let revision = self.revision()?;
        let scope_rev = self.raw().tree(tree::SCOPE_REV)?;
        scope_rev.clear()?;
        for chunk in expected.scopes.chunks(10_000) {
            scope_rev.apply(
                chunk
                    .iter()
                    .map(|scope| (keys::scope(*scope), Some(revision.to_be_bytes().to_vec()))),
            )?;
        }
        meta_tree.insert(meta::COUNTS, &expected.counts.to_bytes())?;
        meta_tree.remove(meta::REBUILDING)?;
        self.graph_cache()
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clear();
        self.wrote();
        self.raw().flush()
    }
}
