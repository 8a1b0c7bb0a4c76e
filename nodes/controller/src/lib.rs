//! `omni-controller`: the go-to-pose law, pose + goal -> body twist.
//!
//! The core is [`Controller`]: a pure struct (no I/O, no clock). It is given the goal, the
//! newest pose estimate (with the local time it was received), the e-stop state, and is stepped
//! at its rate with the local time; each step returns a body-frame [`Twist2`] and a
//! [`GoalStatus`]. Its parameters are a [`ControllerParams`] (`configs/controller/*.toml`).
//!
//! # The law (seed section 3, its `move_to`)
//!
//! With the goal `(gx, gy, gtheta)` and the pose `(x, y, theta)`:
//! `rho = |(gx - x, gy - y)|`, `direction = atan2(gy - y, gx - x)`, `alpha = direction - theta`,
//! `beta = gtheta - direction`; `v = k_rho * rho` along `direction` (world frame),
//! `w = k_alpha * alpha + k_beta * beta`; `|v|` is limited to `v_min..v_max`, `|w|` to
//! `w_min..w_max` the way the seed does it (below the minimum is raised to it); the world velocity
//! is rotated into the body frame (seed eq. 3). With `k_alpha = k_beta` (the seed: "because of
//! the omnidirectional drive") `w = k * (gtheta - theta)`: the heading is steered independently
//! of the path, and `direction` (which spins wildly as `rho -> 0`) cancels out.
//!
//! `configs/controller/seed.toml` is the seed exactly: angles not wrapped (the heading kept
//! continuous and normalised to [-2pi, 2pi] as the seed's simulator does, so a goal across +-pi
//! is reached the long way round), the `v_min` floor applied even at the goal, no acceleration
//! limit, arrival when |dx| < 0.2 m, |dy| < 0.2 m, |dtheta| < 0.3 rad.
//!
//! `configs/controller/default.toml` keeps the law and fixes what the seed gets wrong:
//! * angles wrapped to (-pi, pi]: `alpha = wrap(direction - theta)`, and `beta` is taken so that
//!   `alpha + beta = wrap(gtheta - theta)`: the turn is always the short way;
//! * no `v_min` floor (it would drive past a goal closer than `v_min * dt`: the seed's floor only
//!   works because its arrival box is 40 cm wide); instead a braking profile
//!   `v <= sqrt(2 * braking.linear * rho)`, `|w| <= sqrt(2 * braking.angular * |dtheta|)`: the
//!   fastest speed from which the robot still stops at the goal at that deceleration. Far out the
//!   speed limit governs, then the profile, and in the last few centimetres `k_rho * rho` (whose
//!   deceleration `k_rho * v` is at most `2 * braking` where the two meet);
//! * acceleration limits on the world-frame velocity (`accel.linear`, a vector limit, so the
//!   direction of travel is kept) and on `w` (`accel.angular`), measured on the time between
//!   steps. `braking` is half of `accel`, so the limiter never has to cut into a slow-down: a
//!   limiter that did would make the robot overshoot the profile, pass the goal and reverse;
//! * arrival within 5 mm on each axis and 0.5 deg (inside 1 cm and 1 deg with margin), latched:
//!   once `Reached` the twist is exactly zero until a new goal arrives;
//! * `settle`: once the position is within tolerance the translation stops while the heading
//!   finishes (and the other way round), instead of creeping at the resolution of the duties;
//! * a `deadband` on the body twist: components below half a duty step of the seed robot
//!   (2 mm/s, 0.015 rad/s) are sent as exact zero. Below that, rounding decides which way the
//!   wheels turn, and a small cross component (a 2 mm lateral correction seen through a heading
//!   0.4 deg off) would flip sign just before arrival: chatter the motors would carry out. It is
//!   never wider than half the slowest speed the law asks for outside the tolerance, so it cannot
//!   stall the robot short of the goal.
//!
//! # How the default gains were chosen
//!
//! * `dt_s = 0.05`: the seed's 20 Hz. Speed limits `v_max = 0.30 m/s`, `w_max = 40 deg/s`: the
//!   seed's, so the two controllers are compared at the same top speed (0.30 m/s is a duty of
//!   about 70 of 255 on the seed robot, far from saturation).
//! * `k_rho = k_alpha = k_beta = 4 /s`. Near the goal the loop is `e[n+1] = e[n] - k*dt*e[n-d]`
//!   where `d` is the pose's delay in ticks. In `omni simulate` `d = 0`, and the loop is monotone
//!   (no overshoot) for `k*dt < 1`; across processes the pose is about one tick old (`d = 1`), and
//!   `z^2 - z + k*dt` has real roots, so still no overshoot or chatter, only for `k*dt <= 1/4`.
//!   `k*dt = 0.2` keeps that margin. Higher gains finish the exponential tail faster (its time
//!   constant is `1/k`), lower ones crawl: at the seed's `k_rho = 2` the last 3 cm alone take
//!   0.9 s. The equal `k_alpha = k_beta` keeps `w` independent of `direction` (see the law above).
//! * `accel.linear = 1.0 m/s^2`: 0 to 0.30 m/s in 0.3 s, far below the few m/s^2 at which rubber
//!   rollers start to slip on a floor. `accel.angular = 3.0 rad/s^2`: 0 to 40 deg/s in 0.23 s, a
//!   ramp about as quick as the linear one (at the wheels `0.1354 m * 3 rad/s^2 = 0.4 m/s^2`).
//!   `braking` = half of each (see above).
//! * `arrival` 5 mm / 0.5 deg: half the required 1 cm / 1 deg, so that the estimate's arrival is
//!   inside the requirement even measured as a Euclidean distance (5 mm per axis is 7.1 mm).
//! * Measured (`omni simulate`, ideal plant): every waypoint of both seed courses within 0.65 cm
//!   and 0.5 deg; no sign change of any twist component in the last 0.5 s before any arrival
//!   (also at 50 Hz and 10 Hz, and on 100 random courses); 520 steps for the seed's simulated
//!   course against 389 in seed mode (1.34x; the seed stops up to 20 cm short of each waypoint,
//!   the default controller goes the whole way), 404 against 303 on the robot course (1.33x).

