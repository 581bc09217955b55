//! The exact hierarchical query over the [`Overlay`]: a search inside the start cell, a search
//! inside the goal cell (from the goal poses), a goal-directed search over the overlay between
//! them, then the route unpacked clique by clique through only the cells on the way.
//!
//! Every route it returns is a shortest route of the traversable pose graph with Blocked edges
//! excluded, to the nearest of the goal poses; it finds none exactly when there is none.

use std::collections::HashSet;

use spade_model::{EdgeId, NodeId};

use crate::overlay::search::{GoalSide, OverlayQuery, OverlaySearch, Via, Weights, Zero};
use crate::overlay::{Cell, Overlay};
use crate::search::{Bans, Counters, Goal, Search};
use crate::{PlanError, Result};

/// One move of a route: the pose arrived at and the edge taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Hop {
    pub pose: NodeId,
    pub edge: EdgeId,
    pub cost_m: f64,
    /// Whether the edge may be used now (false only on a route found with statuses ignored).
    pub passable: bool,
}

/// A piece of a found route.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Piece {
    /// Hops already known (inside the start or the goal cell).
    Hops(Vec<Hop>),
    /// Through `cell` from node index `from` to node index `to` at `cost_m`, unpacked on
    /// demand.
    Clique {
        cell: u32,
        from: u32,
        to: u32,
        cost_m: f64,
    },
    /// A crossing edge into another target.
    Cross(Hop),
}

/// A route the query found, before it is unpacked.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Found {
    /// The start pose.
    pub start: NodeId,
    /// The route, in order.
    pub pieces: Vec<Piece>,
    /// Its cost, metres.
    pub cost_m: f64,
    /// The weights it was found over.
    pub weights: Weights,
}

/// What one exact query asks: from a pose of a target to the nearest of some poses of another
/// (or the same) target, over some weights.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Query<'a> {
    pub start_target: NodeId,
    pub start: NodeId,
    pub goal_target: NodeId,
    /// The goal poses.
    pub goals: &'a [NodeId],
    pub weights: Weights,
}

/// What the exact planner's searches keep between queries.
#[derive(Debug, Default)]
pub(crate) struct ExactState {
    start: Search,
    goal: Search,
    unpack: Search,
    overlay: OverlaySearch,
}

/// What one query touched, by step.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct QueryCounters {
    /// The start and goal cells' searches.
    pub cells: Counters,
    /// The overlay search.
    pub overlay: Counters,
    /// Edges of the cells searched (start, goal).
    pub cell_edges: u64,
}

fn weights_of(cell: &Cell, weights: Weights) -> &[f64] {
    match weights {
        Weights::Current => &cell.passable,
        Weights::Base => &cell.base,
    }
}

/// The hops of a cell-graph path read forwards (`nodes[0]` first).
fn forward_hops(cell: &Cell, nodes: &[u32], arcs: &[u32]) -> Vec<Hop> {
    let mut hops = Vec::with_capacity(arcs.len());
    for (step, &arc) in arcs.iter().enumerate() {
        if let Some(&head) = nodes.get(step + 1)
            && let Some(hop) = hop_of(cell, head, arc)
        {
            hops.push(hop);
        }
    }
    hops
}

/// The hops of a cell-graph path read backwards: from `nodes.last()` to `nodes[0]` (a path the
/// goal search found from a goal pose, walked towards that goal).
fn backward_hops(cell: &Cell, nodes: &[u32], arcs: &[u32]) -> Vec<Hop> {
    let mut hops = Vec::with_capacity(arcs.len());
    for step in (0..arcs.len()).rev() {
        if let (Some(&head), Some(&arc)) = (nodes.get(step), arcs.get(step))
            && let Some(hop) = hop_of(cell, head, arc)
        {
            hops.push(hop);
        }
    }
    hops
}

fn hop_of(cell: &Cell, head: u32, arc: u32) -> Option<Hop> {
    let arc = arc as usize;
    Some(Hop {
        pose: NodeId(*cell.graph.node_ids.get(head as usize)?),
        edge: EdgeId(*cell.graph.edge_ids.get(arc)?),
        cost_m: *cell.graph.weights.get(arc)?,
        passable: cell
            .passable
            .get(arc)
            .is_some_and(|weight| weight.is_finite()),
    })
}

/// The cells of the query's start and goal targets.
fn cell_indexes(overlay: &Overlay, query: &Query<'_>) -> Result<(u32, u32)> {
    let start = overlay
        .cell_index(query.start_target)
        .ok_or_else(|| missing_from_overlay(query.start_target))?;
    let goal = overlay
        .cell_index(query.goal_target)
        .ok_or_else(|| missing_from_overlay(query.goal_target))?;
    Ok((start, goal))
}

