//! `robot.toml`: the robot's geometry, wheel calibration, wiring and safety limits.

use std::collections::BTreeMap;

use omni_protocol::{SourceName, Wheel};
use serde::{Deserialize, Serialize};

use crate::calibration::{DeadZoneMode, MEGAPI_MAX_DUTY, WheelCalibration};
use crate::camera::PinholeCamera;
use crate::config::{Invalid, Validate};
use crate::drive::{DriveModel, MotorWiring};
use crate::kinematics::Geometry;

/// The seed's robot, as shipped in `configs/robot.toml`.
pub const SEED_ROBOT_TOML: &str = include_str!("../../../configs/robot.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub geometry: Geometry,
    #[serde(default)]
    pub drive: DriveSettings,
    pub wheels: Wheels,
    #[serde(default)]
    pub safety: Safety,
    /// The command sources and their ranks (`[sources.<name>]`); absent: [`default_sources`].
    #[serde(default = "default_sources")]
    pub sources: BTreeMap<String, SourceConfig>,
    /// The camera that sees the landmarks (`[camera]`); absent: none fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraConfig>,
}

/// `[camera]`: where the camera sits on the robot and what it sees. Plain numbers as written;
/// `omni-landmarks` turns them into its `CameraMount` (`CameraMount::from(&CameraConfig)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// The camera's centre forward of the robot's centre, body frame, metres.
    pub x_m: f64,
    /// Left of the robot's centre, metres.
    pub y_m: f64,
    /// The optical axis, counter-clockwise from the robot's forward axis, degrees.
    pub yaw_deg: f64,
    /// The horizontal field of view, degrees (a tag is seen within +-fov/2 of the axis).
    #[serde(default = "default_fov_deg")]
    pub fov_deg: f64,
    /// `[camera.intrinsics]`: the image size, focal lengths, principal point and distortion a
    /// calibration gives (OpenCV's `camera_matrix` and `distortion_coefficients`); absent: an
    /// ideal 640 x 480 pinhole spanning `fov_deg` ([`CameraConfig::pinhole`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<PinholeCamera>,
}

fn default_fov_deg() -> f64 {
    70.0
}

/// No `[camera]`: one at the robot's centre looking forward, 70 deg across, ideal.
impl Default for CameraConfig {
    fn default() -> Self {
        Self { x_m: 0.0, y_m: 0.0, yaw_deg: 0.0, fov_deg: default_fov_deg(), intrinsics: None }
    }
}

impl CameraConfig {
    /// The field of view, radians.
    pub fn fov_rad(&self) -> f64 {
        self.fov_deg.to_radians()
    }

    /// The camera's intrinsics: `[camera.intrinsics]`, or an ideal 640 x 480 pinhole whose
    /// image spans `fov_deg` across.
    pub fn pinhole(&self) -> PinholeCamera {
        self.intrinsics.unwrap_or_else(|| PinholeCamera::ideal(640, 480, self.fov_rad()))
    }

    fn validate(&self) -> Result<(), Invalid> {
        if let Some(intrinsics) = &self.intrinsics {
            intrinsics.validate().map_err(|e| {
                Invalid::new(
                    format!("camera.intrinsics.{}", e.field),
                    format!("{}, got {}", e.rule, e.value),
                )
            })?;
        }
        for (key, v, limit) in [("x_m", self.x_m, 2.0), ("y_m", self.y_m, 2.0)] {
            if !(v.is_finite() && v.abs() <= limit) {
                return Err(Invalid::new(
                    format!("camera.{key}"),
                    format!("must be a finite number within +-{limit} m of the centre, got {v}"),
                ));
            }
        }
        if !(self.yaw_deg.is_finite() && self.yaw_deg.abs() <= 360.0) {
            return Err(Invalid::new(
                "camera.yaw_deg",
                format!("must be a finite angle within +-360 deg, got {}", self.yaw_deg),
            ));
        }
        if !(self.fov_deg.is_finite() && self.fov_deg > 0.0 && self.fov_deg < 180.0) {
            return Err(Invalid::new(
                "camera.fov_deg",
                format!("must be 0 < fov < 180 deg, got {}", self.fov_deg),
            ));
        }
        Ok(())
    }
}

