//! The wheel radius and `lx + ly` from measured wheel speeds and body motion (seed eq. 2).

use std::fmt;

use thiserror::Error;

/// A wheel-energy fraction below this means the data has (next to) no motion of that kind: a
/// run meant to turn in place still shows a little translation from measurement noise, and an
/// estimate from that noise would be meaningless.
pub const MIN_EXCITATION_FRACTION: f64 = 0.01;

/// A relative standard error above this draws a "poorly determined" warning.
pub const MAX_RELATIVE_STD_ERROR: f64 = 0.05;

/// One run: the four wheel speeds and whichever body velocities were measured for them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotionSample {
    /// Wheel speeds, rad/s, order fl, fr, rl, rr, positive = forward.
    pub omega_rad_s: [f64; 4],
    /// Measured forward velocity, body frame, m/s.
    pub vx_m_s: Option<f64>,
    /// Measured leftward velocity, body frame, m/s.
    pub vy_m_s: Option<f64>,
    /// Measured counter-clockwise turn rate, rad/s.
    pub wz_rad_s: Option<f64>,
}

impl MotionSample {
    /// The wheel speeds projected on eq. (2)'s rows without the constants:
    /// (forward, leftward, turning), each the mean of four signed wheel speeds, rad/s.
    pub fn wheel_modes(&self) -> (f64, f64, f64) {
        let [fl, fr, rl, rr] = self.omega_rad_s;
        ((fl + fr + rl + rr) / 4.0, (-fl + fr + rl - rr) / 4.0, (-fl + fr - rl + rr) / 4.0)
    }
}

/// Why the geometry could not be fitted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeometryFitError {
    #[error("no runs to fit")]
    NoSamples,
    #[error("run {index}: {what} is not a finite number")]
    NotFinite { index: usize, what: &'static str },
    #[error(
        "the data determines neither r nor lx + ly: it needs straight or sideways runs (for r) \
         and rotation runs (for lx + ly) with the wheels turning"
    )]
    NothingDetermined,
    #[error(
        "{quantity} came out {value}, not positive: check the signs (forward: all four omegas \
         positive; counter-clockwise: fr and rr positive, fl and rl negative)"
    )]
    NotPositive { quantity: &'static str, value: f64 },
    #[error("the given wheel radius {0} m is not a positive number")]
    BadFixedRadius(f64),
}

/// A fitted quantity with its standard error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub value: f64,
    /// One-sigma standard error from the residuals; `None` with a single equation.
    pub std_error: Option<f64>,
    /// Number of measured velocities that went into it.
    pub equations: usize,
}

impl Estimate {
    pub fn relative_std_error(&self) -> Option<f64> {
        self.std_error.map(|s| s / self.value.abs())
    }
}

/// Something the user should know about a geometry fit.
#[derive(Debug, Clone, PartialEq)]
pub enum GeometryWarning {
    /// No (or next to no) translation: r is undetermined.
    RadiusUndetermined,
    /// No (or next to no) rotation: lx + ly is undetermined.
    LengthUndetermined,
    /// Determined, but loosely.
    PoorlyDetermined { quantity: &'static str, relative_std_error: f64 },
}

impl fmt::Display for GeometryWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GeometryWarning::RadiusUndetermined => f.write_str(
                "no straight or sideways motion in the data: r is undetermined \
                 (add translation runs, or give the radius)",
            ),
            GeometryWarning::LengthUndetermined => {
                f.write_str("no rotation in the data: lx + ly is undetermined (add rotation runs)")
            }
            GeometryWarning::PoorlyDetermined { quantity, relative_std_error } => write!(
                f,
                "{quantity} is poorly determined: standard error {:.1} % (add runs or measure \
                 longer distances)",
                relative_std_error * 100.0
            ),
        }
    }
}

/// Measured minus predicted, per measured velocity of one run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotionResidual {
    pub vx_m_s: Option<f64>,
    pub vy_m_s: Option<f64>,
    pub wz_rad_s: Option<f64>,
}

