//! [`SimulatorCore`]: the simulator node in place of the motor bridge: the bridge's own intake
//! ([`Intake`]: decoding, sources by rank, deadman, e-stop) and drive mapping, then the plant;
//! with a landmark map, the camera ([`SimCamera`]) looking from the plant's true pose.

use omni_mecanum::drive::DriveOutput;
use omni_mecanum::robot::RobotConfig;
use omni_mecanum::{GateError, Heard, Intake, SafetyGate};
use omni_protocol::{
    BridgeStatus, Detection, Header, LinkStatus, Pose2, PoseEstimate, Twist2, WheelState,
};

use crate::{Frame, Plant, PlantConfig, SimCamera};

/// The name the simulator reports in `state/bridge`.
pub const NODE: &str = "simulator";

/// One simulator step's reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimStep {
    /// What the bridge would report for the duties applied from the step's start: the duties
    /// and their nominal omegas (`robot.toml`'s model, what the estimator believes). Header left
    /// default: the shell's publisher stamps it.
    pub wheels: WheelState,
    /// The true pose at the step's end, with the true world twist.
    pub truth: PoseEstimate,
}

/// The simulator node's core: intake + drive mapping (as the bridge) + plant.
#[derive(Debug, Clone)]
pub struct SimulatorCore {
    /// What the plant is built on, for [`SimulatorCore::set_plant_config`].
    robot: RobotConfig,
    plant_config: PlantConfig,
    intake: Intake,
    plant: Plant,
    /// What the wheels were told at the previous [`SimulatorCore::advance`] (real-time use).
    applied: DriveOutput,
    /// Cumulative wheel angles of the duties applied, rad (what the bridge reports).
    angle_rad: [f64; 4],
    /// Only with a landmark map.
    camera: Option<SimCamera>,
}

impl SimulatorCore {
    /// The plant's figures it runs with.
    pub fn plant_config(&self) -> &PlantConfig {
        &self.plant_config
    }

    /// Other (validated) plant figures from the next step on, set at runtime
    /// ([`Plant::reconfigure`]).
    pub fn set_plant_config(&mut self, config: PlantConfig) {
        self.plant.reconfigure(&self.robot, &config);
        self.plant_config = config;
    }

    pub fn new(robot: &RobotConfig, plant: &PlantConfig, initial: Pose2) -> Self {
        let gate = SafetyGate::new(robot.drive_model(), robot.safety, &robot.sources);
        Self {
            robot: robot.clone(),
            plant_config: *plant,
            intake: Intake::new(gate),
            plant: Plant::new(robot, plant, initial),
            applied: DriveOutput::STOP,
            angle_rad: [0.0; 4],
            camera: None,
        }
    }

    /// This simulator with a camera (`SimCamera::for_robot` builds the one a map, `robot.toml`
    /// and the plant file describe).
    pub fn with_camera(mut self, camera: SimCamera) -> Self {
        self.camera = Some(camera);
        self
    }

    pub fn camera(&self) -> Option<&SimCamera> {
        self.camera.as_ref()
    }

    pub fn camera_mut(&mut self) -> Option<&mut SimCamera> {
        self.camera.as_mut()
    }

    /// The camera at `now_s`, the plant's pose being the truth then (after
    /// [`SimulatorCore::advance`] at `now_s`, or after [`SimulatorCore::step`] from `t` for `dt`
    /// with `now_s = t + dt`): takes an image if one is due, and returns the oldest frame whose
    /// latency has passed. Call until `None` (a slow tick may find two due); `None` at once
    /// without a camera.
    pub fn look(&mut self, now_s: f64) -> Option<Frame> {
        let truth = self.plant.pose();
        let camera = self.camera.as_mut()?;
        camera.capture(now_s, truth);
        camera.due(now_s)
    }

    /// [`SimulatorCore::look`], with what an image shows said by `see` from the true pose (the
    /// rendered camera's pixels through the detector) instead of the camera's model.
    pub fn look_seen(
        &mut self,
        now_s: f64,
        see: impl FnOnce(Pose2, &mut Vec<Detection>),
    ) -> Option<Frame> {
        let truth = self.plant.pose();
        let camera = self.camera.as_mut()?;
        camera.capture_seen(now_s, |detections| see(truth, detections));
        camera.due(now_s)
    }

    /// A raw sample from `omni/<robot>/cmd/**`: the bridge's intake, byte for byte.
    pub fn on_sample(&mut self, topic: &str, encoding: &str, payload: &[u8], now_s: f64) -> Heard {
        self.intake.on_sample(topic, encoding, payload, now_s)
    }

    /// A body twist from `source` received at `now_s`. A refused twist (non-finite, absurd)
    /// zeroes the wheels, exactly as on the bridge.
    pub fn on_twist(&mut self, source: &str, twist: Twist2, now_s: f64) -> Result<(), GateError> {
        self.intake.gate_mut().on_twist(source, twist, now_s)
    }

    /// Engages the e-stop (latches); whether it was not latched.
    pub fn engage(&mut self, reason: &str) -> bool {
        self.intake.gate_mut().engage(reason)
    }

    /// Releases the e-stop; whether it was latched.
    pub fn release(&mut self) -> bool {
        self.intake.gate_mut().release()
    }

    /// The `state/bridge` status the simulator publishes in the bridge's place.
    pub fn status(&self) -> BridgeStatus {
        self.intake.status(NODE, LinkStatus::Simulated).bounded()
    }

    fn wheels(&self, out: &DriveOutput) -> WheelState {
        WheelState {
            header: Header::default(),
            omega: out.omega,
            duty: out.duty,
            angle_rad: self.angle_rad,
        }
    }

    fn turn(&mut self, omega: [f64; 4], dt_s: f64) {
        for (a, w) in self.angle_rad.iter_mut().zip(omega) {
            *a += w * dt_s;
        }
    }

    /// Runs the plant from `now_s` for `dt_s` with the duties the gate allows at `now_s`.
    pub fn step(&mut self, now_s: f64, dt_s: f64) -> SimStep {
        let out: DriveOutput = self.intake.gate_mut().output(now_s);
        let wheels = self.wheels(&out);
        self.plant.step(out.duty, dt_s);
        self.turn(out.omega, dt_s);
        SimStep {
            wheels,
            truth: PoseEstimate {
                header: Header::default(),
                pose: self.plant.pose(),
                twist: self.plant.world_twist(),
                gaps: 0,
                last_gap_s: 0.0,
                covariance: [0.0; 6],
                through: None,
            },
        }
    }

    /// Real time, where the coming interval is not known in advance (the simulator node): runs
    /// the plant over the `elapsed_s` that has passed since the previous call with the duties
    /// applied then, then applies the duties the gate allows at `now_s`, held until the next
    /// call. The wheel state (stamped now by the shell) and the truth are both at `now_s`, so
    /// an estimator integrating between stamps follows the plant exactly.
    pub fn advance(&mut self, now_s: f64, elapsed_s: f64) -> SimStep {
        self.plant.step(self.applied.duty, elapsed_s);
        self.turn(self.applied.omega, elapsed_s);
        self.applied = self.intake.gate_mut().output(now_s);
        SimStep {
            wheels: self.wheels(&self.applied),
            truth: PoseEstimate {
                header: Header::default(),
                pose: self.plant.pose(),
                twist: self.plant.world_twist(),
                gaps: 0,
                last_gap_s: 0.0,
                covariance: [0.0; 6],
                through: None,
            },
        }
    }

    pub fn gate(&self) -> &SafetyGate {
        self.intake.gate()
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }
}
