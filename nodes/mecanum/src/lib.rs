//! `omni-mecanum`: the robot model, pure math.
//!
//! * [`kinematics`]: seed eq. (2) and (4), body twist <-> four wheel speeds.
//! * [`frames`]: seed eq. (3), world <-> body rotation.
//! * [`se2`]: exact motion under a constant body twist, angle wrapping.
//! * [`calibration`]: seed eq. (1), duty <-> wheel speed with a dead zone.
//! * [`lag`]: the wheels' first-order response to their commanded speed (the plant's wheels,
//!   the estimator's prediction).
//! * [`drive`]: body twist -> four MegaPi duties (saturation, quantisation, dead zone, wiring),
//!   the one mapping the motor bridge and the simulator both use.
//! * [`robot`]: `robot.toml`, loaded and validated; [`camera`]: its camera's intrinsics (a
//!   pinhole with lens distortion: a pixel from a point, a ray from a pixel).
//! * [`rng`]: a small seeded generator (the simulators' noise repeats exactly).
//! * [`safety`] and [`intake`]: the command gate (sources by rank, deadman, e-stop) and the
//!   decoder in front of it that the motor bridge and the simulator share.
//! * [`config`]: TOML loading whose errors name the file, the key and the line (every config of
//!   every node goes through it).

pub mod calibration;
pub mod camera;
pub mod config;
pub mod drive;
pub mod fit;
pub mod frames;
pub mod intake;
pub mod kinematics;
pub mod lag;
pub mod params;
pub mod rng;
pub mod robot;
pub mod safety;
pub mod se2;

pub use calibration::{DeadZoneMode, WheelCalibration};
pub use drive::{DriveError, DriveModel, DriveOutput, MotorWiring, Slowest};
pub use intake::{Heard, Intake, StatusKey, StatusPacer};
pub use kinematics::Geometry;
pub use lag::{LagStep, MotorLag};
pub use rng::Rng;
pub use robot::{CameraConfig, RobotConfig, Safety};
pub use safety::{GateError, GateState, SafetyGate};
pub use se2::{integrate_body_twist, wrap_angle};