/// One command source (`cmd/twist/<name>`): the bridge obeys the highest `priority` whose last
/// command is younger than its `timeout_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    /// Higher wins; no two sources share one.
    pub priority: u32,
    /// Silent for this long, the source no longer counts, seconds; absent:
    /// `safety.command_timeout_s` (the deadman).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timeout_s: Option<f64>,
}

/// The sources of a `robot.toml` without `[sources]`: a person at the keyboard (`teleop`,
/// `omni drive`) above the course `controller`.
pub fn default_sources() -> BTreeMap<String, SourceConfig> {
    BTreeMap::from([
        ("teleop".to_owned(), SourceConfig { priority: 100, timeout_s: None }),
        ("controller".to_owned(), SourceConfig { priority: 10, timeout_s: None }),
    ])
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveSettings {
    /// Largest |duty| ever sent, 1..=255.
    pub max_duty: i16,
    pub dead_zone_mode: DeadZoneMode,
    /// The wheels' first-order time constant (0..=1 s; 0, the seed's model: at the commanded
    /// speed at once): the estimator predicts the motion with it ([`crate::lag`]).
    pub motor_lag_s: f64,
}

impl Default for DriveSettings {
    fn default() -> Self {
        Self { max_duty: MEGAPI_MAX_DUTY, dead_zone_mode: DeadZoneMode::Boost, motor_lag_s: 0.0 }
    }
}

impl DriveSettings {
    /// [`DriveSettings::motor_lag_s`] as the law.
    pub fn motor_lag(&self) -> crate::MotorLag {
        crate::MotorLag::new(self.motor_lag_s)
    }
}

/// Per wheel: where it is plugged in and how it responds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelConfig {
    pub port: u8,
    pub sign: i8,
    pub gain_rad_s_per_duty: f64,
    #[serde(default)]
    pub dead_zone_duty: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wheels {
    pub fl: WheelConfig,
    pub fr: WheelConfig,
    pub rl: WheelConfig,
    pub rr: WheelConfig,
}

impl Wheels {
    /// Order fl, fr, rl, rr.
    pub fn all(&self) -> [WheelConfig; 4] {
        [self.fl, self.fr, self.rl, self.rr]
    }
}

/// What the actuator nodes (bridge, simulator) enforce whatever they are told.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Deadman: no command for this long -> all motors zero, seconds.
    pub command_timeout_s: f64,
    /// A twist faster than this is absurd and refused, m/s (on |(vx, vy)|).
    pub max_speed_m_s: f64,
    /// A turn faster than this is absurd and refused, rad/s.
    pub max_wz_rad_s: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Self { command_timeout_s: 0.3, max_speed_m_s: 1.5, max_wz_rad_s: 6.0 }
    }
}

/// The MegaPi's motor ports (the encoder/DC ports 1-4 and 9-12 on its shields).
pub const MEGAPI_MOTOR_PORTS: [u8; 8] = [1, 2, 3, 4, 9, 10, 11, 12];

impl RobotConfig {
    /// The built-in seed robot.
    pub fn seed() -> RobotConfig {
        crate::config::parse("<built-in robot.toml>", SEED_ROBOT_TOML)
            .expect("the built-in robot.toml is valid (checked by a test)")
    }

    pub fn drive_model(&self) -> DriveModel {
        let wheels = self.wheels.all();
        DriveModel {
            geometry: self.geometry,
            calibration: wheels.map(|w| WheelCalibration {
                gain_rad_s_per_duty: w.gain_rad_s_per_duty,
                dead_zone_duty: w.dead_zone_duty,
            }),
            wiring: wheels.map(|w| MotorWiring { port: w.port, sign: w.sign }),
            max_duty: self.drive.max_duty,
            dead_zone_mode: self.drive.dead_zone_mode,
        }
    }
}

fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("must be a positive number, got {v}")))
    }
}