//! # Tolerances
//!
//! The goal carries a tolerance (from the course), the controller has its own `arrival` (how
//! precisely it can and should stop). The tighter of the two wins, on each of xy and theta: a
//! course states how close is good enough for the task, the controller never stops sloppier
//! than its own setting. The seed's courses carry the seed's 0.2 m / 0.3 rad, so with `seed.toml`
//! (also 0.2 / 0.3) the seed is reproduced, and with `default.toml` the robot stops within 5 mm.
//! Neither is tighter than the drive can stop ([`Controller::for_drive`], `resolution.rs`).
//!
//! # Holds
//!
//! No goal, no pose, a stale pose (received more than `pose_timeout_ticks * dt_s` ago, judged on
//! the local receive time only, never on the sender's stamp) or an engaged e-stop: the twist is
//! exactly zero and the status's `hold` says why. An e-stop while driving aborts the goal (the
//! planner re-issues it under a new id, which the controller holds until the release).

mod params;
mod resolution;
mod shaping;
pub mod shell;

/// The command source the controller speaks as (`cmd/twist/controller`; `robot.toml`
/// `[sources]` ranks it).
pub const SOURCE: &str = "controller";

use std::f64::consts::TAU;

use omni_mecanum::{frames, wrap_angle};
use omni_protocol::{BridgeStatus, Goal, GoalState, GoalStatus, Hold, Pose2, PoseEstimate, Twist2};
pub use params::{Arrival, ControllerParams, Deadband, Gains, Limits, Rates, Reacquire};
use shaping::{Errors, limit_change, seed_limit, status};

/// One step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerOutput {
    /// Body frame: vx forward, vy left (m/s), wz counter-clockwise (rad/s).
    pub twist: Twist2,
    pub status: GoalStatus,
}

/// The controller core.
#[derive(Debug, Clone)]
pub struct Controller {
    params: ControllerParams,
    goal: Option<Goal>,
    state: GoalState,
    /// The goal was driven toward (nonzero output) since it arrived: an e-stop now aborts it.
    driving: bool,
    /// Driving back to a reached goal (`reacquire`): it stays reached whatever happens.
    reacquiring: bool,
    /// When the goal was first reached (local time, seconds).
    reached_at_s: Option<f64>,
    /// Newest pose and the local time it was received, seconds.
    pose: Option<(Pose2, f64)>,
    /// The seed's heading: continuous, normalised to [-2pi, 2pi] (only with `wrap_angles` off).
    seed_theta: Option<f64>,
    estop: bool,
    /// The bridge obeys a higher-priority source than this controller.
    overridden: bool,
    /// The world-frame velocity output last step (the acceleration limiter's memory).
    last_world: Twist2,
    last_step_s: Option<f64>,
    /// The tightest arrival the drive can stop in ([`Controller::for_drive`]); zero: any.
    floor: Arrival,
}

impl Controller {
    /// A controller for validated parameters (see [`ControllerParams::validate`]).
    pub fn new(params: ControllerParams) -> Self {
        Self {
            params,
            goal: None,
            state: GoalState::Active,
            driving: false,
            reacquiring: false,
            reached_at_s: None,
            pose: None,
            seed_theta: None,
            estop: false,
            overridden: false,
            last_world: Twist2::ZERO,
            last_step_s: None,
            floor: Arrival { xy_m: 0.0, theta_rad: 0.0 },
        }
    }

    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// New (validated) parameters from the next step on, set at runtime: the goal, the pose
    /// and what the law remembers (the last output, for the acceleration limit) are kept.
    /// `dt_s` and `wrap_angles` are read-only ([`ControllerParams::read_only`]).
    pub fn set_params(&mut self, params: ControllerParams) {
        self.params = params;
    }