/// Seed eq. (2) fitted to measured runs.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometryFit {
    /// r, metres: fitted, or the given radius (then `std_error` is `None`, `equations` 0).
    pub wheel_radius_m: Option<Estimate>,
    /// True when r was given rather than fitted.
    pub radius_given: bool,
    /// r / (lx + ly), what rotation runs measure directly (dimensionless).
    pub radius_over_length: Option<Estimate>,
    /// lx + ly, metres.
    pub lx_plus_ly_m: Option<Estimate>,
    /// RMS of the vx and vy residuals, m/s.
    pub translation_rms_m_s: Option<f64>,
    /// RMS of the wz residuals, rad/s.
    pub rotation_rms_rad_s: Option<f64>,
    /// Per run, in input order.
    pub residuals: Vec<MotionResidual>,
    pub warnings: Vec<GeometryWarning>,
}

/// One-parameter least squares `y = k x`: (k, standard error, equations).
fn through_origin(pairs: &[(f64, f64)]) -> (f64, Option<f64>, usize) {
    let sxx: f64 = pairs.iter().map(|(x, _)| x * x).sum();
    let sxy: f64 = pairs.iter().map(|(x, y)| x * y).sum();
    let k = sxy / sxx;
    let m = pairs.len();
    let se = (m > 1).then(|| {
        let sse: f64 = pairs.iter().map(|(x, y)| (y - k * x).powi(2)).sum();
        (sse / (m - 1) as f64 / sxx).sqrt()
    });
    (k, se, m)
}

