//! The EKF's numbers (`[ekf]`): process noise of the wheels, measurement noise of detections
//! that carry none, the history kept for late detections. Every field has a default (below,
//! with why), so an empty table is the default filter.

use omni_mecanum::config::{Invalid, Validate};
use omni_mecanum::params::ReadOnly;
use serde::{Deserialize, Serialize};

use crate::SlamConfig;

/// `[ekf]`. Process noise is a random walk: each interval adds variance proportional to what
/// it travelled (`sigma^2 * distance`), so the covariance after a drive is the same whatever
/// the wheel states' rate, and `*_sigma_*` is the standard deviation after one unit travelled
/// (1 m, 1 rad). The defaults are sized to the realistic plant (`configs/plants/realistic.toml`:
/// per-wheel gains 2..4 % off, 1 % forward / 5 % sideways / 3 % rotational slip, dead zones) and
/// to the RB5 reports (0.2 m per metre, ~5 deg per turn): generous, so the filter follows the
/// landmarks rather than odometry it has no reason to trust to the centimetre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EkfConfig {
    /// The start pose's standard deviation, each of x and y, metres: a robot put down by hand
    /// on a mark (0.01). Localization only: SLAM's map is in the frame of the start pose.
    pub initial_sigma_xy_m: f64,
    /// The start heading's standard deviation, radians (1 deg).
    pub initial_sigma_theta_rad: f64,
    /// Forward (body x) displacement error after 1 m forward, metres (0.05: gains a few % off).
    pub forward_sigma_m: f64,
    /// Sideways (body y) displacement error after 1 m sideways, metres (0.10: strafing rides
    /// on the rollers, which slip most).
    pub sideways_sigma_m: f64,
    /// Heading error after turning 1 rad, radians (0.05: 3 % rotational slip and more).
    pub turn_sigma_rad: f64,
    /// Heading error after driving 1 m (either direction), radians (0.10: wheels of unequal
    /// gain curve a straight drive, ~0.2 rad/m on the realistic plant at worst).
    pub drift_sigma_rad: f64,
    /// A gap that recovery could not fill (the path in it one approximated arc) has its
    /// standard deviations multiplied by this (3: the arc's length is measured, its shape is
    /// not).
    pub gap_noise_scale: f64,
    /// Motion lost outright (a pose resumed from without its wheel state, the wheel states
    /// after it gone): the robot may have moved this fast the whole time, m/s (0.30: the
    /// controller's top speed) ...
    pub lost_speed_m_s: f64,
    /// ... and turned this fast, rad/s (0.70: 40 deg/s).
    pub lost_turn_rad_s: f64,
    /// A detection without its own range noise: `range_sigma_m + range_sigma_per_m * range`
    /// (0.01 m + 2 %: an AprilTag's range noise grows with distance).
    pub range_sigma_m: f64,
    pub range_sigma_per_m: f64,
    /// A detection without its own bearing noise, radians (1 deg).
    pub bearing_sigma_rad: f64,
    /// A detection without its own yaw noise, radians (5 deg: a tag's orientation is the
    /// noisiest thing a detector reports).
    pub yaw_sigma_rad: f64,
    /// Use the tag's relative yaw (3 dof, gate 11.345) or range and bearing only (2 dof, gate
    /// 9.210). True: the yaw carries the heading directly.
    pub use_yaw: bool,
    /// Intervals kept for late detections (512: 5 s at 50 Hz with one duty change each).
    pub history_len: usize,
    /// Detections kept to re-apply after a late one (1024: 10 tags at 10 Hz for 10 s).
    pub measurements_len: usize,
    /// A detection captured longer ago than this is too late (counted, not applied),
    /// seconds (2.0: the RB5 reports say up to 0.5 s).
    pub max_latency_s: f64,
}

impl EkfConfig {
    /// Chi-square, 99 %, 3 degrees of freedom.
    pub const GATE_3DOF: f64 = 11.345;
    /// Chi-square, 99 %, 2 degrees of freedom.
    pub const GATE_2DOF: f64 = 9.210;

    /// The Mahalanobis gate for the configured measurement.
    pub fn gate(&self) -> f64 {
        if self.use_yaw { Self::GATE_3DOF } else { Self::GATE_2DOF }
    }

