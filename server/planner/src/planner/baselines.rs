//! The kinds kept to compare against: the paper's walk and the flat baselines.

use std::sync::Arc;
use std::time::Instant;

use spade_model::read::SceneRead;
use spade_model::{EdgeId, NodeId};

use super::{Planner, micros_since, split_by_target};
use crate::exact::{Query, QueryCounters};
use crate::overlay::search::Weights;
use crate::paper::{Walk, route_pose};
use crate::resolve::terminal_poses;
use crate::route::{Route, Segment, Step, StepStats, Touched};
use crate::search::Counters;
use crate::{
    Destination, FlatGraph, Localized, NoPathReason, PlanError, PlanOptions, PlannerKind, Result,
    Terminal, scene_error,
};

impl Planner {
    /// The paper's walk; a walk that gives up is told apart from a map with no route by the
    /// exact planner's overlay (built for it on its first failure).
    pub(super) fn plan_paper<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        terminal: &Terminal,
        options: &PlanOptions,
    ) -> Result<Route> {
        let started = Instant::now();
        let mut walk = Walk::new(scene, &self.index, &mut self.search);
        let planned = walk.plan(
            start,
            terminal,
            options.alternatives,
            options.max_replans,
            options.eager_segments,
        );
        self.last = walk.total();
        self.last.micros = micros_since(started);
        let steps = walk.into_steps();
        let outcome = match planned {
            Ok(outcome) => outcome,
            Err(PlanError::NoPath {
                reason: NoPathReason::WalkGaveUp { scope },
                ..
            }) => return Err(self.paper_failure(scene, start, terminal, scope)),
            Err(other) => return Err(other),
        };
        let cost_m = outcome.segments.iter().map(Segment::cost_m).sum();
        Ok(Route {
            planner: self.kind,
            start: *start,
            terminal: Terminal {
                pose: outcome.final_pose.or(terminal.pose),
                ..*terminal
            },
            complete: outcome.final_pose.is_some(),
            targets: outcome.targets,
            global_cost_m: outcome.global_cost_m,
            alternatives: outcome.alternatives,
            segments: outcome.segments,
            cost_m,
            steps,
            micros: 0,
        })
    }

    /// Why the paper walk found nothing: it gave up in `scope` although a route exists, or
    /// there is none (and then why, as every kind says it).
    fn paper_failure<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        terminal: &Terminal,
        scope: spade_model::Scope,
    ) -> PlanError {
        let explained = (|| -> Result<PlanError> {
            let goals = terminal_poses(&self.index, terminal)?;
            let overlay = self.current_overlay(scene)?;
            let mut counters = QueryCounters::default();
            let found = self.exact.find(
                &overlay,
                &Query {
                    start_target: start.target,
                    start: start.pose,
                    goal_target: terminal.target,
                    goals: &goals,
                    weights: Weights::Current,
                },
                &mut counters,
            )?;
            Ok(match found {
                Some(_) => PlanError::NoPath {
                    from: start.pose,
                    to: Destination::of(terminal),
                    reason: NoPathReason::WalkGaveUp { scope },
                },
                None => self.explain_exact(&overlay, start, terminal, &goals)?,
            })
        })();
        explained.unwrap_or_else(|error| error)
    }

    /// The paper walk's segment into `to_target`, as it plans each segment.
    pub(super) fn segment_paper<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        to_target: NodeId,
        avoid_edges: &[EdgeId],
    ) -> Result<Route> {
        let started = Instant::now();
        let mut walk = Walk::new(scene, &self.index, &mut self.search).avoiding(avoid_edges);
        let planned = walk.segment_only(start, to_target);
        self.last = walk.total();
        self.last.micros = micros_since(started);
        let segment = planned?;
        let entry = segment.poses.last().map(|pose| pose.pose);
        let level = self
            .index
            .target(to_target)
            .and_then(|target| target.transition_level)
            .unwrap_or(start.level);
        Ok(Route::into_next_target(
            self.kind,
            start,
            to_target,
            level,
            entry,
            segment.cost_m(),
            vec![segment],
            walk.into_steps(),
        ))
    }

    /// A flat baseline's one search over its pose-layer graph.
    pub(super) fn plan_flat<S: SceneRead>(
        &mut self,
        scene: &S,
        start: &Localized,
        terminal: &Terminal,
        avoid_edges: &[EdgeId],
    ) -> Result<Route> {
        let started = Instant::now();
        let flat = self.current_flat(scene)?;
        let goals = terminal_poses(&self.index, terminal)?;
        let mut counters = Counters::default();
        let found = flat.shortest(
            &mut self.search,
            start.pose,
            &goals,
            avoid_edges,
            &mut counters,
        );
        let touched = Touched {
            graphs_loaded: 1,
            nodes_settled: counters.settled,
            edges_relaxed: counters.relaxed,
            edges_exposed: flat.edge_count() as u64,
            micros: micros_since(started),
        };
        self.last = touched;
        let Some(path) = found else {
            return Err(PlanError::NoPath {
                from: start.pose,
                to: Destination::of(terminal),
                reason: flat.explain(&mut self.search, start.pose, &goals),
            });
        };
        let mut poses = Vec::with_capacity(path.poses.len());
        for (pose, via) in path.poses {
            poses.push(route_pose(&self.index, pose, via)?);
        }
        let final_pose = poses.last().map_or(start.pose, |pose| pose.pose);
        let cost_m = poses.iter().map(|pose| pose.edge_cost_m).sum();
        let segments = split_by_target(&poses, terminal.target, true);
        let targets = segments.iter().map(|segment| segment.from_target).collect();
        Ok(Route {
            planner: self.kind,
            start: *start,
            terminal: Terminal {
                pose: Some(final_pose),
                ..*terminal
            },
            complete: true,
            targets,
            global_cost_m: 0.0,
            alternatives: Vec::new(),
            segments,
            cost_m,
            steps: vec![StepStats {
                step: Step::Flat,
                touched,
                scopes_loaded: Vec::new(),
            }],
            micros: 0,
        })
    }

    /// A flat baseline's graph for the scene's current revision, rebuilt if the scene moved on
    /// since it was built (or built, should the planner have none).
    fn current_flat<S: SceneRead>(&mut self, scene: &S) -> Result<Arc<FlatGraph>> {
        let revision = scene.revision().map_err(scene_error)?;
        if let Some(flat) = &self.flat
            && flat.revision() == revision
        {
            return Ok(flat.clone());
        }
        let subsampled = self.kind == PlannerKind::FlatSubsampled;
        let rebuilt = Arc::new(FlatGraph::build(scene, &self.index, subsampled)?);
        self.flat = Some(rebuilt.clone());
        Ok(rebuilt)
    }
}
