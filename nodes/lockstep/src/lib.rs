//! The whole control stack in one process on a virtual clock: planner -> controller -> safety
//! gate + drive mapping -> plant -> estimator, each the same pure core the Zenoh nodes run,
//! stepped in lockstep every `dt_s`. Deterministic (the plant's noise is seeded) and
//! allocation-free per step, so it runs far faster than real time.
//!
//! One tick at `t = k * dt` (computed from `k`, so the clock does not drift):
//! 1. the estimator advances to `t` (the wheels have held the previous tick's duties since
//!    then: the pose at `t`), and the controller receives it;
//! 2. the planner gets the controller's previous status and says which goal is active;
//! 3. the controller steps: a body twist and a status;
//! 4. the simulator's safety gate takes the twist, the drive mapping turns it into duties, and
//!    the plant holds them for `dt` (the true pose at `t + dt`);
//! 5. the estimator receives the wheel state the bridge would publish (stamped `t`).
//!
//! So each goal change costs one tick, as a status -> planner -> goal round trip does between
//! processes, and the tick on which the controller reports `Reached` commands zero.
//!
//! A [`CourseTracker`] watches the goals and statuses and scores each waypoint visit, as it
//! does for `omni demo` across processes.

use omni_controller::{Controller, ControllerParams};
use omni_estimator::Estimator;
use omni_mecanum::RobotConfig;
use omni_planner::{Course, CourseTracker, Planner};
use omni_protocol::{GoalStatus, Pose2, Twist2};
use omni_simulator::{PlantConfig, SimulatorCore};

/// Everything a run needs.
#[derive(Debug, Clone)]
pub struct Setup {
    pub robot: RobotConfig,
    pub controller: ControllerParams,
    pub course: Course,
    pub plant: PlantConfig,
    /// The lockstep period, seconds (normally the controller's `dt_s`).
    pub dt_s: f64,
    /// Where the robot starts (estimate and truth).
    pub initial: Pose2,
}

/// One tick, for a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRow {
    pub t_s: f64,
    /// The estimator's pose at `t_s`, which the controller acted on.
    pub estimate: Pose2,
    /// The true pose at `t_s`.
    pub truth: Pose2,
    /// The controller's output, body frame.
    pub twist: Twist2,
    /// The duties the plant held from `t_s` for one tick (fl, fr, rl, rr).
    pub duty: [i16; 4],
    /// The controller's status this tick.
    pub status: GoalStatus,
}

/// One visit of one waypoint (scored by the [`CourseTracker`]).
pub use omni_planner::WaypointResult;

/// A run's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub waypoints: Vec<WaypointResult>,
    pub final_estimate: Pose2,
    pub final_truth: Pose2,
    /// Ticks run.
    pub steps: u64,
    pub sim_time_s: f64,
    /// The course finished (not cut off by the step limit).
    pub completed: bool,
    /// Twists the safety gate refused (non-finite or beyond the robot's sanity bound); `None`
    /// where nobody reports it (`omni demo`: the simulator process does not publish it yet).
    pub refused: Option<u64>,
}

/// The stack, wired.
#[derive(Debug, Clone)]
pub struct Lockstep {
    planner: Planner,
    controller: Controller,
    sim: SimulatorCore,
    estimator: Estimator,
    dt_s: f64,
    tick: u64,
    truth: Pose2,
    last_status: Option<GoalStatus>,
    tracker: CourseTracker,
    refused: u64,
}

/// Waypoint records reserved up front (more are pushed as needed: once per waypoint, not per
/// tick).
const RESERVE_WAYPOINTS: u64 = 1 << 16;

impl Lockstep {
    pub fn new(setup: &Setup) -> Self {
        let planner = Planner::new(&setup.course);
        let reserve = planner.total_goals().unwrap_or(RESERVE_WAYPOINTS).min(RESERVE_WAYPOINTS);
        let tracker = CourseTracker::with_capacity(&setup.course, reserve as usize);
        Self {
            planner,
            controller: Controller::new(setup.controller),
            sim: SimulatorCore::new(&setup.robot, &setup.plant, setup.initial),
            estimator: Estimator::new(setup.robot.geometry, setup.initial)
                .with_max_interval_s(Estimator::DEFAULT_MAX_INTERVAL_S.max(2.0 * setup.dt_s)),
            dt_s: setup.dt_s,
            tick: 0,
            truth: setup.initial,
            last_status: None,
            tracker,
            refused: 0,
        }
    }

    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// The waypoint visits so far.
    pub fn tracker(&self) -> &CourseTracker {
        &self.tracker
    }

    /// The estimator, as the ticks left it (its gap and re-baseline counts).
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// Ticks run so far.
    pub fn ticks(&self) -> u64 {
        self.tick
    }

    /// Runs one tick; `None` (and nothing runs) once the course is done.
    pub fn tick(&mut self) -> Option<StepRow> {
        let t = self.tick as f64 * self.dt_s;
        let estimate = self.estimator.advance_to(t);
        self.controller.on_pose(&estimate, t);
        if let Some(status) = self.last_status {
            self.planner.on_status(&status, t);
        }
        let plan = self.planner.step(t);
        if plan.done {
            return None;
        }
        self.tracker.on_estimate(estimate.pose);
        self.tracker.on_truth(self.truth);
        if plan.changed
            && let Some(goal) = plan.goal
        {
            self.controller.on_goal(&goal);
            self.tracker.on_goal(&goal, t);
        }
        let out = self.controller.step(t);
        self.tracker.on_status(&out.status, t);
        self.last_status = Some(out.status);
        if self.sim.on_twist(omni_controller::SOURCE, out.twist, t).is_err() {
            self.refused += 1;
        }
        let mut step = self.sim.step(t, self.dt_s);
        // Numbered as a publisher numbers them, so the estimator sees one sender (a repeated
        // number is a restart to it). The state is at `t`, where `advance_to` has already
        // brought the estimate: it only sets the omegas held from here.
        step.wheels.header.seq = self.tick;
        self.estimator.on_wheels(&step.wheels, t);
        let row = StepRow {
            t_s: t,
            estimate: estimate.pose,
            truth: self.truth,
            twist: out.twist,
            duty: step.wheels.duty,
            status: out.status,
        };
        self.truth = step.truth.pose;
        self.tick += 1;
        Some(row)
    }

    /// Runs until the course is done or `max_steps` ticks have run, handing every tick to
    /// `on_step`.
    pub fn run(mut self, max_steps: u64, mut on_step: impl FnMut(&StepRow)) -> Outcome {
        let mut completed = false;
        while self.tick < max_steps {
            match self.tick() {
                Some(row) => on_step(&row),
                None => {
                    completed = true;
                    break;
                }
            }
        }
        let end_s = self.tick as f64 * self.dt_s;
        Outcome {
            final_estimate: self.estimator.advance_to(end_s).pose,
            final_truth: self.truth,
            steps: self.tick,
            sim_time_s: end_s,
            completed,
            refused: Some(self.refused),
            waypoints: self.tracker.into_results(),
        }
    }
}
