//! The seed's own simulation algorithm, transcribed: the `RobotSimulator` of the seed course
//! report's `mpi_openloop_ctrl.py` (HW1, appendix), line by line. It is not part of the stack:
//! it is kept only as the reference the lockstep is held to, in one place for both users:
//! * `tests/lockstep.rs`: seed mode (`configs/controller/seed.toml`) reproduces its run;
//! * `omni bench sim`: the lockstep's steps per second against its own, on the same course.
//!
//! What is transcribed: `move_to` (rho, alpha, beta, its clamps), `move` (the world velocity
//! into the robot frame through `np.linalg.inv(R)`, then 100 Euler sub-steps with the heading
//! normalised to [-2pi, 2pi]), `get_pose`, `get_velocity`, and `_visualize_simulation`'s loop
//! and arrival test. What is not: the plotting, `rospy` logging and `time.sleep`s (I/O and the
//! wall clock: this module is pure), the wheel mapping `A` (only the robot, not the simulation,
//! uses it), and the seed's `while True` without end: [`RobotSimulator::follow`] gives up after
//! [`MAX_STEPS_PER_POINT`] calls.

use omni_protocol::Pose2;
use std::f64::consts::PI;

/// `move_to` calls [`RobotSimulator::follow`] makes at most for one waypoint (500 s at the
/// seed's 20 Hz) before it says the reference never arrives; the seed loops forever.
pub const MAX_STEPS_PER_POINT: u64 = 10_000;

/// Euler sub-steps per `move` (the seed's `division`).
const DIVISION: u32 = 100;

/// The seed's `RobotSimulator`: its state and its constructor's defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotSimulator {
    /// Time step, seconds.
    pub dt: f64,
    /// Pose: metres, metres, radians (in [-2pi, 2pi], not wrapped to pi).
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// The last `move`'s velocity: robot frame (despite the seed's "world frame" comment),
    /// m/s, and rad/s.
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
    pub k_rho: f64,
    pub k_alpha: f64,
    pub k_beta: f64,
    pub v_max: f64,
    pub omega_max: f64,
    pub v_min: f64,
    pub omega_min: f64,
    /// The arrival test: |dx|, |dy|, |dtheta| under these (metres, metres, radians).
    pub target_range_x: f64,
    pub target_range_y: f64,
    pub target_range_theta: f64,
}

impl Default for RobotSimulator {
    /// `RobotSimulator()`: at (0, 0, 0), the seed's gains, limits and arrival box.
    fn default() -> Self {
        Self {
            dt: 0.05,
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            vx: 0.0,
            vy: 0.0,
            omega: 0.0,
            k_rho: 2.0,
            k_alpha: 1.0,
            k_beta: 1.0,
            v_max: 0.30,
            omega_max: 40.0 * PI / 180.0,
            v_min: 0.10,
            omega_min: 0.0 * PI / 180.0,
            target_range_x: 0.20,
            target_range_y: 0.20,
            target_range_theta: 0.3,
        }
    }
}

impl RobotSimulator {
    /// The seed's defaults (see [`Default`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// `move(vx, vy, omega)` (a keyword in Rust): the world-frame velocity `vx, vy` into the
    /// robot frame, then `dt` integrated in 100 sub-steps, each rotating it back by the
    /// heading of that sub-step.
    pub fn mv(&mut self, vx: f64, vy: f64, omega: f64) {
        let dt = self.dt;
        // R = [[cos, -sin], [sin, cos]]; R = np.linalg.inv(R); v_robot = np.dot(R, v)
        let (c, s) = (self.theta.cos(), self.theta.sin());
        let det = c * c + s * s;
        let v_robot = [(c * vx + s * vy) / det, (-s * vx + c * vy) / det];
        self.vx = v_robot[0];
        self.vy = v_robot[1];
        self.omega = omega;
        let division = f64::from(DIVISION);
        for _ in 0..DIVISION {
            let (c, s) = (self.theta.cos(), self.theta.sin());
            let real = [c * v_robot[0] - s * v_robot[1], s * v_robot[0] + c * v_robot[1]];
            self.x += real[0] * dt / division;
            self.y += real[1] * dt / division;
            self.theta += self.omega * dt / division;
            if self.theta > 2.0 * PI {
                self.theta -= 2.0 * PI;
            } else if self.theta < -2.0 * PI {
                self.theta += 2.0 * PI;
            }
        }
    }

    /// `move_to(goal_x, goal_y, goal_theta)`: one control step of the seed's law, then `move`.
    pub fn move_to(&mut self, goal_x: f64, goal_y: f64, goal_theta: f64) {
        let error_x = goal_x - self.x;
        let error_y = goal_y - self.y;
        let direction = error_y.atan2(error_x);
        let alpha = direction - self.theta;
        let beta = goal_theta - direction;
        let rho = (error_x.powi(2) + error_y.powi(2)).sqrt();
        let mut v = self.k_rho * rho;
        let mut omega = self.k_alpha * alpha + self.k_beta * beta;
        if v.abs() > self.v_max {
            v = if v > 0.0 { self.v_max } else { -self.v_max };
        } else if v.abs() < self.v_min {
            v = if v > 0.0 { self.v_min } else { -self.v_min };
        }
        if omega.abs() > self.omega_max {
            omega = if omega > 0.0 { self.omega_max } else { -self.omega_max };
        } else if omega.abs() < self.omega_min {
            omega = if omega > 0.0 { self.omega_min } else { -self.omega_min };
        }
        self.mv(v * direction.cos(), v * direction.sin(), omega);
    }

