//! One wheel's response to the MegaPi duty (seed eq. 1): the dead-zone and affine fits.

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
