//! Least-squares calibration fits, pure functions (no I/O):
//!
//! * [`fit_wheel`]: one wheel's response to the MegaPi duty, seed eq. (1)
//!   `omega = gain * duty` if `|duty| > dead_zone`, else 0, plus the affine alternative
//!   `omega = gain * (duty - sign(duty) * offset)` (zero inside `|duty| <= offset`).
//! * [`fit_geometry`]: the wheel radius r and `lx + ly` from measured wheel speeds and body
//!   motion, seed eq. (2).

use std::fmt;

use thiserror::Error;

use crate::calibration::WheelCalibration;

/// A wheel speed this small counts as "did not turn", rad/s. Measured zeros are exact zeros
/// (no revolutions counted); the margin only absorbs `-0.0` and float noise from conversions.
pub const STILL_OMEGA_RAD_S: f64 = 1e-9;

/// Fewest points a wheel fit accepts.
pub const MIN_WHEEL_POINTS: usize = 3;

/// Fewest points that must have turned the wheel (outside the dead zone) for a gain.
pub const MIN_TURNING_POINTS: usize = 2;

/// One measurement of one wheel: the duty it was driven at and how fast it turned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DutySample {
    /// MegaPi duty, -255..=255, in the wheel's own sign convention (positive = forward).
    pub duty: f64,
    /// Measured wheel speed, rad/s, positive = forward.
    pub omega_rad_s: f64,
}

/// Why one wheel's data could not be fitted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WheelFitError {
    #[error("{got} point(s); the fit needs at least {need}")]
    TooFewPoints { got: usize, need: usize },
    #[error("point {index}: {what} is not a finite number")]
    NotFinite { index: usize, what: &'static str },
    #[error(
        "the wheel never turned: every point is inside the dead zone (omega 0); measure larger duties"
    )]
    AllInDeadZone,
    #[error(
        "only {turning} point(s) turned the wheel; the fit needs at least {need} outside the dead zone"
    )]
    TooFewTurning { turning: usize, need: usize },
    #[error(
        "the fitted gain {gain_rad_s_per_duty} rad/s per duty is not positive: the wheel turns against \
         the duty (check the signs of duty and omega)"
    )]
    NonPositiveGain { gain_rad_s_per_duty: f64 },
}

/// Seed eq. (1) fitted to one wheel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadZoneFit {
    /// rad/s per duty unit.
    pub gain_rad_s_per_duty: f64,
    /// The fitted dead zone, duty: the midpoint of [`Self::dead_zone_bracket_duty`], or 0 when
    /// every nonzero duty measured turned the wheel (the data then shows no dead zone).
    pub dead_zone_duty: f64,
    /// What the data proves: the largest |duty| measured that stayed in the dead zone (0 when
    /// none) and the smallest that turned the wheel. Any dead zone in between fits equally well.
    pub dead_zone_bracket_duty: (f64, f64),
    /// Root-mean-square residual over all points, rad/s.
    pub rms_rad_s: f64,
    /// Coefficient of determination over all points; `None` when every omega is the same.
    pub r_squared: Option<f64>,
}

impl DeadZoneFit {
    /// The model's wheel speed at `duty`, rad/s.
    pub fn predict(&self, duty: f64) -> f64 {
        if duty.abs() > self.dead_zone_duty { self.gain_rad_s_per_duty * duty } else { 0.0 }
    }

    /// As `robot.toml` and the drive model use it.
    pub fn calibration(&self) -> WheelCalibration {
        WheelCalibration {
            gain_rad_s_per_duty: self.gain_rad_s_per_duty,
            dead_zone_duty: self.dead_zone_duty,
        }
    }
}

/// The affine alternative: `omega = gain * (duty - sign(duty) * offset)` when
/// `|duty| > offset`, else 0 (friction eats the first `offset` duty units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AffineFit {
    /// rad/s per duty unit above the offset.
    pub gain_rad_s_per_duty: f64,
    /// Duty, >= 0.
    pub offset_duty: f64,
    /// Root-mean-square residual over all points, rad/s.
    pub rms_rad_s: f64,
    /// Coefficient of determination over all points; `None` when every omega is the same.
    pub r_squared: Option<f64>,
}