    /// The variance (x and y each, m^2; theta, rad^2) of `len_s` of motion lost outright.
    pub fn lost_variance(&self, len_s: f64) -> [f64; 3] {
        let len = len_s.max(0.0);
        let xy = (self.lost_speed_m_s * len).powi(2);
        [xy, xy, (self.lost_turn_rad_s * len).powi(2)]
    }

    /// Standard deviations of a detection at `range_m` whose detector gave `given` (0: none).
    pub fn sigma(&self, range_m: f64, given: [f64; 3]) -> [f64; 3] {
        let default = [
            self.range_sigma_m + self.range_sigma_per_m * range_m.abs(),
            self.bearing_sigma_rad,
            self.yaw_sigma_rad,
        ];
        std::array::from_fn(|i| {
            if given[i].is_finite() && given[i] > 0.0 { given[i] } else { default[i] }
        })
    }
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self {
            initial_sigma_xy_m: 0.01,
            initial_sigma_theta_rad: 1f64.to_radians(),
            forward_sigma_m: 0.05,
            sideways_sigma_m: 0.10,
            turn_sigma_rad: 0.05,
            drift_sigma_rad: 0.10,
            gap_noise_scale: 3.0,
            lost_speed_m_s: 0.30,
            lost_turn_rad_s: 0.70,
            range_sigma_m: 0.01,
            range_sigma_per_m: 0.02,
            bearing_sigma_rad: 1f64.to_radians(),
            yaw_sigma_rad: 5f64.to_radians(),
            use_yaw: true,
            history_len: 512,
            measurements_len: 1024,
            max_latency_s: 2.0,
        }
    }
}

impl Validate for EkfConfig {
    fn validate(&self) -> Result<(), Invalid> {
        // (key, value, whether 0 is allowed)
        let numbers = [
            ("initial_sigma_xy_m", self.initial_sigma_xy_m, true),
            ("initial_sigma_theta_rad", self.initial_sigma_theta_rad, true),
            ("forward_sigma_m", self.forward_sigma_m, true),
            ("sideways_sigma_m", self.sideways_sigma_m, true),
            ("turn_sigma_rad", self.turn_sigma_rad, true),
            ("drift_sigma_rad", self.drift_sigma_rad, true),
            ("lost_speed_m_s", self.lost_speed_m_s, true),
            ("lost_turn_rad_s", self.lost_turn_rad_s, true),
            ("range_sigma_per_m", self.range_sigma_per_m, true),
            ("gap_noise_scale", self.gap_noise_scale, false),
            ("range_sigma_m", self.range_sigma_m, false),
            ("bearing_sigma_rad", self.bearing_sigma_rad, false),
            ("yaw_sigma_rad", self.yaw_sigma_rad, false),
            ("max_latency_s", self.max_latency_s, false),
        ];
        for (key, v, zero) in numbers {
            if !(v.is_finite() && (v > 0.0 || (zero && v == 0.0))) {
                let bound = if zero { ">= 0" } else { "> 0" };
                return Err(Invalid::new(key, format!("must be a finite number {bound}, got {v}")));
            }
        }
        if self.gap_noise_scale < 1.0 {
            return Err(Invalid::new(
                "gap_noise_scale",
                format!(
                    "must be >= 1 (a gap is never better than a sample), got {}",
                    self.gap_noise_scale
                ),
            ));
        }
        for (key, n) in
            [("history_len", self.history_len), ("measurements_len", self.measurements_len)]
        {
            if !(16..=1 << 20).contains(&n) {
                return Err(Invalid::new(key, format!("must be 16..=1048576, got {n}")));
            }
        }
        Ok(())
    }
}

/// An estimator file (`configs/estimator/*.toml`, `--ekf FILE`): the EKF's numbers and
/// SLAM's. Either table, and every field in it, may be left out (the defaults).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    pub ekf: EkfConfig,
    pub slam: SlamConfig,
}

impl FilterConfig {
    /// What `omni param set` may not change while the estimator runs: SLAM's numbers (the
    /// map's size and how landmarks join it) and the sizes of the buffers, allocated at the
    /// start.
    pub fn read_only() -> Vec<ReadOnly> {
        vec![
            ReadOnly { pattern: "slam", why: "the map's structure, set at the start" },
            ReadOnly { pattern: "ekf.history_len", why: "a buffer allocated at the start" },
            ReadOnly { pattern: "ekf.measurements_len", why: "a buffer allocated at the start" },
        ]
    }
}

