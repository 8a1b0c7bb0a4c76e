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
//!
//! With landmarks ([`Localization`]), the simulator's camera looks from the true pose at `t`
//! at the start of each tick (after step 1), and every frame whose latency has passed is fused
//! by the estimator's EKF at its capture time before the controller sees the pose: the same
//! order as across processes, where `sense/landmarks` and `state/wheels` reach the estimator
//! independently. [`Lockstep::with_rendered_camera`] puts the real detector in the camera's
//! place: each image is rendered from the true pose and its tags found in the pixels
//! (`omni-tags`, as `omni tags` does), on the same frame clock and latency.
//!
//! [`seed`] is not part of the stack: the seed's own simulation algorithm, transcribed, the
//! reference seed mode is tested against and `omni bench sim` measures against.

pub mod seed;

use omni_controller::{Controller, ControllerParams};
use omni_estimator::{EkfConfig, Estimator, LandmarkCounts, Measurement, SlamConfig};
use omni_landmarks::LandmarkMap;
use omni_mecanum::RobotConfig;
use omni_planner::{Course, CourseTracker, Planner};
use omni_protocol::{GoalStatus, Pose2, Twist2};
use omni_simulator::{PlantConfig, Renderer, SimCamera, SimulatorCore};
use omni_tags::{DetectorError, DetectorOptions, TagSight};

/// How the estimator knows where the robot is.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum Localization {
    /// The wheels alone (the seed's open loop).
    #[default]
    DeadReckoning,
    /// An EKF: the wheels, and the camera's detections of the landmarks of this map, whose
    /// poses it knows.
    Map(LandmarkMap),
    /// EKF-SLAM: the camera sees the landmarks of this map (the truth on the walls); the
    /// estimator starts with none and maps them as it sees them.
    Slam { walls: LandmarkMap, slam: SlamConfig },
}

impl Localization {
    /// The landmarks really there, if any.
    pub fn walls(&self) -> Option<&LandmarkMap> {
        match self {
            Localization::DeadReckoning => None,
            Localization::Map(map) | Localization::Slam { walls: map, .. } => Some(map),
        }
    }
}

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
    pub localization: Localization,
    /// The EKF's numbers (used with landmarks; without, the pose is dead reckoning's).
    pub ekf: EkfConfig,
}

/// One tick, for a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRow {
    pub t_s: f64,
    /// The estimator's pose at `t_s`, which the controller acted on.
    pub estimate: Pose2,
    /// The estimate's covariance at `t_s`, the upper triangle xx, xy, xtheta, yy, ytheta,
    /// thetatheta (`PoseEstimate.covariance`; m^2, m*rad, rad^2).
    pub covariance: [f64; 6],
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
    /// With landmarks: each landmark on the walls, and what the estimator made of it.
    pub landmarks: Vec<LandmarkResult>,
    /// With landmarks: what the detections came to.
    pub detections: Option<LandmarkCounts>,
}

/// One landmark on the walls at the end of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkResult {
    pub id: u32,
    /// Where the estimator has it, metres (the map's position when localizing against a map;
    /// SLAM's estimate, `None` if never mapped).
    pub estimate: Option<[f64; 2]>,
    /// Where it really is, metres.
    pub truth: [f64; 2],
}

/// The rendered camera: the pixels and the detector that looks at them.
struct Eye {
    renderer: Renderer,
    sight: TagSight,
    /// Images looked at, and tags found in them.
    images: u64,
    found: u64,
}

impl std::fmt::Debug for Eye {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Eye").field("images", &self.images).field("found", &self.found).finish()
    }
}

/// The stack, wired.
#[derive(Debug)]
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
    /// A frame's detections as the estimator takes them (reused: a tick allocates nothing).
    measurements: Vec<Measurement>,
    /// With [`Lockstep::with_rendered_camera`].
    eye: Option<Eye>,
}

/// Waypoint records reserved up front (more are pushed as needed: once per waypoint, not per
/// tick).
const RESERVE_WAYPOINTS: u64 = 1 << 16;

impl Lockstep {
    pub fn new(setup: &Setup) -> Self {
        let planner = Planner::new(&setup.course);
        let reserve = planner.total_goals().unwrap_or(RESERVE_WAYPOINTS).min(RESERVE_WAYPOINTS);
        let tracker = CourseTracker::with_capacity(&setup.course, reserve as usize);
        let mut sim = SimulatorCore::new(&setup.robot, &setup.plant, setup.initial);
        let mut estimator = Estimator::new(setup.robot.geometry, setup.initial)
            .with_motor_lag(setup.robot.drive.motor_lag())
            .with_max_interval_s(Estimator::DEFAULT_MAX_INTERVAL_S.max(2.0 * setup.dt_s));
        if let Some(walls) = setup.localization.walls() {
            let camera = SimCamera::for_robot(&setup.robot, &setup.plant, walls);
            // The estimator believes robot.toml's mounting, which is where the simulated camera
            // sits: the camera's own calibration is not what these runs measure.
            let mount = camera.mount();
            sim = sim.with_camera(camera);
            estimator = estimator.with_ekf(setup.ekf);
            estimator = match &setup.localization {
                Localization::Slam { slam, .. } => estimator.with_slam(*slam, mount),
                _ => estimator.with_landmarks(walls, mount),
            };
        }
        Self {
            planner,
            controller: Controller::new(setup.controller)
                .for_drive(setup.robot.drive_model().slowest()),
            sim,
            estimator,
            dt_s: setup.dt_s,
            tick: 0,
            truth: setup.initial,
            last_status: None,
            tracker,
            refused: 0,
            measurements: Vec::with_capacity(omni_protocol::MAX_DETECTIONS),
            eye: None,
        }
    }