impl AffineFit {
    /// The model's wheel speed at `duty`, rad/s.
    pub fn predict(&self, duty: f64) -> f64 {
        if duty.abs() > self.offset_duty {
            self.gain_rad_s_per_duty * (duty - duty.signum() * self.offset_duty)
        } else {
            0.0
        }
    }
}

/// Which of the two models explains a wheel's data better.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WheelModel {
    DeadZone,
    Affine,
}

/// Both models fitted to one wheel's points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelFit {
    /// Number of points fitted.
    pub points: usize,
    pub dead_zone: DeadZoneFit,
    /// `None` when the points turning the wheel sit at a single |duty| (a line needs two).
    pub affine: Option<AffineFit>,
}

impl WheelFit {
    /// The model with the smaller RMS residual (the seed's model on a tie).
    pub fn better(&self) -> WheelModel {
        match self.affine {
            Some(a) if a.rms_rad_s < self.dead_zone.rms_rad_s => WheelModel::Affine,
            _ => WheelModel::DeadZone,
        }
    }
}

/// Fits both models to one wheel's points.
///
/// The dead-zone threshold is searched over the data's |duty| levels (every split of the levels
/// into "inside" and "turning"); for each split the gain has a closed form
/// (`sum(duty * omega) / sum(duty^2)` over the turning points) and the split with the smallest
/// sum of squared residuals wins.
pub fn fit_wheel(samples: &[DutySample]) -> Result<WheelFit, WheelFitError> {
    check_wheel_samples(samples)?;
    let dead_zone = fit_dead_zone_checked(samples)?;
    Ok(WheelFit { points: samples.len(), dead_zone, affine: fit_affine_checked(samples) })
}

/// Seed eq. (1) alone; see [`fit_wheel`].
pub fn fit_dead_zone(samples: &[DutySample]) -> Result<DeadZoneFit, WheelFitError> {
    check_wheel_samples(samples)?;
    fit_dead_zone_checked(samples)
}

/// The affine alternative alone; `Ok(None)` when the turning points sit at one |duty| level.
pub fn fit_affine(samples: &[DutySample]) -> Result<Option<AffineFit>, WheelFitError> {
    check_wheel_samples(samples)?;
    Ok(fit_affine_checked(samples))
}

fn check_wheel_samples(samples: &[DutySample]) -> Result<(), WheelFitError> {
    for (index, s) in samples.iter().enumerate() {
        if !s.duty.is_finite() {
            return Err(WheelFitError::NotFinite { index, what: "duty" });
        }
        if !s.omega_rad_s.is_finite() {
            return Err(WheelFitError::NotFinite { index, what: "omega" });
        }
    }
    if samples.len() < MIN_WHEEL_POINTS {
        return Err(WheelFitError::TooFewPoints { got: samples.len(), need: MIN_WHEEL_POINTS });
    }
    let turning =
        samples.iter().filter(|s| s.duty != 0.0 && s.omega_rad_s.abs() > STILL_OMEGA_RAD_S).count();
    match turning {
        0 => Err(WheelFitError::AllInDeadZone),
        t if t < MIN_TURNING_POINTS => {
            Err(WheelFitError::TooFewTurning { turning: t, need: MIN_TURNING_POINTS })
        }
        _ => Ok(()),
    }
}

/// Candidate thresholds: 0 and every distinct |duty| level, ascending. A threshold `t` puts
/// every point with |duty| <= t inside the dead zone.
fn levels(samples: &[DutySample]) -> Vec<f64> {
    let mut levels: Vec<f64> = samples.iter().map(|s| s.duty.abs()).collect();
    levels.push(0.0);
    levels.sort_by(f64::total_cmp);
    levels.dedup();
    levels
}

fn r_squared(samples: &[DutySample], sse: f64) -> Option<f64> {
    let n = samples.len() as f64;
    let mean = samples.iter().map(|s| s.omega_rad_s).sum::<f64>() / n;
    let sst: f64 = samples.iter().map(|s| (s.omega_rad_s - mean).powi(2)).sum();
    (sst > 0.0).then(|| 1.0 - sse / sst)
}

fn sse_of(samples: &[DutySample], predict: impl Fn(f64) -> f64) -> f64 {
    samples.iter().map(|s| (s.omega_rad_s - predict(s.duty)).powi(2)).sum()
}

