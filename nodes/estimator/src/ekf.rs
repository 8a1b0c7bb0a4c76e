//! The EKF's two laws on plain numbers: predict (the wheels' exact SE(2) motion, process noise
//! proportional to what was travelled) and update (one detection of a known landmark through
//! the measurement model of `omni-landmarks`, gated, Joseph form). No history, no time: the
//! re-propagation of late detections ([`crate::fusion`]) calls these.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use omni_landmarks::{CameraMount, Landmark, Observation, observe, observe_jacobians};
use omni_mecanum::{integrate_body_twist, wrap_angle};
use omni_protocol::{Pose2, Twist2};

use crate::config::EkfConfig;

/// The state (x, y, theta) and its covariance (m^2, m*rad, rad^2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Belief {
    pub mean: Pose2,
    pub cov: Matrix3<f64>,
}

impl Belief {
    /// At `mean` with independent errors of these standard deviations.
    pub fn new(mean: Pose2, sigma_xy_m: f64, sigma_theta_rad: f64) -> Self {
        let (v, w) = (sigma_xy_m * sigma_xy_m, sigma_theta_rad * sigma_theta_rad);
        Self { mean, cov: Matrix3::from_diagonal(&Vector3::new(v, v, w)) }
    }

    /// The covariance's upper triangle: xx, xy, xtheta, yy, ytheta, thetatheta
    /// (`PoseEstimate.covariance`).
    pub fn upper(&self) -> [f64; 6] {
        let p = &self.cov;
        [p[(0, 0)], p[(0, 1)], p[(0, 2)], p[(1, 1)], p[(1, 2)], p[(2, 2)]]
    }

    /// The covariance from an upper triangle (see [`Belief::upper`]); `None` unless finite with
    /// a positive diagonal (all zeros: a pose that carries none).
    pub fn cov_from_upper(u: [f64; 6]) -> Option<Matrix3<f64>> {
        let ok = u.iter().all(|v| v.is_finite()) && u[0] > 0.0 && u[3] > 0.0 && u[5] > 0.0;
        ok.then(|| Matrix3::new(u[0], u[1], u[2], u[1], u[3], u[4], u[2], u[4], u[5]))
    }
}

/// One detection of a landmark: what the camera measured and its standard deviations (range
/// m, bearing rad, yaw rad; 0 = not given, the configured default is used).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub id: u32,
    pub obs: Observation,
    pub sigma: [f64; 3],
}

impl From<&omni_protocol::Detection> for Measurement {
    /// A detection off `sense/landmarks` (WIRE.md: the same quantities, the same frames).
    fn from(d: &omni_protocol::Detection) -> Self {
        Measurement {
            id: d.id,
            obs: Observation { range_m: d.range_m, bearing_rad: d.bearing_rad, yaw_rad: d.yaw_rad },
            sigma: [d.sigma_range_m, d.sigma_bearing_rad, d.sigma_yaw_rad],
        }
    }
}

/// What became of a detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Fused.
    Used,
    /// Outside the Mahalanobis gate (or not usable: at the landmark, a singular innovation).
    Rejected,
}

/// A piece of wheel motion: the constant body twist `body` held for `twist_s` (the SE(2)
/// exponential of `body * twist_s`), its process noise's standard deviations scaled by
/// `noise_scale` (1, or [`EkfConfig::gap_noise_scale`] for a gap).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub body: Twist2,
    pub twist_s: f64,
    pub noise_scale: f64,
}

impl Motion {
    /// Moves nothing (a parked robot's interval).
    pub fn is_still(&self) -> bool {
        self.twist_s == 0.0 || (self.body.vx == 0.0 && self.body.vy == 0.0 && self.body.wz == 0.0)
    }
}

fn symmetric(p: Matrix3<f64>) -> Matrix3<f64> {
    (p + p.transpose()) * 0.5
}