fn missing_from_overlay(node_id: NodeId) -> PlanError {
    PlanError::Inconsistent {
        node_id,
        reason: "a node the planner's overlay does not hold (it is of another revision)".to_owned(),
    }
}

impl ExactState {
    /// The shortest route of `query`, or `None` when there is none: inside the start cell from
    /// the start, inside the goal cell from the goal poses, then over the overlay between the
    /// start cell's boundary and the goal cell's (or inside the start cell alone, when it is
    /// the goal's and that is cheaper).
    ///
    /// # Errors
    /// [`PlanError::Inconsistent`] when a target or a pose is not in the overlay.
    pub(crate) fn find(
        &mut self,
        overlay: &Overlay,
        query: &Query<'_>,
        counters: &mut QueryCounters,
    ) -> Result<Option<Found>> {
        let (s_index, t_index) = cell_indexes(overlay, query)?;
        let (Some(s_cell), Some(t_cell)) = (overlay.cell(s_index), overlay.cell(t_index)) else {
            return Err(missing_from_overlay(query.start_target));
        };
        let goal_nodes: Vec<u32> = query
            .goals
            .iter()
            .filter_map(|goal| t_cell.index_of(goal.0))
            .collect();
        if goal_nodes.is_empty() {
            return Ok(None);
        }
        let direct =
            self.search_start_cell(s_cell, query, &goal_nodes, s_index == t_index, counters)?;
        if s_index != t_index {
            counters.cell_edges += (t_cell.graph.arc_count() / 2) as u64;
        }
        let goal_side =
            self.search_goal_cell(t_cell, t_index, query.weights, &goal_nodes, counters);
        let sources = self.overlay_sources(overlay, s_cell, s_index);
        let best_known = direct.map_or(f64::INFINITY, |(_, cost)| cost);
        let via_overlay = self.search_overlay(
            overlay,
            query.weights,
            &sources,
            &goal_side,
            best_known,
            counters,
        );
        let (pieces, cost_m) = match (via_overlay, direct) {
            (Some((node, cost)), _) => (self.pieces(overlay, s_cell, t_cell, node)?, cost),
            (None, Some((goal, cost))) => {
                let Some(path) = self.start.path_to(&s_cell.graph, goal) else {
                    return Ok(None);
                };
                let hops = forward_hops(s_cell, &path.nodes, &path.arcs);
                (vec![Piece::Hops(hops)], cost)
            }
            (None, None) => return Ok(None),
        };
        Ok(Some(Found {
            start: query.start,
            pieces,
            cost_m,
            weights: query.weights,
        }))
    }

    /// Settles the start cell from the start pose; when it is also the goal cell (`same`), the
    /// nearest goal pose inside it and its distance.
    fn search_start_cell(
        &mut self,
        s_cell: &Cell,
        query: &Query<'_>,
        goal_nodes: &[u32],
        same: bool,
        counters: &mut QueryCounters,
    ) -> Result<Option<(u32, f64)>> {
        let source = s_cell
            .index_of(query.start.0)
            .ok_or_else(|| missing_from_overlay(query.start))?;
        counters.cell_edges += (s_cell.graph.arc_count() / 2) as u64;
        self.start.settle(
            &s_cell.graph,
            weights_of(s_cell, query.weights),
            &[(source, 0.0)],
            None,
            &mut counters.cells,
        );
        let mut direct: Option<(u32, f64)> = None;
        if same {
            for &goal in goal_nodes {
                let distance = self.start.distance(goal as usize);
                if distance.is_finite() && direct.is_none_or(|(_, best)| distance < best) {
                    direct = Some((goal, distance));
                }
            }
        }
        Ok(direct)
    }

    /// Settles the goal cell from the goal poses: its boundary's distance to the nearest one.
    fn search_goal_cell(
        &mut self,
        t_cell: &Cell,
        t_index: u32,
        weights: Weights,
        goal_nodes: &[u32],
        counters: &mut QueryCounters,
    ) -> GoalSide {
        let goal_sources: Vec<(u32, f64)> = goal_nodes.iter().map(|&goal| (goal, 0.0)).collect();
        self.goal.settle(
            &t_cell.graph,
            weights_of(t_cell, weights),
            &goal_sources,
            None,
            &mut counters.cells,
        );
        GoalSide {
            cell: t_index,
            finish: t_cell
                .boundary
                .iter()
                .map(|&node| self.goal.distance(node as usize))
                .collect(),
        }
    }