fn fit_dead_zone_checked(samples: &[DutySample]) -> Result<DeadZoneFit, WheelFitError> {
    let levels = levels(samples);
    // (sse, index of threshold level, gain)
    let mut best: Option<(f64, usize, f64)> = None;
    for (k, &threshold) in levels.iter().enumerate() {
        let active = samples.iter().filter(|s| s.duty.abs() > threshold);
        let (sdo, sdd, count) = active.fold((0.0, 0.0, 0usize), |(a, b, n), s| {
            (a + s.duty * s.omega_rad_s, b + s.duty * s.duty, n + 1)
        });
        if count < MIN_TURNING_POINTS || sdd <= 0.0 {
            continue;
        }
        let gain = sdo / sdd;
        let sse = sse_of(samples, |d| if d.abs() > threshold { gain * d } else { 0.0 });
        // Strict: on a tie the smaller dead zone wins (fewer assumptions).
        if best.is_none_or(|(b, _, _)| sse < b) {
            best = Some((sse, k, gain));
        }
    }
    // check_wheel_samples guarantees two nonzero duties, so threshold 0 is always a candidate.
    let Some((sse, k, gain)) = best else {
        return Err(WheelFitError::TooFewTurning { turning: 0, need: MIN_TURNING_POINTS });
    };
    if gain <= 0.0 {
        return Err(WheelFitError::NonPositiveGain { gain_rad_s_per_duty: gain });
    }
    let still = levels[k];
    let turning = levels.get(k + 1).copied().unwrap_or(still);
    let dead_zone_duty = if still == 0.0 { 0.0 } else { 0.5 * (still + turning) };
    Ok(DeadZoneFit {
        gain_rad_s_per_duty: gain,
        dead_zone_duty,
        dead_zone_bracket_duty: (still, turning),
        rms_rad_s: (sse / samples.len() as f64).sqrt(),
        r_squared: r_squared(samples, sse),
    })
}

/// Least squares for the clamped affine model. For a fixed offset the gain has a closed form,
/// so the residual is a function of the offset alone: it is scanned over every offset that
/// leaves two turning points and the best one refined by golden-section search. Each split of
/// the duty levels also proposes the straight line through its turning points (exact for
/// noise-free data, where the scan is only close). Every candidate is scored by the model's
/// true residual over all points.
fn fit_affine_checked(samples: &[DutySample]) -> Option<AffineFit> {
    let mut candidates = Vec::new();
    for threshold in levels(samples) {
        if let Some(line) = line_through_turning(samples, threshold) {
            candidates.push(line);
        }
    }
    candidates.extend(scan_offsets(samples));

    let mut best: Option<(f64, AffineFit)> = None;
    for (gain, offset) in candidates {
        if gain.is_nan() || gain <= 0.0 {
            continue;
        }
        let fit = AffineFit {
            gain_rad_s_per_duty: gain,
            offset_duty: offset,
            rms_rad_s: 0.0,
            r_squared: None,
        };
        let sse = sse_of(samples, |d| fit.predict(d));
        if best.as_ref().is_none_or(|(b, _)| sse < *b) {
            best = Some((sse, fit));
        }
    }
    best.map(|(sse, fit)| AffineFit {
        rms_rad_s: (sse / samples.len() as f64).sqrt(),
        r_squared: r_squared(samples, sse),
        ..fit
    })
}

/// The regression line through the points with |duty| > `threshold`, in
/// (|duty|, omega * sign(duty)): (gain, offset).
fn line_through_turning(samples: &[DutySample], threshold: f64) -> Option<(f64, f64)> {
    let active: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.duty.abs() > threshold)
        .map(|s| (s.duty.abs(), s.omega_rad_s * s.duty.signum()))
        .collect();
    if active.len() < MIN_TURNING_POINTS {
        return None;
    }
    let n = active.len() as f64;
    let mx = active.iter().map(|p| p.0).sum::<f64>() / n;
    let my = active.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = active.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = active.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    match (slope > 0.0).then(|| mx - my / slope) {
        Some(offset) if offset >= 0.0 => Some((slope, offset)),
        // A negative offset would make the wheel jump at duty 0 (and a falling line is no
        // motor): a line through the origin instead.
        _ => {
            let sxy0: f64 = active.iter().map(|p| p.0 * p.1).sum();
            let sxx0: f64 = active.iter().map(|p| p.0 * p.0).sum();
            Some((sxy0 / sxx0, 0.0))
        }
    }
}

