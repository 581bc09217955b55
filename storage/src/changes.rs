//! What changed after a revision, read back from the change records: the scopes of the edges a
//! revision changed and the scopes its nodes are members of, before and after. A planner's
//! overlay updates only what these touch ([`spade_model::read::SceneRead::changes_since`]).

use std::collections::{BTreeSet, HashMap};

use spade_model::read::SceneChanges;
use spade_model::{Edge, NodeId, RelationKind, Scope, TaskMode};

use crate::batch::ChangeRecord;
use crate::{Result, Store, keys};

/// The most revisions [`Store::changes_since`] reads back: beyond, it answers `None` and the
/// caller rebuilds, which then costs less than reading the records.
pub const MAX_CHANGES_READ: u64 = 4096;

impl Store {
    /// The scopes touched by every revision after `revision` up to the current one; `None` when
    /// that is more than [`MAX_CHANGES_READ`] revisions or a change record is missing (a store
    /// migrated from before records were kept).
    ///
    /// An edge's scope is worked out from its ends' parents as they are now, or as the records
    /// give them for nodes since deleted; a node that moved is listed under both its parents, so
    /// whoever updates from these rereads both.
    ///
    /// # Errors
    /// As [`Store::change`] and [`Store::node`].
    pub fn changes_since(&self, revision: u64) -> Result<Option<SceneChanges>> {
        let current = self.revision()?;
        if revision >= current {
            return Ok(Some(SceneChanges {
                revision: current,
                ..SceneChanges::default()
            }));
        }
        if current - revision > MAX_CHANGES_READ {
            return Ok(None);
        }
        let mut records = Vec::new();
        for at in revision + 1..=current {
            match self.change(at)? {
                Some(record) => records.push(record),
                None => return Ok(None),
            }
        }
        // Parents of nodes deleted since, from their last recorded value.
        let mut recorded_parent: HashMap<NodeId, Option<NodeId>> = HashMap::new();
        for record in &records {
            for change in &record.nodes {
                if let Some(node) = change.before.as_ref().or(change.after.as_ref()) {
                    recorded_parent.entry(node.id).or_insert(node.parent);
                }
            }
        }
        let mut parent_cache: HashMap<NodeId, Option<NodeId>> = HashMap::new();
        let mut edge_scopes = BTreeSet::new();
        let mut member_scopes = BTreeSet::new();
        for record in &records {
            self.record_scopes(
                record,
                &recorded_parent,
                &mut parent_cache,
                &mut edge_scopes,
                &mut member_scopes,
            )?;
        }
        Ok(Some(SceneChanges {
            revision: current,
            edge_scopes: edge_scopes.into_iter().collect(),
            member_scopes: member_scopes.into_iter().collect(),
        }))
    }

    fn record_scopes(
        &self,
        record: &ChangeRecord,
        recorded_parent: &HashMap<NodeId, Option<NodeId>>,
        parent_cache: &mut HashMap<NodeId, Option<NodeId>>,
        edge_scopes: &mut BTreeSet<Scope>,
        member_scopes: &mut BTreeSet<Scope>,
    ) -> Result<()> {
        for change in &record.nodes {
            for node in [&change.before, &change.after].into_iter().flatten() {
                member_scopes.insert(node.member_of());
            }
        }
        for change in &record.edges {
            for edge in [&change.before, &change.after].into_iter().flatten() {
                if let Some(scope) = self.scope_now(edge, recorded_parent, parent_cache)? {
                    edge_scopes.insert(scope);
                }
            }
        }
        Ok(())
    }

    /// The scope of `edge` with its ends' parents as they are now (or as last recorded).
    fn scope_now(
        &self,
        edge: &Edge,
        recorded_parent: &HashMap<NodeId, Option<NodeId>>,
        cache: &mut HashMap<NodeId, Option<NodeId>>,
    ) -> Result<Option<Scope>> {
        let mut ancestry = |node: NodeId| -> Result<Vec<NodeId>> {
            let mut chain = vec![node];
            let mut at = node;
            while chain.len() <= spade_model::Layer::ALL.len() {
                let parent = match cache.get(&at) {
                    Some(parent) => *parent,
                    None => {
                        let parent = match self.node(at)? {
                            Some(node) => node.parent,
                            None => recorded_parent.get(&at).copied().flatten(),
                        };
                        cache.insert(at, parent);
                        parent
                    }
                };
                let Some(parent) = parent else { break };
                chain.push(parent);
                at = parent;
            }
            Ok(chain)
        };
        let src = ancestry(edge.src)?;
        let dst = ancestry(edge.dst)?;
        Ok(Scope::of_edge(&src, &dst))
    }

    /// Every crossing scope ([`Scope::Between`]) that holds an edge of `mode`'s relations,
    /// sorted: one pass over the scopes index, and one seek into the projection index per
    /// crossing scope and relation.
    ///
    /// # Errors
    /// [`crate::Error::Engine`] on an I/O failure.
    pub fn crossing_scopes(&self, mode: TaskMode) -> Result<Vec<Scope>> {
        let mut scopes = Vec::new();
        let between = keys::scope(Scope::Between(NodeId(0), NodeId(0)));
        let prefix = between.get(..1).unwrap_or(&[]);
        for key in self.trees.scope_rev.scan_prefix(prefix).keys() {
            let key = key?;
            let Some((scope @ Scope::Between(..), _)) = keys::split_scope(&key) else {
                continue;
            };
            if self.holds_any(scope, mode.relations())? {
                scopes.push(scope);
            }
        }
        scopes.sort_unstable();
        Ok(scopes)
    }

    fn holds_any(&self, scope: Scope, relations: &[RelationKind]) -> Result<bool> {
        for &relation in relations {
            let prefix = keys::projection_prefix(scope, relation);
            if self
                .trees
                .projection
                .scan_prefix(prefix)
                .keys()
                .next()
                .transpose()?
                .is_some()
            {
                return Ok(true);
            }
        }
        Ok(false)
    }
}