/// Fits r and lx + ly by least squares on seed eq. (2).
///
/// `vx = r * mean(fl, fr, rl, rr)` and `vy = r * mean(-fl, fr, rl, -rr)` are linear in r, so r
/// comes from every measured vx and vy in closed form; `wz = (r / L) * mean(-fl, fr, -rl, rr)`
/// is linear in `r / L`, so rotation runs give that ratio and `L = r / (r / L)`. Fitting them
/// separately keeps metres per second and radians per second from being weighed against each
/// other. `given_radius_m` replaces the fitted r (e.g. measured with calipers) so rotation runs
/// alone give lx + ly.
pub fn fit_geometry(
    samples: &[MotionSample],
    given_radius_m: Option<f64>,
) -> Result<GeometryFit, GeometryFitError> {
    if samples.is_empty() {
        return Err(GeometryFitError::NoSamples);
    }
    if let Some(r) = given_radius_m
        && !(r.is_finite() && r > 0.0)
    {
        return Err(GeometryFitError::BadFixedRadius(r));
    }
    for (index, s) in samples.iter().enumerate() {
        let fields = [
            ("omega_fl", Some(s.omega_rad_s[0])),
            ("omega_fr", Some(s.omega_rad_s[1])),
            ("omega_rl", Some(s.omega_rad_s[2])),
            ("omega_rr", Some(s.omega_rad_s[3])),
            ("vx", s.vx_m_s),
            ("vy", s.vy_m_s),
            ("wz", s.wz_rad_s),
        ];
        if let Some((what, _)) = fields.iter().find(|(_, v)| v.is_some_and(|v| !v.is_finite())) {
            return Err(GeometryFitError::NotFinite { index, what });
        }
    }

    // (wheel mode, measured velocity) pairs, and the wheel energy of the runs behind them.
    let mut translation = Vec::new();
    let mut rotation = Vec::new();
    let (mut translation_energy, mut rotation_energy) = (0.0, 0.0);
    for s in samples {
        let (forward, left, turn) = s.wheel_modes();
        // The four modes (with the wheels-fighting one) are orthogonal: their squares sum to
        // this, so each mode's share of it says how much of the wheels' motion it explains.
        let energy: f64 = s.omega_rad_s.iter().map(|w| w * w).sum::<f64>() / 4.0;
        if let Some(vx) = s.vx_m_s {
            translation.push((forward, vx));
            translation_energy += energy;
        }
        if let Some(vy) = s.vy_m_s {
            translation.push((left, vy));
            translation_energy += energy;
        }
        if let Some(wz) = s.wz_rad_s {
            rotation.push((turn, wz));
            rotation_energy += energy;
        }
    }
    let excited = |pairs: &[(f64, f64)], energy: f64| {
        let sxx: f64 = pairs.iter().map(|(x, _)| x * x).sum();
        sxx > 0.0 && sxx >= MIN_EXCITATION_FRACTION * energy
    };

    let mut warnings = Vec::new();
    let poorly = |quantity: &'static str, e: &Estimate, warnings: &mut Vec<GeometryWarning>| {
        if let Some(rel) = e.relative_std_error()
            && rel > MAX_RELATIVE_STD_ERROR
        {
            warnings.push(GeometryWarning::PoorlyDetermined { quantity, relative_std_error: rel });
        }
    };

    let fitted_radius = if excited(&translation, translation_energy) {
        let (value, std_error, equations) = through_origin(&translation);
        if value <= 0.0 {
            return Err(GeometryFitError::NotPositive { quantity: "r", value });
        }
        Some(Estimate { value, std_error, equations })
    } else {
        None
    };
    let wheel_radius_m = match given_radius_m {
        Some(value) => Some(Estimate { value, std_error: None, equations: 0 }),
        None => fitted_radius,
    };
    match (&wheel_radius_m, given_radius_m) {
        (None, _) => warnings.push(GeometryWarning::RadiusUndetermined),
        (Some(e), None) => poorly("r", e, &mut warnings),
        (Some(_), Some(_)) => {}
    }

    let radius_over_length = if excited(&rotation, rotation_energy) {
        let (value, std_error, equations) = through_origin(&rotation);
        if value <= 0.0 {
            return Err(GeometryFitError::NotPositive { quantity: "r / (lx + ly)", value });
        }
        Some(Estimate { value, std_error, equations })
    } else {
        warnings.push(GeometryWarning::LengthUndetermined);
        None
    };

    if wheel_radius_m.is_none() && radius_over_length.is_none() {
        return Err(GeometryFitError::NothingDetermined);
    }

    let lx_plus_ly_m = match (wheel_radius_m, radius_over_length) {
        (Some(r), Some(k)) => {
            let rel = |e: &Estimate| e.relative_std_error().unwrap_or(0.0);
            let std_error = (r.std_error.is_some() || k.std_error.is_some())
                .then(|| (r.value / k.value) * rel(&r).hypot(rel(&k)));
            let e = Estimate { value: r.value / k.value, std_error, equations: k.equations };
            poorly("lx + ly", &e, &mut warnings);
            Some(e)
        }
        _ => None,
    };

    let r = wheel_radius_m.map(|e| e.value);
    let k = radius_over_length.map(|e| e.value);
    let residuals: Vec<MotionResidual> = samples
        .iter()
        .map(|s| {
            let (forward, left, turn) = s.wheel_modes();
            MotionResidual {
                vx_m_s: s.vx_m_s.zip(r).map(|(v, r)| v - r * forward),
                vy_m_s: s.vy_m_s.zip(r).map(|(v, r)| v - r * left),
                wz_rad_s: s.wz_rad_s.zip(k).map(|(w, k)| w - k * turn),
            }
        })
        .collect();
    let rms = |values: Vec<f64>| {
        (!values.is_empty())
            .then(|| (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt())
    };
    let translation_rms_m_s =
        rms(residuals.iter().flat_map(|e| [e.vx_m_s, e.vy_m_s]).flatten().collect());
    let rotation_rms_rad_s = rms(residuals.iter().filter_map(|e| e.wz_rad_s).collect());

    Ok(GeometryFit {
        wheel_radius_m,
        radius_given: given_radius_m.is_some(),
        radius_over_length,
        lx_plus_ly_m,
        translation_rms_m_s,
        rotation_rms_rad_s,
        residuals,
        warnings,
    })
}
