//! `omni-simulator`: the plant that replaces the real robot.
//!
//! * [`PlantConfig`] (`configs/plants/*.toml`): how the simulated robot differs from the model
//!   the rest of the stack believes (`robot.toml`): per-wheel true gain and dead zone, a
//!   first-order motor lag, wheel slip and noise from a seeded RNG.
//! * [`Plant`]: four duties in (what the bridge would send), the TRUE pose out, integrated
//!   exactly (see [`Plant::step`]).
//! * [`SimulatorCore`]: what the simulator node does in place of the motor bridge: the same
//!   intake (sources by rank, deadman, e-stop) and drive mapping as the bridge, then the
//!   plant. It reports the [`WheelState`] the bridge would report (the nominal omegas of the
//!   duties: what the estimator believes) and the true pose (`sim/truth`).
//! * [`SimCamera`] (`[camera]` of the plant file, [`PlantCamera`]): the landmarks of a map the
//!   robot's camera sees from the true pose, with noise, dropouts, wrong ids, rate and latency.
//! * [`Rng`]: a tiny seeded generator (SplitMix64 + Box-Muller), so runs repeat exactly
//!   (`omni_mecanum::rng`, re-exported: the rendered camera draws from it too).
//!
//! All pure: no I/O, no clock; time comes in as arguments.

pub mod camera;
mod core;
pub mod rendered;
pub mod shell;

pub use crate::camera::{Frame, FrameClock, PlantCamera, SimCamera};
pub use crate::core::{SimStep, SimulatorCore};
pub use crate::rendered::Renderer;

pub use omni_mecanum::Rng;
use omni_mecanum::config::{Invalid, Validate};
use omni_mecanum::robot::RobotConfig;
use omni_mecanum::{Geometry, MotorLag, WheelCalibration, frames, integrate_body_twist};
use omni_protocol::{Pose2, Twist2, Wheel};
use serde::{Deserialize, Serialize};

/// How one simulated wheel really responds (absent: exactly as `robot.toml` says).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantWheel {
    /// True gain / nominal gain (1.03: the wheel turns 3 % faster than `robot.toml` believes).
    #[serde(default = "one")]
    pub gain_scale: f64,
    /// The true gain, rad/s per duty, whatever `robot.toml` says (instead of `gain_scale`): a
    /// plant that stays the same robot when the model is calibrated against it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_rad_s_per_duty: Option<f64>,
    /// The true dead zone, duty units; absent: `robot.toml`'s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dead_zone_duty: Option<f64>,
}

impl Default for PlantWheel {
    fn default() -> Self {
        Self { gain_scale: 1.0, gain_rad_s_per_duty: None, dead_zone_duty: None }
    }
}

fn one() -> f64 {
    1.0
}

/// Per wheel, fl, fr, rl, rr.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantWheels {
    pub fl: PlantWheel,
    pub fr: PlantWheel,
    pub rl: PlantWheel,
    pub rr: PlantWheel,
}

impl PlantWheels {
    /// Order fl, fr, rl, rr.
    pub fn all(&self) -> [PlantWheel; 4] {
        [self.fl, self.fr, self.rl, self.rr]
    }
}

/// The fraction of the kinematic body velocity lost to wheel slip, per component (mecanum
/// rollers slip more when strafing than when driving straight).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Slip {
    pub vx: f64,
    pub vy: f64,
    pub wz: f64,
}

/// Random variation of the wheels.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Standard deviation of a multiplicative factor on each wheel's true omega, drawn afresh
    /// for each wheel at each step (0.02: about 2 % speed ripple).
    pub omega_rel: f64,
}

/// `configs/plants/*.toml`. An empty file is the ideal plant: the nominal model exactly.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// RNG seed: the same seed, the same run.
    #[serde(default)]
    pub seed: u64,
    /// First-order motor lag time constant, seconds (0: the wheels follow the duty at once).
    #[serde(default)]
    pub motor_lag_s: f64,
    /// With a lag, each step is integrated in this many pieces (see [`Plant::step`]).
    #[serde(default = "default_lag_pieces")]
    pub lag_pieces: u32,
    /// The true wheel radius and lx + ly (`[geometry]`); absent: `robot.toml`'s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometry: Option<Geometry>,
    #[serde(default)]
    pub wheels: PlantWheels,
    #[serde(default)]
    pub slip: Slip,
    #[serde(default)]
    pub noise: Noise,
    /// The camera (`[camera]`), used when the simulation has a landmark map; absent:
    /// [`PlantCamera::default`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<PlantCamera>,
}

