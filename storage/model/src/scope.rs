//! Scopes: which local graph an edge belongs to.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::NodeId;

/// A local graph of the 3DLSG, the unit the store projects and the planner loads.
///
/// * [`Scope::Global`]: the graph of the Targets, `G_T`.
/// * [`Scope::Within`]: the local graph nested in one node (`G_L` of a Target, `G_P` of a
///   Level, `G_F` of a Pose), with the edges between that node and its members.
/// * [`Scope::Between`]: the edges that cross from the local graphs of one node into those of
///   a sibling: the pose-to-pose crossings that realise a Level-Level edge (between two Levels
///   of one Target) or a Target-Target edge (between the Level-0 poses of two Targets). The
///   planner refining the segment `(a, b)` loads exactly these crossings. The pair is ordered,
///   smaller id first; build it with [`Scope::between`].
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[serde(rename_all = "snake_case")]
pub enum Scope {
    /// The global Target graph.
    Global,
    /// The local graph nested in this node.
    Within(NodeId),
    /// The crossings between the local graphs nested in these two sibling nodes.
    Between(NodeId, NodeId),
}

impl Scope {
    /// The crossing scope of two siblings, in canonical (ascending) order.
    pub fn between(a: NodeId, b: NodeId) -> Scope {
        if a <= b {
            Scope::Between(a, b)
        } else {
            Scope::Between(b, a)
        }
    }

    /// A node's ancestry as [`Scope::of_edge`] takes it: the node first, then each parent as
    /// `parent_of` gives it, at most one per layer above (a cycle in bad data stops there).
    pub fn ancestry(node: NodeId, parent_of: impl Fn(NodeId) -> Option<NodeId>) -> Vec<NodeId> {
        let mut chain = vec![node];
        while let Some(parent) = chain.last().and_then(|&last| parent_of(last)) {
            if chain.len() > crate::Layer::ALL.len() {
                break;
            }
            chain.push(parent);
        }
        chain
    }

    /// The scope of an edge joining `a` and `b`, given each end's ancestry, the node itself
    /// first and its Target last (`[pose, level, target]`).
    ///
    /// * Both ends members of one local graph: that graph.
    /// * One end an ancestor of the other: the ancestor's local graph (`Within(ancestor)`).
    /// * Otherwise: `Between(x, y)`, where `x` and `y` are the distinct sibling ancestors of the
    ///   two ends just below their lowest common ancestor.
    ///
    /// Returns `None` for an empty ancestry or a self-loop (`a == b`).
    pub fn of_edge(a_ancestry: &[NodeId], b_ancestry: &[NodeId]) -> Option<Scope> {
        let a_path: Vec<NodeId> = a_ancestry.iter().rev().copied().collect();
        let b_path: Vec<NodeId> = b_ancestry.iter().rev().copied().collect();
        if a_path.is_empty() || b_path.is_empty() || a_path == b_path {
            return None;
        }
        let common = a_path
            .iter()
            .zip(&b_path)
            .take_while(|(x, y)| x == y)
            .count();
        let siblings = common + 1 == a_path.len() && common + 1 == b_path.len();
        if siblings {
            return Some(match common {
                0 => Scope::Global,
                _ => Scope::Within(a_path[common - 1]),
            });
        }
        if common == a_path.len() {
            return Some(Scope::Within(a_path[common - 1]));
        }
        if common == b_path.len() {
            return Some(Scope::Within(b_path[common - 1]));
        }
        Some(Scope::between(a_path[common], b_path[common]))
    }
}

impl fmt::Display for Scope {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Scope::Global => f.write_str("global"),
            Scope::Within(node) => write!(f, "within:{node}"),
            Scope::Between(a, b) => write!(f, "between:{a}:{b}"),
        }
    }
}

/// The error of parsing a [`Scope`] from text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScopeParseError(pub String);

impl fmt::Display for ScopeParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid scope {:?}: expected `global`, `within:<node id>` or `between:<node id>:<node id>`",
            self.0
        )
    }
}

impl std::error::Error for ScopeParseError {}

impl FromStr for Scope {
    type Err = ScopeParseError;

    /// Parses what [`Scope`]'s `Display` writes.
    fn from_str(text: &str) -> Result<Scope, ScopeParseError> {
        let error = || ScopeParseError(text.to_owned());
        let id = |part: &str| part.parse::<u64>().map(NodeId).map_err(|_| error());
        let parts: Vec<&str> = text.split(':').collect();
        match parts.as_slice() {
            ["global"] => Ok(Scope::Global),
            ["within", node] => Ok(Scope::Within(id(node)?)),
            ["between", a, b] => {
                let (a, b) = (id(a)?, id(b)?);
                if a == b {
                    return Err(error());
                }
                Ok(Scope::between(a, b))
            }
            _ => Err(error()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(raw: &[u64]) -> Vec<NodeId> {
        raw.iter().copied().map(NodeId).collect()
    }

    #[test]
    fn siblings_share_their_parents_graph() {
        // two poses of level 2 of target 1
        assert_eq!(
            Scope::of_edge(&ids(&[10, 2, 1]), &ids(&[11, 2, 1])),
            Some(Scope::Within(NodeId(2)))
        );
        assert_eq!(Scope::of_edge(&ids(&[1]), &ids(&[5])), Some(Scope::Global));
    }

    #[test]
    fn parent_child_edges_live_in_the_parents_graph() {
        assert_eq!(
            Scope::of_edge(&ids(&[1]), &ids(&[2, 1])),
            Some(Scope::Within(NodeId(1)))
        );
        assert_eq!(
            Scope::of_edge(&ids(&[100, 10, 2, 1]), &ids(&[10, 2, 1])),
            Some(Scope::Within(NodeId(10)))
        );
    }

    #[test]
    fn crossings_belong_to_the_sibling_pair_they_realise() {
        // poses in two levels of one target
        assert_eq!(
            Scope::of_edge(&ids(&[10, 3, 1]), &ids(&[20, 2, 1])),
            Some(Scope::Between(NodeId(2), NodeId(3)))
        );
        // level-0 poses of two targets
        assert_eq!(
            Scope::of_edge(&ids(&[10, 2, 7]), &ids(&[20, 3, 4])),
            Some(Scope::Between(NodeId(4), NodeId(7)))
        );
    }

    #[test]
    fn self_loops_and_empty_ancestries_have_no_scope() {
        assert_eq!(Scope::of_edge(&ids(&[2, 1]), &ids(&[2, 1])), None);
        assert_eq!(Scope::of_edge(&[], &ids(&[2, 1])), None);
    }

    #[test]
    fn display_parses_back() {
        for scope in [
            Scope::Global,
            Scope::Within(NodeId(42)),
            Scope::between(NodeId(9), NodeId(3)),
        ] {
            assert_eq!(scope.to_string().parse::<Scope>(), Ok(scope));
        }
        assert!("between:3:3".parse::<Scope>().is_err());
        assert!("between:3:03".parse::<Scope>().is_err());
        assert!("within:x".parse::<Scope>().is_err());
    }
}