    /// The start cell's boundary nodes the start search reached, with their distances.
    fn overlay_sources(&self, overlay: &Overlay, s_cell: &Cell, s_index: u32) -> Vec<(u32, f64)> {
        let s_first = overlay.nodes.first_of(s_index);
        s_cell
            .boundary
            .iter()
            .enumerate()
            .filter_map(|(slot, &node)| {
                let distance = self.start.distance(node as usize);
                let overlay_node = s_first.checked_add(u32::try_from(slot).ok()?)?;
                distance.is_finite().then_some((overlay_node, distance))
            })
            .collect()
    }

    /// The overlay search from `sources` to `goal_side`, goal-directed by the landmarks.
    fn search_overlay(
        &mut self,
        overlay: &Overlay,
        weights: Weights,
        sources: &[(u32, f64)],
        goal_side: &GoalSide,
        best_known: f64,
        counters: &mut QueryCounters,
    ) -> Option<(u32, f64)> {
        if sources.is_empty() || goal_side.finish.iter().all(|f| !f.is_finite()) {
            return None;
        }
        let query = OverlayQuery {
            weights,
            sources,
            goal: Some(goal_side),
            best_known,
        };
        if overlay.landmarks().nodes.is_empty() {
            self.overlay
                .run(overlay, &query, &Zero, &mut counters.overlay)
        } else {
            let potential = overlay.landmarks().potential(overlay, sources, goal_side);
            self.overlay
                .run(overlay, &query, &potential, &mut counters.overlay)
        }
    }

    /// The pieces of the route the overlay search found, ending at overlay node `last`.
    fn pieces(
        &self,
        overlay: &Overlay,
        s_cell: &Cell,
        t_cell: &Cell,
        last: u32,
    ) -> Result<Vec<Piece>> {
        let path = self.overlay.path_to(last);
        let local = |node: u32| -> Option<(u32, &Cell, u32)> {
            let cell_index = overlay.nodes.cell_of(node)?;
            let cell = overlay.cell(cell_index)?;
            let slot = overlay.nodes.slot_of(node)?;
            Some((cell_index, cell, *cell.boundary.get(slot as usize)?))
        };
        let broken = || PlanError::Inconsistent {
            node_id: NodeId(t_cell.target),
            reason: "an overlay path that does not hold together".to_owned(),
        };
        let mut pieces = Vec::with_capacity(path.len() + 2);
        for &(node, via) in &path {
            let (cell_index, cell, index) = local(node).ok_or_else(broken)?;
            match via {
                Via::Source => {
                    let start_path = self
                        .start
                        .path_to(&s_cell.graph, index)
                        .ok_or_else(broken)?;
                    pieces.push(Piece::Hops(forward_hops(
                        s_cell,
                        &start_path.nodes,
                        &start_path.arcs,
                    )));
                }
                Via::Clique { from } => {
                    let (_, _, from_index) = local(from).ok_or_else(broken)?;
                    pieces.push(Piece::Clique {
                        cell: cell_index,
                        from: from_index,
                        to: index,
                        cost_m: self.overlay.distance(node) - self.overlay.distance(from),
                    });
                }
                Via::Crossing { from, arc } => {
                    let from_cell = overlay.nodes.cell_of(from).ok_or_else(broken)?;
                    let crossing = overlay
                        .crossing(from_cell, arc as usize)
                        .ok_or_else(broken)?;
                    pieces.push(Piece::Cross(Hop {
                        pose: NodeId(*cell.graph.node_ids.get(index as usize).ok_or_else(broken)?),
                        edge: EdgeId(crossing.edge),
                        cost_m: crossing.weight,
                        passable: crossing.is_passable(),
                    }));
                }
            }
        }
        let (_, _, exit) = local(last).ok_or_else(broken)?;
        let goal_path = self.goal.path_to(&t_cell.graph, exit).ok_or_else(broken)?;
        pieces.push(Piece::Hops(backward_hops(
            t_cell,
            &goal_path.nodes,
            &goal_path.arcs,
        )));
        Ok(pieces)
    }