    pub fn goal(&self) -> Option<&Goal> {
        self.goal.as_ref()
    }

    /// A goal. The same id again (the planner re-sends for late joiners) changes nothing; a new
    /// id replaces the goal, whatever the state of the old one.
    pub fn on_goal(&mut self, goal: &Goal) {
        if self.goal.is_some_and(|g| g.id == goal.id) {
            return;
        }
        self.goal = Some(*goal);
        self.state = GoalState::Active;
        self.driving = false;
        self.reacquiring = false;
        self.reached_at_s = None;
    }

    /// A pose estimate, received at local time `now_s` (its header stamp is not used).
    pub fn on_pose(&mut self, estimate: &PoseEstimate, now_s: f64) {
        let theta = estimate.pose.theta;
        if !self.params.wrap_angles {
            // The seed integrates its own heading and normalises it only beyond +-2pi; follow
            // the estimate continuously and normalise the same way.
            let mut t = match self.seed_theta {
                Some(prev) => prev + wrap_angle(theta - prev),
                None => theta,
            };
            if t > TAU {
                t -= TAU;
            } else if t < -TAU {
                t += TAU;
            }
            self.seed_theta = Some(t);
        }
        self.pose = Some((estimate.pose, now_s));
    }

    /// E-stop engaged or released.
    pub fn on_estop(&mut self, engaged: bool) {
        self.estop = engaged;
    }

    /// What the bridge (or simulator) says on `state/bridge`: its latch is the e-stop's truth
    /// (a bridge restarted latched says so only here), and while it obeys another source
    /// (`teleop`) this controller holds at zero, keeping its goal. When control comes back the
    /// course resumes from where the robot is, from zero speed (the acceleration limit ramps
    /// it up): no jump.
    /// Returns whether that changed what the controller does.
    pub fn on_bridge_status(&mut self, status: &BridgeStatus) -> bool {
        let before = (self.estop, self.overridden);
        self.estop = status.estop.is_some();
        self.overridden = status.source.as_deref().is_some_and(|s| s != SOURCE);
        before != (self.estop, self.overridden)
    }

