//! A simulated robot: a point (its shape's centre) that follows waypoints at a set speed in
//! fixed time steps, and can always go back the way it came since its last localisation.

use std::collections::VecDeque;

use crate::mission::SimError;

/// Two positions closer than this are the same point, metres.
pub const SAME_POINT_M: f64 = 1e-9;

/// The simulated robot.
#[derive(Clone, Debug, PartialEq)]
pub struct SimRobot {
    position_m: [f64; 3],
    speed_m_s: f64,
    step_s: f64,
    /// The points still to pass, in order.
    path_m: VecDeque<[f64; 3]>,
    /// The points passed since the last localisation (the anchor first): a way back known
    /// free, since the robot took it.
    trail_m: Vec<[f64; 3]>,
}

impl SimRobot {
    /// A robot standing at `position_m` (metres, map frame) that moves `speed_m_s` metres per
    /// second in steps of `step_s` seconds.
    ///
    /// # Errors
    /// [`SimError::Config`] if the position is not finite, or the speed or step is not finite
    /// and `> 0`.
    pub fn new(position_m: [f64; 3], speed_m_s: f64, step_s: f64) -> Result<SimRobot, SimError> {
        if !position_m.iter().all(|value| value.is_finite()) {
            return Err(SimError::config("start", "not finite"));
        }
        for (field, value) in [("speed_m_s", speed_m_s), ("step_s", step_s)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SimError::config(
                    field,
                    format!("must be finite and > 0, got {value}"),
                ));
            }
        }
        Ok(SimRobot {
            position_m,
            speed_m_s,
            step_s,
            path_m: VecDeque::new(),
            trail_m: vec![position_m],
        })
    }

    /// Where the robot is, metres.
    pub fn position_m(&self) -> [f64; 3] {
        self.position_m
    }

    /// The robot was localised where it stands: the way back starts here.
    pub fn anchor(&mut self) {
        self.trail_m = vec![self.position_m];
    }

    /// Whether it has no point left to go to.
    pub fn is_idle(&self) -> bool {
        self.path_m.is_empty()
    }

    /// Follows `waypoints_m`, which start at the last localisation (the anchor): back along
    /// the trail to the anchor first, then on. A first waypoint elsewhere is gone to straight.
    pub fn follow(&mut self, waypoints_m: &[[f64; 3]]) {
        let mut path: VecDeque<[f64; 3]> = self.trail_m.iter().rev().skip(1).copied().collect();
        let anchor = self.trail_m.first().copied().unwrap_or(self.position_m);
        let skip = usize::from(
            waypoints_m
                .first()
                .is_some_and(|first| distance_m(*first, anchor) <= SAME_POINT_M),
        );
        path.extend(waypoints_m.iter().skip(skip).copied());
        self.path_m = path;
    }

    /// One time step: moves up to `speed * step` metres along the path, stopping early on
    /// reaching `stop_m` (a pose to be localised at). Returns the points the robot passed,
    /// its position before the step first and after it last.
    pub fn step(&mut self, stop_m: Option<[f64; 3]>) -> Vec<[f64; 3]> {
        let mut swept = vec![self.position_m];
        let mut budget_m = self.speed_m_s * self.step_s;
        while budget_m > 0.0 {
            let Some(next) = self.path_m.front().copied() else {
                break;
            };
            let gap_m = distance_m(self.position_m, next);
            if gap_m <= budget_m {
                budget_m -= gap_m;
                self.position_m = next;
                self.path_m.pop_front();
                self.trail_m.push(next);
                swept.push(next);
                if stop_m.is_some_and(|stop| distance_m(stop, next) <= SAME_POINT_M) {
                    break;
                }
            } else {
                let t = budget_m / gap_m;
                let [x, y, z] = self.position_m;
                self.position_m = [
                    x + t * (next[0] - x),
                    y + t * (next[1] - y),
                    z + t * (next[2] - z),
                ];
                self.trail_m.push(self.position_m);
                swept.push(self.position_m);
                budget_m = 0.0;
            }
        }
        swept
    }
}

/// Euclidean distance, metres.
pub fn distance_m(a: [f64; 3], b: [f64; 3]) -> f64 {
    let [dx, dy, dz] = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (dx * dx + dy * dy + dz * dz).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_at_its_speed_stops_at_poses_and_goes_back_the_way_it_came() {
        let mut robot = SimRobot::new([0.0, 0.0, 0.0], 2.0, 0.5).expect("a valid robot");
        robot.follow(&[[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 3.0, 0.0]]);
        robot.step(None);
        assert_eq!(robot.position_m(), [1.0, 0.0, 0.0]);
        robot.step(None);
        robot.step(Some([3.0, 0.0, 0.0]));
        assert_eq!(robot.position_m(), [3.0, 0.0, 0.0]);
        robot.step(None);
        assert_eq!(robot.position_m(), [3.0, 1.0, 0.0]);
        // A new route from the anchor: back along the trail first.
        robot.follow(&[[0.0, 0.0, 0.0], [0.0, -1.0, 0.0]]);
        robot.step(None);
        robot.step(None);
        assert_eq!(robot.position_m(), [2.0, 0.0, 0.0]);
    }
}