    /// `get_pose()`.
    pub fn get_pose(&self) -> Pose2 {
        Pose2::new(self.x, self.y, self.theta)
    }

    /// `get_velocity()`: the last `move`'s, robot frame.
    pub fn get_velocity(&self) -> (f64, f64, f64) {
        (self.vx, self.vy, self.omega)
    }

    /// The seed's arrival test (angles subtracted unwrapped, as the seed does).
    pub fn arrived(&self, goal: Pose2) -> bool {
        (self.x - goal.x).abs() < self.target_range_x
            && (self.y - goal.y).abs() < self.target_range_y
            && (self.theta - goal.theta).abs() < self.target_range_theta
    }

    /// `_visualize_simulation`'s loop for one goal: `move_to` until the pose after it passes
    /// the arrival test. The number of `move_to` calls, or `None` after
    /// [`MAX_STEPS_PER_POINT`] without arriving.
    pub fn follow(&mut self, goal: Pose2) -> Option<u64> {
        for steps in 1..=MAX_STEPS_PER_POINT {
            self.move_to(goal.x, goal.y, goal.theta);
            if self.arrived(goal) {
                return Some(steps);
            }
        }
        None
    }

    /// `visualize_simulation(points_list)` without the figure: [`RobotSimulator::follow`] each
    /// point in turn, from wherever the last one ended. Per waypoint, the `move_to` calls and
    /// the pose at arrival; shorter than `points` if one was never reached (nothing after it
    /// is driven).
    pub fn visualize_simulation(&mut self, points: &[Pose2]) -> Vec<(u64, Pose2)> {
        let mut arrivals = Vec::with_capacity(points.len());
        self.visualize_simulation_into(points, &mut arrivals);
        arrivals
    }

    /// [`RobotSimulator::visualize_simulation`], appending to `arrivals` (reserved by the
    /// caller: the course driven again allocates nothing); false if a point was never reached.
    pub fn visualize_simulation_into(
        &mut self,
        points: &[Pose2],
        arrivals: &mut Vec<(u64, Pose2)>,
    ) -> bool {
        for p in points {
            let Some(steps) = self.follow(*p) else { return false };
            arrivals.push((steps, self.get_pose()));
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn move_integrates_a_world_velocity_at_any_heading() {
        let mut s = RobotSimulator { theta: 1.0, ..RobotSimulator::new() };
        s.mv(0.2, -0.1, 0.0);
        assert!((s.x - 0.01).abs() < 1e-12 && (s.y + 0.005).abs() < 1e-12, "{s:?}");
        // The stored velocity is the robot frame's: rotated back by the heading.
        let (vx, vy, _) = s.get_velocity();
        assert!((vx.hypot(vy) - 0.2f64.hypot(0.1)).abs() < 1e-12);
        assert!((vx - (0.2 * 1f64.cos() - 0.1 * 1f64.sin())).abs() < 1e-12);
    }

    #[test]
    fn the_heading_stays_within_two_pi_unwrapped() {
        let mut s = RobotSimulator::new();
        for _ in 0..1000 {
            s.mv(0.0, 0.0, 3.0);
            assert!(s.theta.abs() <= 2.0 * PI, "{}", s.theta);
        }
        assert!(s.theta > PI, "not wrapped to pi: {}", s.theta);
    }

    #[test]
    fn move_to_clamps_speed_and_turn() {
        let mut far = RobotSimulator::new();
        far.move_to(10.0, 0.0, 3.0);
        // v_max for one dt, along an arc of the turn clamped to omega_max.
        assert!((far.x.hypot(far.y) - 0.30 * 0.05).abs() < 1e-5, "{far:?}");
        assert!(far.y > 0.0 && (far.theta - 40f64.to_radians() * 0.05).abs() < 1e-12);
        assert!((far.omega - 40f64.to_radians()).abs() < 1e-12);
        let mut near = RobotSimulator::new();
        near.move_to(0.001, 0.0, 0.0);
        assert!((near.x - 0.10 * 0.05).abs() < 1e-12, "v_min: {near:?}");
    }

    #[test]
    fn the_seeds_course_is_driven_to_its_arrival_boxes() {
        let course = [
            Pose2::new(-1.0, 0.0, 0.0),
            Pose2::new(-1.0, 1.0, 1.57),
            Pose2::new(-2.0, 1.0, 0.0),
            Pose2::new(-2.0, 2.0, -1.57),
            Pose2::new(-1.0, 1.0, -0.78),
            Pose2::new(0.0, 0.0, 0.0),
        ];
        let mut s = RobotSimulator::new();
        let arrivals = s.visualize_simulation(&course);
        assert_eq!(arrivals.len(), course.len());
        for ((steps, pose), goal) in arrivals.iter().zip(&course) {
            assert!(*steps > 1 && *steps < 200, "{steps} to {goal:?}");
            assert!((pose.x - goal.x).abs() < 0.2 && (pose.y - goal.y).abs() < 0.2);
        }
        // Pure: the same course from the same start is the same run.
        assert_eq!(RobotSimulator::new().visualize_simulation(&course), arrivals);
    }

    #[test]
    fn an_unreachable_box_gives_up() {
        // Slower than v_min cannot be asked for, and a zero turn never fixes the heading.
        let mut s = RobotSimulator { omega_max: 0.0, ..RobotSimulator::new() };
        assert_eq!(s.follow(Pose2::new(0.0, 0.0, 2.0)), None);
        assert!(s.visualize_simulation(&[Pose2::new(0.0, 0.0, 2.0)]).is_empty());
    }
}