    /// The twist to command at local time `now_s`, and the status to report.
    pub fn step(&mut self, now_s: f64) -> ControllerOutput {
        // The acceleration limit's time step: at most one period, so that a step after a slow
        // spell (a parked robot's poses come at 5 Hz) cannot jump the twist by more than one
        // period's worth when the robot starts again.
        let h = match self.last_step_s {
            Some(t) if now_s - t >= 0.0 => (now_s - t).min(self.params.dt_s),
            Some(_) => 0.0,
            None => self.params.dt_s,
        };
        self.last_step_s = Some(now_s);

        let Some(goal) = self.goal else {
            let hold = if self.estop { Hold::EStop } else { Hold::NoGoal };
            return self.stop(status(0, GoalState::Active, Some(hold), 0.0, 0.0));
        };
        let errors = self.pose.map(|(pose, _)| Errors::new(&goal, pose));
        let (distance, heading_error) = errors.map_or((0.0, 0.0), |e| (e.rho, e.heading_error));
        let report = |state, hold| status(goal.id, state, hold, distance, heading_error);

        match self.state {
            GoalState::Reached
                if self.estop || self.overridden || !self.moved_off(&goal, now_s) =>
            {
                return self.stop(report(GoalState::Reached, None));
            }
            // Moved off the goal while it is held: drive back to it, from zero speed.
            GoalState::Reached => {
                self.state = GoalState::Active;
                self.reacquiring = true;
            }
            GoalState::Aborted => {
                let hold = self.estop.then_some(Hold::EStop);
                return self.stop(report(GoalState::Aborted, hold));
            }
            GoalState::Active => {}
        }
        if self.estop {
            // A goal once reached stays reached (the planner has counted it): the drive back
            // stops, and resumes after the release.
            if self.reacquiring {
                self.state = GoalState::Reached;
            } else if self.driving {
                self.state = GoalState::Aborted;
            }
            return self.stop(report(self.state, Some(Hold::EStop)));
        }
        if self.overridden {
            return self.stop(report(GoalState::Active, Some(Hold::Overridden)));
        }
        let Some((pose, received_s)) = self.pose else {
            return self.stop(report(GoalState::Active, Some(Hold::NoPose)));
        };
        if now_s - received_s > self.params.pose_timeout_s() {
            return self.stop(report(GoalState::Active, Some(Hold::StalePose)));
        }

        let theta = if self.params.wrap_angles { pose.theta } else { self.seed_theta_or(pose) };
        let (dx, dy) = (goal.pose.x - pose.x, goal.pose.y - pose.y);
        let rho = dx.hypot(dy);
        let direction = dy.atan2(dx);
        let (alpha, beta, dtheta) = if self.params.wrap_angles {
            let alpha = wrap_angle(direction - theta);
            let dtheta = wrap_angle(goal.pose.theta - theta);
            (alpha, dtheta - alpha, dtheta)
        } else {
            (direction - theta, goal.pose.theta - direction, goal.pose.theta - theta)
        };

        let tol_xy = goal.tolerance.xy_m.min(self.params.arrival.xy_m).max(self.floor.xy_m);
        let tol_theta =
            goal.tolerance.theta_rad.min(self.params.arrival.theta_rad).max(self.floor.theta_rad);
        if dx.abs() < tol_xy && dy.abs() < tol_xy && dtheta.abs() < tol_theta {
            self.state = GoalState::Reached;
            self.reached_at_s.get_or_insert(now_s);
            return self.stop(report(GoalState::Reached, None));
        }

        let p = &self.params;
        let mut v = p.gains.k_rho * rho;
        let mut w = p.gains.k_alpha * alpha + p.gains.k_beta * beta;
        if let Some(b) = p.braking {
            v = v.min((2.0 * b.linear_m_s2 * rho).sqrt());
            let w_brake = (2.0 * b.angular_rad_s2 * dtheta.abs()).sqrt();
            w = w.clamp(-w_brake, w_brake);
        }
        let mut v = seed_limit(v, p.limits.v_min_m_s, p.limits.v_max_m_s);
        let mut w = seed_limit(w, p.limits.w_min_rad_s, p.limits.w_max_rad_s);
        if p.settle {
            // The half that has arrived holds still: it would otherwise keep creeping at the
            // resolution of the duties, its direction decided by rounding, while the other half
            // finishes.
            if dx.abs() < tol_xy && dy.abs() < tol_xy {
                v = 0.0;
            }
            if dtheta.abs() < tol_theta {
                w = 0.0;
            }
        }
        let (sin_d, cos_d) = direction.sin_cos();
        let mut world = Twist2::new(v * cos_d, v * sin_d, w);
        if let Some(a) = p.accel {
            world = limit_change(self.last_world, world, a.linear_m_s2 * h, a.angular_rad_s2 * h);
        }
        self.last_world = world;
        self.driving = true;
        let mut twist = frames::world_to_body(theta, world);
        if let Some(d) = p.deadband {
            // Never so wide that the robot stalls short of the goal: at most half of the
            // slowest speed the law asks for outside the tolerance.
            let v_at_tol = p.braking.map_or(p.gains.k_rho * tol_xy, |b| {
                (p.gains.k_rho * tol_xy).min((2.0 * b.linear_m_s2 * tol_xy).sqrt())
            });
            let k_theta = p.gains.k_alpha.max(p.gains.k_beta);
            let w_at_tol = p.braking.map_or(k_theta * tol_theta, |b| {
                (k_theta * tol_theta).min((2.0 * b.angular_rad_s2 * tol_theta).sqrt())
            });
            let (db_v, db_w) =
                (d.linear_m_s.min(0.5 * v_at_tol), d.angular_rad_s.min(0.5 * w_at_tol));
            for c in [&mut twist.vx, &mut twist.vy] {
                if c.abs() < db_v {
                    *c = 0.0;
                }
            }
            if twist.wz.abs() < db_w {
                twist.wz = 0.0;
            }
        }
        ControllerOutput { twist, status: report(GoalState::Active, None) }
    }

    /// Within `reacquire.for_s` of first reaching the goal, the estimate is outside its band.
    fn moved_off(&self, goal: &Goal, now_s: f64) -> bool {
        let (Some(band), Some((pose, _)), Some(reached_s)) =
            (self.params.reacquire, self.pose, self.reached_at_s)
        else {
            return false;
        };
        if now_s - reached_s > band.for_s {
            return false;
        }
        // Never inside what the drive can stop in: a drive back would land as far off.
        let k = resolution::REACQUIRE_FLOORS;
        let (xy_m, theta_rad) =
            (band.xy_m.max(k * self.floor.xy_m), band.theta_rad.max(k * self.floor.theta_rad));
        let dtheta = wrap_angle(goal.pose.theta - pose.theta);
        (goal.pose.x - pose.x).abs() > xy_m
            || (goal.pose.y - pose.y).abs() > xy_m
            || dtheta.abs() > theta_rad
    }

    fn seed_theta_or(&self, pose: Pose2) -> f64 {
        self.seed_theta.unwrap_or(pose.theta)
    }

    fn stop(&mut self, status: GoalStatus) -> ControllerOutput {
        self.last_world = Twist2::ZERO;
        ControllerOutput { twist: Twist2::ZERO, status }
    }
}