/// The belief after `motion` held for `twist_s` (all of it: `motion.twist_s`; part of it when
/// a detection splits the interval). The mean is [`integrate_body_twist`] of the mean, the same
/// call dead reckoning makes, so without detections the EKF is dead reckoning to the bit.
pub fn predict(b: &Belief, motion: &Motion, twist_s: f64, cfg: &EkfConfig) -> Belief {
    let mean = integrate_body_twist(b.mean, motion.body, twist_s);
    let (dx, dy) = (mean.x - b.mean.x, mean.y - b.mean.y);
    // d(end)/d(start): the displacement swings with the start heading.
    let f = Matrix3::new(1.0, 0.0, -dy, 0.0, 1.0, dx, 0.0, 0.0, 1.0);
    let t = twist_s.abs();
    let (fwd, side, turn) =
        (motion.body.vx.abs() * t, motion.body.vy.abs() * t, motion.body.wz.abs() * t);
    let k2 = motion.noise_scale * motion.noise_scale;
    // Independent increments in the start's body frame: variance per unit travelled.
    let q_body = Vector3::new(
        cfg.forward_sigma_m.powi(2) * fwd,
        cfg.sideways_sigma_m.powi(2) * side,
        cfg.turn_sigma_rad.powi(2) * turn + cfg.drift_sigma_rad.powi(2) * fwd.hypot(side),
    ) * k2;
    let (s, c) = b.mean.theta.sin_cos();
    let g = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    let cov = f * b.cov * f.transpose() + g * Matrix3::from_diagonal(&q_body) * g.transpose();
    Belief { mean, cov: symmetric(cov) }
}

/// The belief with `var` (x and y each, m^2; theta, rad^2) added: motion that was lost.
pub fn inflate(b: &Belief, var: [f64; 3]) -> Belief {
    let cov = b.cov + Matrix3::from_diagonal(&Vector3::from(var));
    Belief { mean: b.mean, cov }
}

/// Fuses one detection `m` of `landmark`, seen from the camera on `mount`: the innovation
/// (bearing and yaw wrapped), the Mahalanobis gate of [`EkfConfig::gate`], the Joseph-form
/// covariance (symmetric and positive semi-definite whatever the gain's rounding).
pub fn update(
    b: &Belief,
    cfg: &EkfConfig,
    mount: CameraMount,
    landmark: &Landmark,
    m: &Measurement,
) -> (Belief, Verdict) {
    let predicted = observe(b.mean, mount, landmark);
    let usable = predicted.range_m > 1e-6 && m.obs.as_array().iter().all(|v| v.is_finite());
    if !usable {
        return (*b, Verdict::Rejected);
    }
    let (h, _) = observe_jacobians(b.mean, mount, landmark);
    let sigma = cfg.sigma(m.obs.range_m, m.sigma);
    let nu = Vector3::new(
        m.obs.range_m - predicted.range_m,
        wrap_angle(m.obs.bearing_rad - predicted.bearing_rad),
        wrap_angle(m.obs.yaw_rad - predicted.yaw_rad),
    );
    let r = Vector3::from(sigma.map(|s| s * s));
    let corrected = if cfg.use_yaw {
        correct::<3>(b, nu, h, Matrix3::from_diagonal(&r), cfg.gate())
    } else {
        let h2 = h.fixed_rows::<2>(0).into_owned();
        let r2 = SMatrix::<f64, 2, 2>::from_diagonal(&r.fixed_rows::<2>(0).into_owned());
        correct::<2>(b, nu.fixed_rows::<2>(0).into_owned(), h2, r2, cfg.gate())
    };
    match corrected {
        Some(next) => (next, Verdict::Used),
        None => (*b, Verdict::Rejected),
    }
}

/// The Kalman correction for an innovation `nu` of `D` components with Jacobian `h` and noise
/// `r`; `None` when the squared Mahalanobis distance exceeds `gate` (or `S` is singular).
fn correct<const D: usize>(
    b: &Belief,
    nu: SVector<f64, D>,
    h: SMatrix<f64, D, 3>,
    r: SMatrix<f64, D, D>,
    gate: f64,
) -> Option<Belief> {
    let ht = h.transpose();
    let s = h * b.cov * ht + r;
    let s_inv = s.cholesky()?.inverse();
    let d2 = (nu.transpose() * s_inv * nu)[(0, 0)];
    // (A NaN distance is outside too.)
    if d2.is_nan() || d2 > gate {
        return None;
    }
    let k = b.cov * ht * s_inv;
    let dx = k * nu;
    let i_kh = Matrix3::identity() - k * h;
    let cov = i_kh * b.cov * i_kh.transpose() + k * r * k.transpose();
    let mean = Pose2::new(b.mean.x + dx[0], b.mean.y + dx[1], wrap_angle(b.mean.theta + dx[2]));
    Some(Belief { mean, cov: symmetric(cov) })
}
