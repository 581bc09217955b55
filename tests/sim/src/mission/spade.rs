//! The spade strategy's runner: a [`Navigation`] session per goal. After each call of the
//! session the runner waits for the status writes whose routes it was given
//! ([`Navigation::take_pending_durable`]), as a host does beside the robot driving on.

use std::collections::{BTreeMap, BTreeSet};

use spade_model::read::SceneWrite;
use spade_navigation::{Navigation, NavigationConfig, Obstruction, Outcome};
use spade_planner::Planner;

use super::{GoalOutcome, Mission, SimError};

impl Mission<'_> {
    /// Goes to `goal` with a [`Navigation`] session, reporting each obstruction as the robot
    /// comes within sensor range of it; returns how the goal ended and the planner back.
    pub(super) fn spade_goal<S: SceneWrite>(
        &mut self,
        scene: &mut S,
        planner: Planner,
        goal_index: usize,
        goal: &str,
    ) -> Result<(GoalOutcome, Planner), SimError> {
        let mut nav_config = NavigationConfig::for_robot(self.config.robot);
        nav_config.map = self.config.map;
        nav_config.search.max_expansions = self.config.detour_max_expansions;
        let [x, y, z] = self.robot.position_m();
        let mut navigation = Navigation::start(scene, planner, nav_config, goal, [x, y, z, 0.0])?;
        // Per event step of the session: microseconds until its write was durable.
        let mut durable = BTreeMap::new();
        settle(scene, &mut navigation, &mut durable)?;
        let mut logged = 0;
        let mut seen = BTreeSet::new();
        let mut waypoints: Vec<[f64; 3]> = Vec::new();
        let mut steps = 0;
        self.robot.anchor();
        loop {
            // The log so far, stamped with this step.
            for event in navigation.events().get(logged..).unwrap_or(&[]) {
                let kind = event.kind.clone();
                self.push(
                    goal_index,
                    kind,
                    event.edges_exposed,
                    event.micros,
                    event.timing,
                    event.plan_steps.clone(),
                );
                if let Some(logged) = self.report.events.last_mut() {
                    logged.durable_micros = durable.remove(&event.step);
                }
            }
            logged = navigation.events().len();
            self.blocked.extend(navigation.blocked_edges());
            if let Some(outcome) = navigation.outcome() {
                let outcome = match outcome {
                    Outcome::Reached { .. } => GoalOutcome::Reached,
                    Outcome::Unreachable { .. } => GoalOutcome::Unreachable,
                };
                return Ok((outcome, navigation.into_planner()));
            }
            if steps >= self.config.max_steps_per_goal {
                return Ok((GoalOutcome::StepLimit, navigation.into_planner()));
            }
            let current = navigation.waypoints_m();
            if current != waypoints {
                self.robot.follow(&current);
                waypoints = current;
            }
            let next = navigation.remaining_poses().get(1).copied();
            let arrived = self.move_robot(next.map(|pose| pose.position));
            steps += 1;
            if let Some(pose) = next.filter(|_| arrived) {
                self.traversed(pose.via_edge);
                navigation.robot_localised(scene, self.pose4(&pose))?;
                settle(scene, &mut navigation, &mut durable)?;
                self.robot.anchor();
                // The window moved: what is in range is perceived (and reported) again.
                seen.clear();
            } else if next.is_none() || self.robot.is_idle() {
                // Nowhere to go on the route: localise where it stands, so the session decides.
                let [x, y, z] = self.robot.position_m();
                navigation.robot_localised(scene, [x, y, z, 0.0])?;
                settle(scene, &mut navigation, &mut durable)?;
                self.robot.anchor();
            }
            if navigation.outcome().is_some() {
                continue;
            }
            for obstruction in self.newly_seen(&mut seen) {
                let report = Obstruction::Box {
                    min_m: obstruction.min_m,
                    max_m: obstruction.max_m,
                };
                navigation.report_obstruction(scene, &report)?;
                settle(scene, &mut navigation, &mut durable)?;
                if navigation.outcome().is_some() {
                    break;
                }
            }
        }
    }
}

/// Waits for every status write the session handed over, recording per event step the time
/// from the event's start until its write was durable.
fn settle<S: SceneWrite>(
    scene: &mut S,
    navigation: &mut Navigation,
    durable: &mut BTreeMap<u64, u64>,
) -> Result<(), SimError> {
    for write in navigation.take_pending_durable() {
        let micros = write.wait(scene)?;
        if let Some(step) = write.step {
            durable.insert(step, micros);
        }
    }
    Ok(())
}