impl Validate for RobotConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("geometry.wheel_radius_m", self.geometry.wheel_radius_m)?;
        positive("geometry.lx_plus_ly_m", self.geometry.lx_plus_ly_m)?;
        if !(1..=MEGAPI_MAX_DUTY).contains(&self.drive.max_duty) {
            return Err(Invalid::new(
                "drive.max_duty",
                format!("must be 1..={MEGAPI_MAX_DUTY}, got {}", self.drive.max_duty),
            ));
        }
        let lag = self.drive.motor_lag_s;
        if !(lag.is_finite() && (0.0..=1.0).contains(&lag)) {
            return Err(Invalid::new(
                "drive.motor_lag_s",
                format!("must be 0..=1 seconds, got {lag}"),
            ));
        }
        let mut ports = Vec::new();
        for (wheel, w) in Wheel::ALL.iter().zip(self.wheels.all()) {
            let key = |k: &str| format!("wheels.{wheel}.{k}");
            if !MEGAPI_MOTOR_PORTS.contains(&w.port) {
                return Err(Invalid::new(
                    key("port"),
                    format!("{} is not a MegaPi motor port (1-4, 9-12)", w.port),
                ));
            }
            if ports.contains(&w.port) {
                return Err(Invalid::new(
                    key("port"),
                    format!("port {} is used by two wheels", w.port),
                ));
            }
            ports.push(w.port);
            if w.sign != 1 && w.sign != -1 {
                return Err(Invalid::new(key("sign"), format!("must be 1 or -1, got {}", w.sign)));
            }
            positive(&key("gain_rad_s_per_duty"), w.gain_rad_s_per_duty)?;
            if !(w.dead_zone_duty.is_finite()
                && w.dead_zone_duty >= 0.0
                && w.dead_zone_duty < f64::from(self.drive.max_duty))
            {
                return Err(Invalid::new(
                    key("dead_zone_duty"),
                    format!("must be 0 <= dead zone < max_duty, got {}", w.dead_zone_duty),
                ));
            }
        }
        positive("safety.command_timeout_s", self.safety.command_timeout_s)?;
        positive("safety.max_speed_m_s", self.safety.max_speed_m_s)?;
        positive("safety.max_wz_rad_s", self.safety.max_wz_rad_s)?;
        if self.sources.is_empty() {
            return Err(Invalid::new("sources", "names no command source: nothing could drive"));
        }
        let mut priorities = BTreeMap::new();
        for (name, source) in &self.sources {
            let key = format!("sources.{name}");
            SourceName::new(name).map_err(|e| Invalid::new(&key, e.to_string()))?;
            if let Some(other) = priorities.insert(source.priority, name) {
                return Err(Invalid::new(
                    format!("{key}.priority"),
                    format!(
                        "{} is also {other}'s: every source needs its own rank",
                        source.priority
                    ),
                ));
            }
            if let Some(t) = source.timeout_s {
                positive(&format!("{key}.timeout_s"), t)?;
            }
        }
        if let Some(camera) = &self.camera {
            camera.validate()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::parse;

    #[test]
    fn shipped_robot_is_the_seed() {
        let robot = RobotConfig::seed();
        assert_eq!(robot.geometry, Geometry::SEED);
        for w in robot.wheels.all() {
            assert_eq!(w.gain_rad_s_per_duty, 0.141124);
            assert_eq!(w.dead_zone_duty, 0.0);
        }
        let m = robot.drive_model();
        assert_eq!(m.wiring.map(|w| (w.port, w.sign)), [(3, -1), (2, 1), (11, -1), (10, 1)]);
        assert_eq!(m.max_duty, 255);
    }

    fn with(find: &str, replace: &str) -> String {
        assert!(SEED_ROBOT_TOML.contains(find), "{find}");
        SEED_ROBOT_TOML.replacen(find, replace, 1)
    }

    fn error(text: &str) -> String {
        parse::<RobotConfig>("robot.toml", text).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_file_key_and_line() {
        let bad_port = with("port = 2", "port = 5");
        let line = bad_port.lines().position(|l| l.contains("port = 5")).unwrap() + 1;
        assert_eq!(
            error(&bad_port),
            format!("robot.toml:{line}: wheels.fr.port: 5 is not a MegaPi motor port (1-4, 9-12)")
        );
        assert!(error(&with("port = 2", "port = 3")).contains("used by two wheels"));
        assert!(error(&with("sign = 1", "sign = 2")).contains("wheels.fr.sign"));
        assert!(
            error(&with("wheel_radius_m = 0.0305", "wheel_radius_m = -1.0"))
                .contains("geometry.wheel_radius_m")
        );
        assert!(
            error(&with("wheel_radius_m = 0.0305", "wheel_radius_m = inf")).contains("positive")
        );
        let unknown = error(&with("\n[geometry]\n", "\n[geometry]\nwheel_radius = 1.0\n"));
        assert!(
            unknown.contains("unknown field") && unknown.starts_with("robot.toml:"),
            "{unknown}"
        );
        assert!(error("[geometry\n").starts_with("robot.toml:1:"));
        for lag in ["-0.01", "2.0", "nan"] {
            let text = with("motor_lag_s = 0.0 ", &format!("motor_lag_s = {lag} "));
            assert!(error(&text).contains("drive.motor_lag_s: must be 0..=1 seconds"), "{lag}");
        }
    }

    #[test]
    fn the_camera_is_optional_and_checked_by_key() {
        let camera = RobotConfig::seed().camera.expect("the RB5's camera is in robot.toml");
        assert_eq!(
            (camera.x_m, camera.y_m, camera.yaw_deg, camera.fov_deg),
            (0.05, 0.0, 0.0, 70.0)
        );
        let start = SEED_ROBOT_TOML.find("[camera]").unwrap();
        let end = start + SEED_ROBOT_TOML[start..].find("\n\n").unwrap();
        let without = format!("{}{}", &SEED_ROBOT_TOML[..start], &SEED_ROBOT_TOML[end..]);
        let robot = parse::<RobotConfig>("robot.toml", &without).unwrap();
        assert_eq!(robot.camera, None);
        let no_fov = with("fov_deg = 70.0", "");
        assert_eq!(parse::<RobotConfig>("robot.toml", &no_fov).unwrap().camera, Some(camera));
        let bad = with("fov_deg = 70.0", "fov_deg = 190.0");
        let line = bad.lines().position(|l| l.contains("fov_deg = 190")).unwrap() + 1;
        assert_eq!(
            error(&bad),
            format!("robot.toml:{line}: camera.fov_deg: must be 0 < fov < 180 deg, got 190")
        );
        assert!(error(&with("x_m = 0.05", "x_m = nan")).contains("camera.x_m"));
        assert!(error(&with("yaw_deg = 0.0", "yaw_deg = 1000.0")).contains("camera.yaw_deg"));
        let unknown = error(&with("[camera]\n", "[camera]\nz_m = 0.3\n"));
        assert!(unknown.contains("unknown field"), "{unknown}");
    }

    #[test]
    fn the_camera_intrinsics_default_to_an_ideal_pinhole_and_are_checked_by_key() {
        let camera = RobotConfig::seed().camera.unwrap();
        assert_eq!(camera.pinhole(), PinholeCamera::ideal(640, 480, 70f64.to_radians()));
        let intrinsics = "fov_deg = 70.0\n\n[camera.intrinsics]\nwidth_px = 1280\nheight_px = 720\n\
                          fx_px = 900.0\nfy_px = 901.0\ncx_px = 640.5\ncy_px = 360.5\nk1 = -0.1\n";
        let robot =
            parse::<RobotConfig>("robot.toml", &with("fov_deg = 70.0", intrinsics)).unwrap();
        let pinhole = robot.camera.unwrap().pinhole();
        assert_eq!(
            (pinhole.width_px, pinhole.fx_px, pinhole.k1, pinhole.k2),
            (1280, 900.0, -0.1, 0.0)
        );
        let bad =
            error(&with("fov_deg = 70.0", &intrinsics.replace("cx_px = 640.5", "cx_px = 2000.0")));
        assert!(
            bad.contains("camera.intrinsics.cx_px: must lie inside the image, got 2000"),
            "{bad}"
        );
        let unknown = error(&with("fov_deg = 70.0", &format!("{intrinsics}skew = 0.1\n")));
        assert!(unknown.contains("unknown field"), "{unknown}");
    }
}
