//! How precisely the drive can stop: a controller asked to stop tighter than one command's
//! smallest motion limit-cycles around the goal, each correction overshooting it by as much.
//!
//! A MegaPi wheel does not turn below its dead zone, so the drive raises a small request to the
//! first duty that turns (`dead_zone_mode = "boost"`) or sends zero. Calibrated on the realistic
//! plant (dead zones 12-16), the slowest turn in place is 0.47 rad/s: 1.34 deg in one 50 ms
//! period, wider than the default 0.5 deg arrival band on each side (1 deg across). The heading
//! then jumps from +0.7 to -0.7 deg and back, and the course never finishes (measured on the
//! lockstep with that model: dead reckoning, 20 of 20 seeds on each shipped course; fusing
//! landmarks, 4 of 20 on the arena). With an arrival of at least half a step (and a margin) the
//! goal is inside the band after at most one step from any error, the best stop a quantised
//! drive can make: stopping there leaves at most half a step, and any further step leaves more.
//!
//! A reached goal is driven back to beyond 1.25 floors: the drive back ends inside the floor,
//! and a step (1.8 floors) cannot carry it past 1.25 floors on the other side, so one drive back
//! never starts another; the margin keeps the estimate's jitter at a stop from starting one.
//! (Two floors, the first choice, let a landmark correction of up to 1.5 deg stand: the final
//! heading missed 1 deg.)

use omni_mecanum::Slowest;

use crate::{Arrival, Controller};

/// Half a step, and 10 % for the motor's lag and the ripple of its speed.
const HALF_STEP: f64 = 0.55;

/// A reached goal is driven back to only beyond this many floors.
pub(crate) const REACQUIRE_FLOORS: f64 = 1.25;

impl Controller {
    /// Never stops tighter than `slowest` (the drive's, [`omni_mecanum::DriveModel::slowest`])
    /// moves in one period `dt_s`: the arrival on each axis is at least 0.55 of that step, and
    /// a reached goal is driven back to only beyond 1.25 of these. With robot.toml's dead zones
    /// of 0 (one duty: 0.09 deg, 0.2 mm) this changes nothing.
    pub fn for_drive(mut self, slowest: Slowest) -> Self {
        let dt_s = self.params.dt_s;
        self.floor = Arrival {
            xy_m: HALF_STEP * slowest.linear_m_s * dt_s,
            theta_rad: HALF_STEP * slowest.angular_rad_s * dt_s,
        };
        self
    }

    /// The floor [`Controller::for_drive`] set (zero without one).
    pub fn drive_floor(&self) -> Arrival {
        self.floor
    }
}

#[cfg(test)]
mod tests {
    use omni_mecanum::RobotConfig;
    use omni_protocol::{Goal, GoalState, Header, Pose2, PoseEstimate, Tolerance, Twist2};

    use super::*;
    use crate::ControllerParams;

    fn params() -> ControllerParams {
        let text = include_str!("../../../configs/controller/default.toml");
        omni_mecanum::config::parse("default.toml", text).expect("default controller")
    }

    /// The seed's robot with every wheel's dead zone at `dead_zone` duty.
    fn slowest(dead_zone: f64) -> Slowest {
        let mut m = RobotConfig::seed().drive_model();
        for c in &mut m.calibration {
            c.dead_zone_duty = dead_zone;
        }
        m.slowest()
    }

    #[test]
    fn uncalibrated_changes_nothing_and_a_dead_zone_widens_the_heading_band() {
        let none = Controller::new(params()).for_drive(slowest(0.0));
        assert!(none.drive_floor().theta_rad < 0.2 * params().arrival.theta_rad);
        assert!(none.drive_floor().xy_m < 0.1 * params().arrival.xy_m);
        // Dead zone 14: duty 15, 0.477 rad/s, 1.37 deg a period: the band 0.75 deg.
        let c = Controller::new(params()).for_drive(slowest(14.0));
        let step_rad = 15.0 * 0.141124 * 0.0305 / 0.1354 * 0.05;
        assert!((c.drive_floor().theta_rad - 0.55 * step_rad).abs() < 1e-12);
        assert!(c.drive_floor().theta_rad > params().arrival.theta_rad);
        assert!(c.drive_floor().xy_m < params().arrival.xy_m, "3.2 mm steps fit 5 mm");
    }

    /// The quantised turn on a mock clock: each nonzero command turns the robot by exactly one
    /// step in its direction (the boosted drive), nothing turns it less. Without the floor the
    /// heading jumps across the 0.5 deg band forever; with it, it arrives.
    #[test]
    fn a_quantised_turn_arrives_instead_of_limit_cycling() {
        let drive = slowest(14.0);
        let step_rad = drive.angular_rad_s * 0.05;
        for (floored, arrives) in [(false, false), (true, true)] {
            let mut c = Controller::new(params());
            if floored {
                c = c.for_drive(drive);
            }
            let goal_theta = 0.3;
            c.on_goal(&Goal {
                header: Header::default(),
                id: 1,
                pose: Pose2::new(0.0, 0.0, goal_theta),
                tolerance: Tolerance { xy_m: 0.01, theta_rad: 0.0175 },
                last: true,
            });
            // 1.5 steps off: one step leaves half a step (0.69 deg), outside 0.5 deg, and the
            // next leaves half a step on the other side.
            let mut theta = goal_theta - 1.5 * step_rad;
            let mut reached = false;
            for tick in 0..200 {
                let now_s = f64::from(tick) * 0.05;
                c.on_pose(&estimate(theta), now_s);
                let out = c.step(now_s);
                if out.status.state == GoalState::Reached {
                    reached = true;
                    break;
                }
                if out.twist.wz != 0.0 {
                    theta += out.twist.wz.signum() * step_rad;
                }
            }
            assert_eq!(reached, arrives, "floored={floored}");
            if reached {
                assert!((theta - goal_theta).abs() <= 0.55 * step_rad);
            }
        }
    }

    fn estimate(theta: f64) -> PoseEstimate {
        PoseEstimate {
            header: Header::default(),
            pose: Pose2::new(0.0, 0.0, theta),
            twist: Twist2::ZERO,
            gaps: 0,
            last_gap_s: 0.0,
            covariance: [0.0; 6],
            through: None,
        }
    }
}
