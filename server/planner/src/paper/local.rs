//! The local walk of the paper's planner: inside a level, across levels of one target, across
//! into the next target, down to the terminal pose; and how it repairs a segment it cannot walk
//! (another entry, a Target-Target edge banned and the global route replanned).

use spade_model::read::SceneRead;
use spade_model::{NodeId, Scope};

use super::{
    Advance, Crossing, Hop, Leg, MAX_ENTRY_ATTEMPTS, NoWay, Planned, Walk, cheapest_from, u32_index,
};
use crate::index::distance_sq;
use crate::search::{Bans, Goal, arc_usable, ban_between};
use crate::{PlanError, Result, Terminal};

impl<S: SceneRead> Walk<'_, S> {
    /// The cheapest way inside `level` from `from` to one of `goals` (pose, finish cost).
    fn pose_walk(
        &mut self,
        level: NodeId,
        from: NodeId,
        goals: &[(NodeId, f64)],
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        let graph = self.graph(Scope::Within(level))?;
        let Some(source) = graph.index_of(from).and_then(u32_index) else {
            // A pose without edges in its level: it can only be its own goal.
            let stays = goals.iter().any(|(goal, _)| *goal == from);
            return Ok(stays.then(|| (Vec::new(), from)));
        };
        let goal_slots: Vec<Goal> = goals
            .iter()
            .filter_map(|(goal, finish_cost)| {
                let node = graph.index_of(*goal).and_then(u32_index)?;
                Some(Goal {
                    node,
                    finish_cost: *finish_cost,
                })
            })
            .collect();
        let Some(path) =
            self.search
                .shortest(&graph, source, &goal_slots, None, &mut self.acc.counters)
        else {
            return Ok(None);
        };
        let mut hops = Vec::with_capacity(path.arcs.len());
        for (step, arc) in path.arcs.iter().enumerate() {
            let arc = *arc as usize;
            let hop = path.nodes.get(step + 1).and_then(|head| {
                Some(Hop {
                    pose: graph.node_at(*head as usize)?,
                    edge: graph.edge_at(arc)?,
                    cost_m: graph.weights.get(arc).copied()?,
                })
            });
            let Some(hop) = hop else {
                return Err(PlanError::Inconsistent {
                    node_id: level,
                    reason: "a search path that leaves its level's graph".to_owned(),
                });
            };
            hops.push(hop);
        }
        let reached = hops.last().map_or(from, |hop| hop.pose);
        Ok(Some((hops, reached)))
    }

    /// The passable crossings of `scope` from a pose that `leaves` accepts to one that `enters`
    /// accepts.
    fn crossings(
        &mut self,
        scope: Scope,
        leaves: impl Fn(&Self, NodeId) -> bool,
        enters: impl Fn(&Self, NodeId) -> bool,
    ) -> Result<Vec<Crossing>> {
        let graph = self.graph(scope)?;
        let mut found = Vec::new();
        for slot in 0..graph.node_count() {
            let Some(exit) = graph.node_at(slot) else {
                continue;
            };
            if !leaves(self, exit) {
                continue;
            }
            for arc in graph.arcs(slot) {
                if !arc_usable(&graph, arc) {
                    continue;
                }
                let head = graph.targets.get(arc).copied().unwrap_or(u32::MAX) as usize;
                let (Some(entry), Some(edge), Some(cost_m)) = (
                    graph.node_at(head),
                    graph.edge_at(arc),
                    graph.weights.get(arc).copied(),
                ) else {
                    continue;
                };
                if enters(self, entry) {
                    found.push(Crossing {
                        exit,
                        entry,
                        edge,
                        cost_m,
                    });
                }
            }
        }
        Ok(found)
    }

    /// From `at` in level `from` across one Level-Level step into level `to`: out through the
    /// level's transition pose if it has a passable crossing into `to` and can be reached, else
    /// through the reachable exit whose reach plus crossing is cheapest.
    fn cross_level(
        &mut self,
        from: NodeId,
        at: NodeId,
        to: NodeId,
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        let crossings = self.crossings(
            Scope::between(from, to),
            |walk, pose| walk.level_of(pose) == Some(from),
            |walk, pose| walk.level_of(pose) == Some(to),
        )?;
        let mut goals: Vec<(NodeId, f64)> = Vec::new();
        for crossing in &crossings {
            match goals.iter_mut().find(|(exit, _)| *exit == crossing.exit) {
                Some((_, cost)) => *cost = cost.min(crossing.cost_m),
                None => goals.push((crossing.exit, crossing.cost_m)),
            }
        }
        let transition = self
            .index
            .level(from)
            .and_then(|level| level.transition_pose)
            .and_then(|pose| goals.iter().find(|(exit, _)| *exit == pose).copied());
        let through_transition = match transition {
            Some(goal) => self.pose_walk(from, at, &[goal])?,
            None => None,
        };
        let walked = match through_transition {
            Some(walked) => Some(walked),
            None => self.pose_walk(from, at, &goals)?,
        };
        let Some((mut hops, exit)) = walked else {
            return Ok(None);
        };
        let Some(crossing) = cheapest_from(&crossings, exit) else {
            return Ok(None);
        };
        hops.push(Hop {
            pose: crossing.entry,
            edge: crossing.edge,
            cost_m: crossing.cost_m,
        });
        Ok(Some((hops, crossing.entry)))
    }

    /// Inside `target`, from `at` in level `from` to level `to` along `G_L`, repairing the level
    /// sequence when a crossing cannot be reached. Returns the hops and the pose arrived at.
    fn cross_levels(
        &mut self,
        target: NodeId,
        from: NodeId,
        at: NodeId,
        to: NodeId,
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        if from == to {
            return Ok(Some((Vec::new(), at)));
        }
        if self.no_level_way.contains(&(at, to)) {
            return Ok(None);
        }
        let found = self.level_route(target, from, at, to)?;
        if found.is_none() {
            self.no_level_way.insert((at, to));
        }
        Ok(found)
    }

    /// [`Walk::cross_levels`] without the memo.
    fn level_route(
        &mut self,
        target: NodeId,
        from: NodeId,
        at: NodeId,
        to: NodeId,
    ) -> Result<Option<(Vec<Hop>, NodeId)>> {
        let levels = self.graph(Scope::Within(target))?;
        let (Some(source), Some(goal)) = (
            levels.index_of(from).and_then(u32_index),
            levels.index_of(to).and_then(u32_index),
        ) else {
            return Ok(None);
        };
        let goal = [Goal {
            node: goal,
            finish_cost: 0.0,
        }];
        let mut bans = Bans::default();
        // Every failed attempt bans at least one more Level-Level edge.
        for _ in 0..=levels.arc_count() / 2 {
            let Some(path) =
                self.search
                    .shortest(&levels, source, &goal, Some(&bans), &mut self.acc.counters)
            else {
                return Ok(None);
            };
            let sequence: Vec<NodeId> = path
                .nodes
                .iter()
                .filter_map(|slot| levels.node_at(*slot as usize))
                .collect();
            let mut hops = Vec::new();
            let mut here = at;
            let mut failed = None;
            for (step, pair) in sequence.windows(2).enumerate() {
                let [level, next] = pair else {
                    continue;
                };
                match self.cross_level(*level, here, *next)? {
                    Some((more, arrived)) => {
                        hops.extend(more);
                        here = arrived;
                    }
                    None => {
                        failed = Some(step);
                        break;
                    }
                }
            }
            let Some(step) = failed else {
                return Ok(Some((hops, here)));
            };
            let (Some(&a), Some(&b)) = (path.nodes.get(step), path.nodes.get(step + 1)) else {
                return Ok(None);
            };
            ban_between(&levels, a, b, &mut bans);
        }
        Ok(None)
    }

    /// The local route of the segment `(from, to)`, from `at` in level `level` of `from` into
    /// `to`, not entering any of `banned_entries`. Returns the hops and the pose entered, or the
    /// first local search that failed (the one toward the preferred exit).
    pub(super) fn segment(
        &mut self,
        from: NodeId,
        to: NodeId,
        level: NodeId,
        at: NodeId,
        banned_entries: &[NodeId],
    ) -> Result<Result<(Vec<Hop>, NodeId), NoWay>> {
        let mut crossings = self.crossings(
            Scope::between(from, to),
            |walk, pose| walk.target_of(pose) == Some(from),
            |walk, pose| walk.target_of(pose) == Some(to),
        )?;
        crossings.retain(|crossing| !banned_entries.contains(&crossing.entry));
        if crossings.is_empty() {
            return Ok(Err(NoWay {
                from: at,
                to,
                scope: Scope::between(from, to),
            }));
        }
        let next_at = self
            .index
            .target(to)
            .map_or([f64::NAN; 3], |target| target.position);
        let transition = self
            .index
            .target(from)
            .and_then(|target| target.transition_level);
        let is_exit = |pose: &NodeId| crossings.iter().any(|crossing| crossing.exit == *pose);
        // Exits of the transition level nearest the next target first (k-d tree), then any
        // other level's exits by distance.
        let mut ranked: Vec<NodeId> = transition
            .map(|level| self.index.level_poses_by_distance(level, next_at))
            .unwrap_or_default()
            .into_iter()
            .filter(is_exit)
            .collect();
        let mut others: Vec<(f64, NodeId)> = crossings
            .iter()
            .map(|crossing| crossing.exit)
            .filter(|exit| !ranked.contains(exit))
            .map(|exit| {
                let position = self.index.pose(exit).map(|pose| pose.position);
                let distance = position.map_or(f64::INFINITY, |at| distance_sq(at, next_at));
                (distance, exit)
            })
            .collect();
        others.sort_by(|(da, a), (db, b)| da.total_cmp(db).then(a.cmp(b)));
        others.dedup_by_key(|(_, exit)| *exit);
        ranked.extend(others.into_iter().map(|(_, exit)| exit));

        let mut first_failure = None;
        for exit in ranked {
            let exit_level = self.level_of_pose(exit)?;
            let Some((mut hops, here)) = self.cross_levels(from, level, at, exit_level)? else {
                first_failure.get_or_insert(NoWay {
                    from: at,
                    to: exit_level,
                    scope: Scope::Within(from),
                });
                continue;
            };
            let Some((more, _)) = self.pose_walk(exit_level, here, &[(exit, 0.0)])? else {
                first_failure.get_or_insert(NoWay {
                    from: here,
                    to: exit,
                    scope: Scope::Within(exit_level),
                });
                continue;
            };
            hops.extend(more);
            let Some(crossing) = cheapest_from(&crossings, exit) else {
                continue;
            };
            hops.push(Hop {
                pose: crossing.entry,
                edge: crossing.edge,
                cost_m: crossing.cost_m,
            });
            return Ok(Ok((hops, crossing.entry)));
        }
        Ok(Err(first_failure.unwrap_or(NoWay {
            from: at,
            to,
            scope: Scope::between(from, to),
        })))
    }

    /// Inside the terminal target, from `at` in `level` down to the terminal level and pose.
    fn terminal_walk(
        &mut self,
        terminal: &Terminal,
        level: NodeId,
        at: NodeId,
    ) -> Result<Result<(Vec<Hop>, NodeId), NoWay>> {
        let target = terminal.target;
        let Some((mut hops, here)) = self.cross_levels(target, level, at, terminal.level)? else {
            return Ok(Err(NoWay {
                from: at,
                to: terminal.level,
                scope: Scope::Within(target),
            }));
        };
        let Some(pose) = terminal.pose else {
            return Ok(Ok((hops, here)));
        };
        let Some((more, reached)) = self.pose_walk(terminal.level, here, &[(pose, 0.0)])? else {
            return Ok(Err(NoWay {
                from: here,
                to: pose,
                scope: Scope::Within(terminal.level),
            }));
        };
        hops.extend(more);
        Ok(Ok((hops, reached)))
    }

    /// The walk's next move from `at` (in `level`) at `position` of the global route: the
    /// segment into the next target, or the terminal walk in the last one.
    pub(super) fn advance(
        &mut self,
        planned: &Planned,
        position: usize,
        level: NodeId,
        at: NodeId,
        terminal: &Terminal,
        banned_entries: &[NodeId],
    ) -> Result<Result<Advance, NoWay>> {
        let (Some(&from), next) = (
            planned.targets.get(position),
            planned.targets.get(position + 1),
        ) else {
            return Err(PlanError::Inconsistent {
                node_id: terminal.target,
                reason: "a walk past the end of its global route".to_owned(),
            });
        };
        Ok(match next {
            Some(&to) => self
                .segment(from, to, level, at, banned_entries)?
                .map(|(hops, entry)| Advance::Into { hops, entry }),
            None => self
                .terminal_walk(terminal, level, at)?
                .map(|(hops, final_pose)| Advance::Arrived { hops, final_pose }),
        })
    }

    /// The walk could not go on from the entry pose the last segment chose: redoes that segment
    /// into its other entry poses (at most [`MAX_ENTRY_ATTEMPTS`]) until one lets the walk go
    /// on. Returns the redone segment and the move it allows.
    pub(super) fn other_entry(
        &mut self,
        planned: &Planned,
        legs: &[Leg],
        terminal: &Terminal,
    ) -> Result<Option<(Leg, Advance)>> {
        let Some(previous) = legs.last() else {
            return Ok(None);
        };
        let mut banned = vec![previous.entry];
        for _ in 0..MAX_ENTRY_ATTEMPTS {
            let redone = self.segment(
                previous.from_target,
                previous.to_target,
                previous.start_level,
                previous.start,
                &banned,
            )?;
            let Ok((hops, entry)) = redone else {
                return Ok(None);
            };
            let entry_level = self.level_of_pose(entry)?;
            if let Ok(next) =
                self.advance(planned, legs.len(), entry_level, entry, terminal, &[])?
            {
                let leg = Leg {
                    hops,
                    entry,
                    entry_level,
                    ..previous.clone()
                };
                return Ok(Some((leg, next)));
            }
            banned.push(entry);
        }
        Ok(None)
    }

    /// Bans the Target-Target edge the walk could not get along (for a failed terminal walk,
    /// the edge into the terminal target) and replans the rest of the global route from its
    /// first target. Where no route is left from there, steps back a segment and bans the edge
    /// into that target. Every ban counts against `max_replans`. Returns the target it gave up
    /// at, if it did.
    pub(super) fn replan(
        &mut self,
        planned: &mut Planned,
        legs: &mut Vec<Leg>,
        bans: &mut Bans,
        replans: &mut usize,
        max_replans: usize,
        terminal_target: NodeId,
    ) -> Result<Option<NodeId>> {
        let mut position = legs.len();
        if planned.targets.get(position + 1).is_none() {
            let Some(previous) = position.checked_sub(1) else {
                return Ok(planned.targets.get(position).copied());
            };
            position = previous;
        }
        loop {
            let (Some(&from), Some(&to)) = (
                planned.targets.get(position),
                planned.targets.get(position + 1),
            ) else {
                return Ok(Some(terminal_target));
            };
            *replans += 1;
            if *replans > max_replans {
                return Ok(Some(from));
            }
            let graph = self.graph(Scope::Global)?;
            if let (Some(a), Some(b)) = (
                graph.index_of(from).and_then(u32_index),
                graph.index_of(to).and_then(u32_index),
            ) {
                ban_between(&graph, a, b, bans);
            }
            if let Some((tail, tail_costs)) = self
                .global(from, terminal_target, 0, bans)?
                .into_iter()
                .next()
            {
                planned.targets.truncate(position);
                planned.targets.extend(tail);
                planned.hop_costs.truncate(position);
                planned.hop_costs.extend(tail_costs);
                legs.truncate(position);
                return Ok(None);
            }
            let Some(previous) = position.checked_sub(1) else {
                return Ok(Some(from));
            };
            position = previous;
        }
    }
}