    /// The camera's frames rendered from the true pose (robot.toml's intrinsics, the plant
    /// file's `[camera.render]`) and looked at by the tag detector, instead of the camera's
    /// model of a detector: the detector tested alone on a virtual clock. A tick that takes an
    /// image then costs its rendering and detection (milliseconds), not microseconds. Nothing
    /// changes without landmarks (no camera).
    pub fn with_rendered_camera(
        mut self,
        setup: &Setup,
        options: DetectorOptions,
    ) -> Result<Self, DetectorError> {
        if let Some(walls) = setup.localization.walls() {
            let (renderer, _) = Renderer::for_robot(&setup.robot, &setup.plant, walls);
            let sight = TagSight::new(options, *renderer.camera(), walls.clone())?;
            self.eye = Some(Eye { renderer, sight, images: 0, found: 0 });
        }
        Ok(self)
    }

    /// With the rendered camera: images looked at, and tags found in them.
    pub fn rendered_images(&self) -> Option<(u64, u64)> {
        self.eye.as_ref().map(|e| (e.images, e.found))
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
        let mut estimate = self.estimator.advance_to(t);
        // The camera looks from the truth at `t`; what is due is fused where it was captured.
        while let Some(frame) = match &mut self.eye {
            None => self.sim.look(t),
            Some(eye) => self.sim.look_seen(t, |truth, detections| {
                let image = eye.renderer.image(truth).image;
                let sighting = eye.sight.look(&image);
                eye.images += 1;
                eye.found += sighting.detections.len() as u64;
                detections.extend(sighting.detections);
            }),
        } {
            self.measurements.clear();
            self.measurements.extend(frame.detections.iter().map(Measurement::from));
            estimate = self.estimator.on_landmarks(frame.capture_s, &self.measurements);
            if let Some(camera) = self.sim.camera_mut() {
                camera.recycle(frame);
            }
        }
        self.controller.on_pose(&estimate, t);
        self.planner.on_pose(&estimate.covariance);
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
            covariance: estimate.covariance,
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
    pub fn run(self, max_steps: u64, on_step: impl FnMut(&StepRow)) -> Outcome {
        self.run_then(max_steps, |_| {}, on_step)
    }

    /// [`Lockstep::run`], handing the stack to `at_end` after the last tick (for what the
    /// outcome does not carry: the SLAM map).
    pub fn run_then(
        mut self,
        max_steps: u64,
        at_end: impl FnOnce(&mut Lockstep),
        mut on_step: impl FnMut(&StepRow),
    ) -> Outcome {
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
        let final_estimate = self.estimator.advance_to(end_s).pose;
        let (landmarks, detections) = self.landmark_results();
        at_end(&mut self);
        Outcome {
            final_estimate,
            landmarks,
            detections,
            final_truth: self.truth,
            steps: self.tick,
            sim_time_s: end_s,
            completed,
            refused: Some(self.refused),
            waypoints: self.tracker.into_results(),
        }
    }

    /// The landmarks on the walls against the estimator's, and the detection counts.
    fn landmark_results(&mut self) -> (Vec<LandmarkResult>, Option<LandmarkCounts>) {
        let Some(walls) = self.sim.camera().map(|c| c.landmarks().to_vec()) else {
            return (Vec::new(), None);
        };
        let mapped: Option<Vec<_>> = self.estimator.slam_mut().map(|slam| {
            slam.flush();
            slam.landmarks().collect()
        });
        let results = walls
            .iter()
            .map(|w| {
                let estimate = match &mapped {
                    Some(m) => m.iter().find(|l| l.id == w.id).map(|l| [l.x_m, l.y_m]),
                    None => Some([w.x_m, w.y_m]),
                };
                LandmarkResult { id: w.id, estimate, truth: [w.x_m, w.y_m] }
            })
            .collect();
        (results, Some(self.estimator.landmark_counts()))
    }

    /// The estimator (its counts, its SLAM map).
    pub fn estimator_mut(&mut self) -> &mut Estimator {
        &mut self.estimator
    }
}