/// Offsets scanned before refining: fine enough that the refinement starts in the right dip.
const OFFSET_SCAN_STEPS: usize = 1000;

/// The best offset by scan and golden-section refinement: (gain, offset).
fn scan_offsets(samples: &[DutySample]) -> Option<(f64, f64)> {
    let points: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.duty != 0.0)
        .map(|s| (s.duty.abs(), s.omega_rad_s * s.duty.signum()))
        .collect();
    // Duty-0 points add the same residual whatever the offset.
    let mut by_duty: Vec<f64> = points.iter().map(|p| p.0).collect();
    by_duty.sort_by(|a, b| b.total_cmp(a));
    // Offsets below this leave at least two points turning.
    let max_offset = *by_duty.get(MIN_TURNING_POINTS - 1)?;
    let fit_at = |c: f64| -> Option<(f64, f64)> {
        let (sxy, sxx, syy) = points.iter().fold((0.0, 0.0, 0.0), |(a, b, e), &(d, y)| {
            let x = (d - c).max(0.0);
            (a + x * y, b + x * x, e + y * y)
        });
        (sxx > 0.0).then(|| (syy - sxy * sxy / sxx, sxy / sxx))
    };
    let step = max_offset / OFFSET_SCAN_STEPS as f64;
    let mut best: Option<(f64, f64)> = None; // (sse, offset)
    for k in 0..OFFSET_SCAN_STEPS {
        let c = step * k as f64;
        if let Some((sse, _)) = fit_at(c)
            && best.is_none_or(|(b, _)| sse < b)
        {
            best = Some((sse, c));
        }
    }
    let (_, c0) = best?;
    let sse = |c: f64| fit_at(c).map_or(f64::INFINITY, |f| f.0);
    let (mut lo, mut hi) = ((c0 - step).max(0.0), (c0 + step).min(max_offset));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..60 {
        let (a, b) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
        if sse(a) < sse(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    let c = 0.5 * (lo + hi);
    let c = if sse(c) <= sse(c0) { c } else { c0 };
    fit_at(c).map(|(_, gain)| (gain, c))
}

// ---------------------------------------------------------------------------------------------
// Geometry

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

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(gain: f64, dead_zone: f64, duties: &[f64]) -> Vec<DutySample> {
        duties
            .iter()
            .map(|&duty| DutySample {
                duty,
                omega_rad_s: if duty.abs() > dead_zone { gain * duty } else { 0.0 },
            })
            .collect()
    }

    #[test]
    fn exact_data_is_recovered_exactly() {
        let duties: Vec<f64> = (1..=10).map(|k| f64::from(k) * 20.0).collect();
        let fit = fit_wheel(&samples(0.14, 50.0, &duties)).unwrap();
        assert!((fit.dead_zone.gain_rad_s_per_duty - 0.14).abs() < 1e-12);
        assert_eq!(fit.dead_zone.dead_zone_bracket_duty, (40.0, 60.0));
        assert_eq!(fit.dead_zone.dead_zone_duty, 50.0);
        assert!(fit.dead_zone.rms_rad_s < 1e-12);
        assert!((fit.dead_zone.r_squared.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(fit.better(), WheelModel::DeadZone);
    }

    #[test]
    fn no_dead_zone_in_the_data_means_zero() {
        let fit = fit_dead_zone(&samples(0.1, 0.0, &[-100.0, 50.0, 100.0, 150.0])).unwrap();
        assert_eq!(fit.dead_zone_duty, 0.0);
        assert_eq!(fit.dead_zone_bracket_duty, (0.0, 50.0));
    }

    #[test]
    fn affine_data_prefers_the_affine_model() {
        let data: Vec<DutySample> = [20.0, 40.0, 60.0, 80.0, 100.0, -60.0, -100.0]
            .iter()
            .map(|&d: &f64| DutySample {
                duty: d,
                omega_rad_s: if d.abs() > 30.0 { 0.2 * (d - d.signum() * 30.0) } else { 0.0 },
            })
            .collect();
        let fit = fit_wheel(&data).unwrap();
        let affine = fit.affine.unwrap();
        assert!((affine.gain_rad_s_per_duty - 0.2).abs() < 1e-9, "{affine:?}");
        assert!((affine.offset_duty - 30.0).abs() < 1e-9);
        assert!(affine.rms_rad_s < 1e-9);
        assert_eq!(fit.better(), WheelModel::Affine);
    }

    #[test]
    fn bad_wheel_data_is_refused() {
        assert_eq!(
            fit_wheel(&samples(0.1, 0.0, &[10.0, 20.0])),
            Err(WheelFitError::TooFewPoints { got: 2, need: 3 })
        );
        assert_eq!(
            fit_wheel(&samples(0.1, 100.0, &[10.0, 20.0, 30.0])),
            Err(WheelFitError::AllInDeadZone)
        );
        assert_eq!(
            fit_wheel(&samples(0.1, 25.0, &[10.0, 20.0, 30.0])),
            Err(WheelFitError::TooFewTurning { turning: 1, need: 2 })
        );
        assert!(matches!(
            fit_wheel(&samples(-0.1, 0.0, &[10.0, 20.0, 30.0])),
            Err(WheelFitError::NonPositiveGain { .. })
        ));
        let mut nan = samples(0.1, 0.0, &[10.0, 20.0, 30.0]);
        nan[1].omega_rad_s = f64::NAN;
        assert_eq!(fit_wheel(&nan), Err(WheelFitError::NotFinite { index: 1, what: "omega" }));
    }

    fn run(omega: [f64; 4], vx: Option<f64>, vy: Option<f64>, wz: Option<f64>) -> MotionSample {
        MotionSample { omega_rad_s: omega, vx_m_s: vx, vy_m_s: vy, wz_rad_s: wz }
    }

    #[test]
    fn exact_runs_give_the_seed_geometry() {
        let g = crate::Geometry::SEED;
        let mut runs = Vec::new();
        for (vx, vy, wz) in [(0.3, 0.0, 0.0), (0.0, -0.2, 0.0), (0.0, 0.0, 1.0), (0.1, 0.1, 0.5)] {
            let w = g.inverse(omni_protocol::Twist2::new(vx, vy, wz));
            runs.push(run(w, Some(vx), Some(vy), Some(wz)));
        }
        let fit = fit_geometry(&runs, None).unwrap();
        assert!((fit.wheel_radius_m.unwrap().value - 0.0305).abs() < 1e-12);
        assert!((fit.lx_plus_ly_m.unwrap().value - 0.1354).abs() < 1e-12);
        assert!(fit.warnings.is_empty(), "{:?}", fit.warnings);
        assert!(fit.translation_rms_m_s.unwrap() < 1e-12);
    }

    #[test]
    fn missing_kinds_of_run_leave_a_quantity_undetermined() {
        let g = crate::Geometry::SEED;
        let straight =
            |v: f64| run(g.inverse(omni_protocol::Twist2::new(v, 0.0, 0.0)), Some(v), None, None);
        let spin = |w: f64| {
            let mut omega = g.inverse(omni_protocol::Twist2::new(0.0, 0.0, w));
            omega[0] += 0.01; // noise: a little translation
            run(omega, Some(0.0), Some(0.0), Some(w))
        };
        let fit = fit_geometry(&[straight(0.2), straight(0.3)], None).unwrap();
        assert!(fit.lx_plus_ly_m.is_none());
        assert_eq!(fit.warnings, vec![GeometryWarning::LengthUndetermined]);

        let spins = [spin(1.0), spin(-0.5)];
        let fit = fit_geometry(&spins, None).unwrap();
        assert!(fit.wheel_radius_m.is_none() && fit.lx_plus_ly_m.is_none());
        assert!((fit.radius_over_length.unwrap().value - 0.0305 / 0.1354).abs() < 1e-3);
        assert_eq!(fit.warnings, vec![GeometryWarning::RadiusUndetermined]);
        let fit = fit_geometry(&spins, Some(0.0305)).unwrap();
        assert!((fit.lx_plus_ly_m.unwrap().value - 0.1354).abs() < 1e-3);
        assert!(fit.warnings.is_empty());

        let still = [run([0.0; 4], Some(0.0), None, Some(0.0))];
        assert_eq!(fit_geometry(&still, None), Err(GeometryFitError::NothingDetermined));
        assert_eq!(fit_geometry(&[], None), Err(GeometryFitError::NoSamples));
        let backwards = [run([1.0; 4], Some(-0.03), None, None)];
        assert!(matches!(
            fit_geometry(&backwards, None),
            Err(GeometryFitError::NotPositive { quantity: "r", .. })
        ));
    }
}