fn default_lag_pieces() -> u32 {
    8
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            motor_lag_s: 0.0,
            lag_pieces: default_lag_pieces(),
            geometry: None,
            wheels: PlantWheels::default(),
            slip: Slip::default(),
            noise: Noise::default(),
            camera: None,
        }
    }
}

impl PlantConfig {
    /// What `omni param set` may not change while the simulator runs: the seed (the noise
    /// stream is already running), the true geometry and the camera (the renderer and the
    /// camera's schedule are built from them at the start).
    pub fn read_only() -> Vec<omni_mecanum::params::ReadOnly> {
        use omni_mecanum::params::ReadOnly;
        vec![
            ReadOnly { pattern: "seed", why: "the noise stream started with it" },
            ReadOnly { pattern: "geometry", why: "the robot the simulation was built on" },
            ReadOnly { pattern: "camera", why: "the camera the simulation was built with" },
        ]
    }
}

impl Validate for PlantConfig {
    fn validate(&self) -> Result<(), Invalid> {
        let finite_in = |key: &str, v: f64, lo: f64, hi: f64, what: &str| {
            if v.is_finite() && v >= lo && v < hi {
                Ok(())
            } else {
                Err(Invalid::new(key, format!("must be {what}, got {v}")))
            }
        };
        finite_in("motor_lag_s", self.motor_lag_s, 0.0, 10.0, "0 <= lag < 10 s")?;
        if !(1..=1000).contains(&self.lag_pieces) {
            return Err(Invalid::new(
                "lag_pieces",
                format!("must be 1..=1000, got {}", self.lag_pieces),
            ));
        }
        for (wheel, w) in Wheel::ALL.iter().zip(self.wheels.all()) {
            if !(w.gain_scale.is_finite() && w.gain_scale > 0.0) {
                return Err(Invalid::new(
                    format!("wheels.{wheel}.gain_scale"),
                    format!("must be a positive number, got {}", w.gain_scale),
                ));
            }
            if let Some(g) = w.gain_rad_s_per_duty {
                if !(g.is_finite() && g > 0.0) {
                    return Err(Invalid::new(
                        format!("wheels.{wheel}.gain_rad_s_per_duty"),
                        format!("must be a positive number, got {g}"),
                    ));
                }
                if w.gain_scale != 1.0 {
                    return Err(Invalid::new(
                        format!("wheels.{wheel}.gain_scale"),
                        "give the true gain_rad_s_per_duty or a gain_scale of robot.toml's, not both",
                    ));
                }
            }
            if let Some(dz) = w.dead_zone_duty {
                finite_in(
                    &format!("wheels.{wheel}.dead_zone_duty"),
                    dz,
                    0.0,
                    255.0,
                    "0 <= dead zone < 255",
                )?;
            }
        }
        if let Some(g) = self.geometry {
            finite_in("geometry.wheel_radius_m", g.wheel_radius_m, 1e-3, 1.0, "0.001 <= r < 1 m")?;
            finite_in(
                "geometry.lx_plus_ly_m",
                g.lx_plus_ly_m,
                1e-3,
                10.0,
                "0.001 <= lx + ly < 10 m",
            )?;
        }
        finite_in("slip.vx", self.slip.vx, 0.0, 1.0, "a fraction 0 <= slip < 1")?;
        finite_in("slip.vy", self.slip.vy, 0.0, 1.0, "a fraction 0 <= slip < 1")?;
        finite_in("slip.wz", self.slip.wz, 0.0, 1.0, "a fraction 0 <= slip < 1")?;
        finite_in("noise.omega_rel", self.noise.omega_rel, 0.0, 1.0, "0 <= noise < 1")?;
        self.camera.as_ref().map_or(Ok(()), PlantCamera::validate)
    }
}

/// The simulated robot body: true wheel response and true pose.
#[derive(Debug, Clone)]
pub struct Plant {
    geometry: Geometry,
    /// The true calibration of each wheel.
    calibration: [WheelCalibration; 4],
    /// The true wheels' response ([`omni_mecanum::lag`]).
    motor_lag: MotorLag,
    lag_pieces: u32,
    /// 1 - slip, per body component.
    keep: Twist2,
    noise_rel: f64,
    rng: Rng,
    /// True wheel speeds now, rad/s (the lag's state).
    omega: [f64; 4],
    pose: Pose2,
}