    /// The hops of `found` from its start, all of them or, with `segments`, up to its
    /// `segments`-th crossing into another target; with the cells unpacked, counted. Also
    /// whether those are all of them.
    pub(crate) fn unpack(
        &mut self,
        overlay: &Overlay,
        found: &Found,
        segments: Option<usize>,
        unpacked: &mut Counters,
        cells_unpacked: &mut HashSet<u32>,
    ) -> Result<(Vec<Hop>, bool)> {
        let mut hops = Vec::new();
        let mut crossings = 0;
        for (index, piece) in found.pieces.iter().enumerate() {
            match piece {
                Piece::Hops(more) => hops.extend(more.iter().copied()),
                Piece::Cross(hop) => {
                    hops.push(*hop);
                    crossings += 1;
                    let last = index + 1 == found.pieces.len();
                    if segments.is_some_and(|segments| crossings >= segments) && !last {
                        return Ok((hops, false));
                    }
                }
                Piece::Clique { cell, from, to, .. } => {
                    let Some(graph_cell) = overlay.cell(*cell) else {
                        return Err(missing_from_overlay(found.start));
                    };
                    cells_unpacked.insert(*cell);
                    let goal = [Goal {
                        node: *to,
                        finish_cost: 0.0,
                    }];
                    let path = self.unpack.shortest_passable(
                        &graph_cell.graph,
                        weights_of(graph_cell, found.weights),
                        *from,
                        &goal,
                        None,
                        unpacked,
                    );
                    let Some(path) = path else {
                        return Err(PlanError::Inconsistent {
                            node_id: NodeId(graph_cell.target),
                            reason: "a clique entry its cell's graph does not realise".to_owned(),
                        });
                    };
                    hops.extend(forward_hops(graph_cell, &path.nodes, &path.arcs));
                }
            }
        }
        Ok((hops, true))
    }

    /// The route of one segment from `start` (a pose of `start_target`) into `to_target`:
    /// inside the start cell to one of its crossings into `to_target`, and over it, not using
    /// `avoid`; the cheapest such, or `None`.
    ///
    /// # Errors
    /// [`PlanError::Inconsistent`] when a target or the pose is not in the overlay.
    pub(crate) fn segment_into(
        &mut self,
        overlay: &Overlay,
        start_target: NodeId,
        start: NodeId,
        to_target: NodeId,
        avoid: &[EdgeId],
        counters: &mut QueryCounters,
    ) -> Result<Option<Vec<Hop>>> {
        let cell = overlay
            .cell_index(start_target)
            .and_then(|index| overlay.cell(index))
            .ok_or_else(|| missing_from_overlay(start_target))?;
        let source = cell
            .index_of(start.0)
            .ok_or_else(|| missing_from_overlay(start))?;
        let bans = Bans {
            edges: avoid.iter().map(|edge| edge.0).collect(),
            nodes: HashSet::new(),
        };
        let crossings_into = cell
            .crossings
            .iter()
            .filter(|arc| arc.to_target == to_target.0)
            .count();
        counters.cell_edges += (cell.graph.arc_count() / 2 + crossings_into) as u64;
        self.start.settle(
            &cell.graph,
            &cell.passable,
            &[(source, 0.0)],
            Some(&bans),
            &mut counters.cells,
        );
        let mut best: Option<(f64, u32, Hop)> = None;
        for arc in &cell.crossings {
            if arc.to_target != to_target.0 || !arc.is_passable() || bans.edges.contains(&arc.edge)
            {
                continue;
            }
            let Some(exit) = cell.index_of(arc.from) else {
                continue;
            };
            let total = self.start.distance(exit as usize) + arc.weight;
            let better = best.is_none_or(|(known, _, hop)| {
                total < known || (total == known && (arc.to, arc.edge) < (hop.pose.0, hop.edge.0))
            });
            if total.is_finite() && better {
                let hop = Hop {
                    pose: NodeId(arc.to),
                    edge: EdgeId(arc.edge),
                    cost_m: arc.weight,
                    passable: true,
                };
                best = Some((total, exit, hop));
            }
        }
        let Some((_, exit, cross)) = best else {
            return Ok(None);
        };
        let Some(path) = self.start.path_to(&cell.graph, exit) else {
            return Ok(None);
        };
        let mut hops = forward_hops(cell, &path.nodes, &path.arcs);
        hops.push(cross);
        Ok(Some(hops))
    }
}

/// The targets a found route passes, in order: the start's, then each crossing's far side.
pub(crate) fn targets_of(
    found: &Found,
    start_target: NodeId,
    target_of: impl Fn(NodeId) -> Option<NodeId>,
) -> Vec<NodeId> {
    let mut targets = vec![start_target];
    for piece in &found.pieces {
        if let Piece::Cross(hop) = piece
            && let Some(target) = target_of(hop.pose)
        {
            targets.push(target);
        }
    }
    targets
}