impl Validate for FilterConfig {
    fn validate(&self) -> Result<(), Invalid> {
        let within =
            |table: &str, e: Invalid| Invalid::new(format!("{table}.{}", e.key), e.message);
        self.ekf.validate().map_err(|e| within("ekf", e))?;
        self.slam.validate().map_err(|e| within("slam", e))
    }
}

impl Validate for SlamConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if !(1..=SlamConfig::MAX_LANDMARKS).contains(&self.max_landmarks) {
            return Err(Invalid::new(
                "max_landmarks",
                format!("must be 1..={}, got {}", SlamConfig::MAX_LANDMARKS, self.max_landmarks),
            ));
        }
        if self.confirm_after == 0 {
            return Err(Invalid::new("confirm_after", "must be at least 1 (a first sighting)"));
        }
        if !(self.size_m.is_finite() && self.size_m > 0.0) {
            return Err(Invalid::new(
                "size_m",
                format!("must be a positive number, got {}", self.size_m),
            ));
        }
        if !(self.lag_s.is_finite() && (0.0..=5.0).contains(&self.lag_s)) {
            return Err(Invalid::new(
                "lag_s",
                format!("must be 0..=5 seconds, got {}", self.lag_s),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_an_empty_table_is_the_default() {
        assert_eq!(EkfConfig::default().validate(), Ok(()));
        let parsed: EkfConfig = toml::from_str("").unwrap();
        assert_eq!(parsed, EkfConfig::default());
        let parsed: EkfConfig = toml::from_str("use_yaw = false\nforward_sigma_m = 0.1").unwrap();
        assert_eq!((parsed.gate(), parsed.forward_sigma_m), (EkfConfig::GATE_2DOF, 0.1));
        assert!(toml::from_str::<EkfConfig>("nope = 1").is_err());
        let bad = EkfConfig { gap_noise_scale: 0.5, ..EkfConfig::default() };
        assert_eq!(bad.validate().unwrap_err().key, "gap_noise_scale");
        let bad = EkfConfig { history_len: 2, ..EkfConfig::default() };
        assert_eq!(bad.validate().unwrap_err().key, "history_len");
        let bad = EkfConfig { turn_sigma_rad: f64::NAN, ..EkfConfig::default() };
        assert_eq!(bad.validate().unwrap_err().key, "turn_sigma_rad");
    }

    #[test]
    fn an_estimator_file_names_the_table_of_a_bad_number() {
        let parsed: FilterConfig = toml::from_str("").unwrap();
        assert_eq!(parsed, FilterConfig::default());
        assert_eq!(parsed.validate(), Ok(()));
        let parsed: FilterConfig = toml::from_str("[ekf]\nturn_sigma_rad = -1\n").unwrap();
        assert_eq!(parsed.validate().unwrap_err().key, "ekf.turn_sigma_rad");
        let parsed: FilterConfig = toml::from_str("[slam]\nmax_landmarks = 0\n").unwrap();
        assert_eq!(parsed.validate().unwrap_err().key, "slam.max_landmarks");
        let parsed: FilterConfig = toml::from_str("[slam]\nconfirm_after = 3\n").unwrap();
        assert_eq!((parsed.slam.confirm_after, parsed.ekf), (3, EkfConfig::default()));
        assert!(toml::from_str::<FilterConfig>("[ekff]\n").is_err());
        // The shipped file is the defaults, written out.
        let shipped: FilterConfig =
            toml::from_str(include_str!("../../../configs/estimator/default.toml")).unwrap();
        assert_eq!(shipped, FilterConfig::default());
    }

    #[test]
    fn a_detection_without_noise_gets_the_defaults() {
        let c = EkfConfig::default();
        let s = c.sigma(2.0, [0.0, 0.02, f64::NAN]);
        assert!((s[0] - 0.05).abs() < 1e-12);
        assert_eq!((s[1], s[2]), (0.02, c.yaw_sigma_rad));
    }
}