impl Plant {
    /// The plant `config` describes, built on the nominal robot, at rest at `initial`.
    pub fn new(robot: &RobotConfig, config: &PlantConfig, initial: Pose2) -> Self {
        let nominal = robot.drive_model().calibration;
        let calibration = std::array::from_fn(|i| {
            let w = config.wheels.all()[i];
            WheelCalibration {
                gain_rad_s_per_duty: w
                    .gain_rad_s_per_duty
                    .unwrap_or(nominal[i].gain_rad_s_per_duty * w.gain_scale),
                dead_zone_duty: w.dead_zone_duty.unwrap_or(nominal[i].dead_zone_duty),
            }
        });
        let s = config.slip;
        Self {
            geometry: config.geometry.unwrap_or(robot.geometry),
            calibration,
            motor_lag: MotorLag::new(config.motor_lag_s),
            lag_pieces: config.lag_pieces.max(1),
            keep: Twist2::new(1.0 - s.vx, 1.0 - s.vy, 1.0 - s.wz),
            noise_rel: config.noise.omega_rel,
            rng: Rng::new(config.seed),
            omega: [0.0; 4],
            pose: initial,
        }
    }

    /// The plant `config` describes from now on (set at runtime): where it is, how fast its
    /// wheels turn and its noise stream are kept.
    pub fn reconfigure(&mut self, robot: &RobotConfig, config: &PlantConfig) {
        let (omega, rng) = (self.omega, self.rng.clone());
        *self = Self { omega, rng, ..Plant::new(robot, config, self.pose) };
    }

    /// The true pose.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Puts the robot somewhere, at rest.
    pub fn reset(&mut self, pose: Pose2) {
        self.pose = pose;
        self.omega = [0.0; 4];
    }

    /// True wheel speeds now, rad/s.
    pub fn omega(&self) -> [f64; 4] {
        self.omega
    }

    /// The true body twist now (wheel speeds through the kinematics, less slip).
    pub fn body_twist(&self) -> Twist2 {
        self.slipped(self.geometry.forward(self.omega))
    }

    /// The true world twist now.
    pub fn world_twist(&self) -> Twist2 {
        frames::body_to_world(self.pose.theta, self.body_twist())
    }

    /// Holds `duty` (kinematic sign convention, fl, fr, rl, rr: the wiring signs are a matter
    /// of the wire) for `dt_s` and returns the true pose at the end.
    ///
    /// Each wheel's target speed is its true calibration of the duty (gain, dead zone) times a
    /// noise factor drawn once per step. Without lag the wheels are at the target at once and
    /// the body twist is constant: one exact SE(2) step. With a lag the wheel speeds follow
    /// `omega' = (target - omega) / lag` in closed form, and the pose is integrated in
    /// `lag_pieces` pieces, each an exact SE(2) step at that piece's exact mean wheel speed: the
    /// wheel speeds carry no error, the pose only the (second-order, sub-micrometre at 20 Hz
    /// and 8 pieces) error of holding each piece's twist at its mean.
    pub fn step(&mut self, duty: [i16; 4], dt_s: f64) -> Pose2 {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return self.pose;
        }
        let mut target: [f64; 4] = std::array::from_fn(|i| self.calibration[i].omega(duty[i]));
        if self.noise_rel > 0.0 {
            for t in &mut target {
                *t *= 1.0 + self.noise_rel * self.rng.normal();
            }
        }
        if self.motor_lag.tau_s() <= 0.0 {
            self.omega = target;
            self.pose = integrate_body_twist(self.pose, self.body_twist(), dt_s);
            return self.pose;
        }
        let h = dt_s / f64::from(self.lag_pieces);
        let piece = self.motor_lag.over(h);
        for _ in 0..self.lag_pieces {
            let mean: [f64; 4] = std::array::from_fn(|i| piece.hold(&mut self.omega[i], target[i]));
            let body = self.slipped(self.geometry.forward(mean));
            self.pose = integrate_body_twist(self.pose, body, h);
        }
        self.pose
    }

    fn slipped(&self, t: Twist2) -> Twist2 {
        Twist2::new(t.vx * self.keep.vx, t.vy * self.keep.vy, t.wz * self.keep.wz)
    }
}
