//! `omni-estimator`: an EKF that fuses dead reckoning from the wheels with detections of
//! landmarks of known pose.
//!
//! The core is [`Estimator`]: a pure struct (no I/O, no clock). Each `state/wheels` sample carries
//! each wheel's cumulative angle (the integral of every duty the bridge wrote, however many came
//! between two samples) and what the wheels are commanded from its stamp on. So on each new
//! sample the estimator takes what each wheel turned since the previous one, maps it through the
//! forward kinematics to a body displacement, and moves the pose by the exact SE(2) motion of
//! that displacement spread evenly over the interval ([`omni_mecanum::integrate_body_twist`]),
//! no Euler sub-steps. The published pose is the pose at the new sample's stamp; its twist is
//! the new sample's omegas, in the world frame. With the wheels' lag
//! ([`Estimator::with_motor_lag`], `robot.toml` `[drive] motor_lag_s`) each commanded piece moves
//! the pose by the lagged wheels' exact mean speed over it instead, and a robot commanded to stand
//! still runs down ([`omni_mecanum::lag`]: the plant's law).
//!
//! Intervals that make no sense are not integrated: the estimator re-baselines (takes the new
//! stamp as the start of the next interval, keeps the pose) and counts it. That covers a stamp
//! that goes backwards or is not finite (a restarted or jumping sender clock), a sequence
//! number that does not grow (the publisher restarted, its angles from zero) and angles that
//! moved faster than any wheel turns (a restart the sequence numbers missed): a restarted sender
//! never integrates a jump.
//!
//! Every interval that recovery could not fill (samples lost, or a long silence while the
//! wheels turned) is a gap ([`gaps`]): counted and its length kept, both in each published
//! pose (`gaps`, `last_gap_s`), and bridged by the cumulative angles however long it was: what
//! the wheels turned is measured, only the path in between is approximated (as one arc, or two
//! when the angles show one change of duties). [`Estimator::max_interval_s`] bounds only
//! [`Estimator::advance_to`], which guesses by holding the newest omegas.
//!
//! A restarted estimator resumes ([`Estimator::resume_from`]) from the last pose published: the
//! pose carries the wheel state it was integrated through ([`omni_protocol::WheelMark`]: its
//! sequence number, omegas and angles), which becomes the baseline, so the estimator carries on
//! exactly as the one that died would have. Wheel states up to that pose's stamp (the cache's
//! history) are already in it and skipped ([`Estimator::in_pose`]); the first one after it is
//! an ordinary interval, a gap if samples between are gone, bridged by the angles either way.
//! A pose without a mark (not an estimator's) makes the first wheel state the baseline, and if
//! that one is later than the pose, the motion in between is lost, counted and said.
//!
//! The pose is the mean of an EKF ([`fusion`], its laws in [`ekf`], its numbers
//! [`EkfConfig`]): each piece of motion integrated above is its prediction (the same call, so
//! without detections the pose is dead reckoning to the bit), with process noise proportional
//! to what was travelled, scaled up by [`EkfConfig::gap_noise_scale`] over a gap and grown by
//! what the robot could have done over motion lost outright. [`Estimator::on_landmarks`] fuses
//! detections of the map's landmarks ([`Estimator::with_landmarks`]) at the state they were
//! captured at, however late (within the history kept). The pose carries the covariance.
//! [`Estimator::with_slam`] runs EKF-SLAM ([`slam`]) instead: no map at the start; the map is
//! published and resumed by a restarted estimator through [`mapped`].

pub mod config;
pub mod ekf;
mod filter;
pub mod fusion;
pub mod gaps;
mod joint;
mod localize;
pub mod mapped;
mod rebaseline;
mod ring;
pub mod shell;
pub mod slam;

use omni_mecanum::{Geometry, MotorLag, frames};
use omni_protocol::{Header, Pose2, PoseEstimate, Twist2, WheelMark, WheelState};

pub use config::{EkfConfig, FilterConfig};
pub use ekf::{Belief, Measurement, Motion, Verdict};
use filter::Filter;
pub use fusion::{Fusion, LandmarkCounts};
pub use gaps::Gaps;
pub use mapped::{MapPacer, MapResumed, MappedLandmark};
pub use rebaseline::Rebaseline;
pub use slam::{Slam, SlamConfig};

/// The dead-reckoning core.
#[derive(Debug, Clone)]
pub struct Estimator {
    geometry: Geometry,
    /// The EKF: its mean is the pose (dead reckoning to the bit without detections).
    filter: Filter,
    /// Body twist of the newest sample's omegas: what the robot does from `stamp_s` on.
    body: Twist2,
    /// The newest sample's omegas, rad/s.
    omega: [f64; 4],
    /// The wheels' response to their commands (`robot.toml` `[drive] motor_lag_s`), and the
    /// speeds it has them at, `stamp_s`, rad/s: what the prediction turns them at.
    lag: MotorLag,
    lagged: [f64; 4],
    /// The wheel angles at `stamp_s` (the newest sample's, moved on by [`Estimator::advance_to`]).
    angle_rad: [f64; 4],
    /// The newest sample's sequence number.
    seq: Option<u64>,
    stamp_s: Option<f64>,
    max_interval_s: f64,
    rebaselines: u64,
    gaps: Gaps,
    /// The stamp of the pose resumed from, until a wheel state after it arrives, seconds.
    resume_at_s: Option<f64>,
    /// Whether the pose resumed from carried its wheel state (then it is the baseline).
    resume_marked: bool,
    /// Why the newest re-baseline happened (for the log: a user needs to know which guard).
    last_rebaseline: Option<Rebaseline>,
}

/// A wheel that turned less than this did not turn (rounding of the cumulative angles), rad.
const MOVED_RAD: f64 = 1e-9;

/// Stamps this close are the same wheel state (they are copied, as nanoseconds), seconds.
const SAME_STAMP_S: f64 = 1e-6;

/// No wheel of this robot turns faster (about 14 rad/s at full duty): an interval whose angles
/// say otherwise is not one sender's (it restarted, its angles from zero), rad/s.
const MAX_WHEEL_RAD_S: f64 = 50.0;

/// Whether an interval of `dt_s` over which the wheels turned `turned` (the cumulative angles'
/// increments: measured, not guessed) is integrated. However long: the angles say what the
/// wheels did, only the path between the samples is approximated.
fn bridgeable(dt_s: f64, turned: &[f64; 4]) -> bool {
    dt_s.is_finite()
        && dt_s >= 0.0
        && turned.iter().all(|a| a.abs() <= MAX_WHEEL_RAD_S * dt_s + MOVED_RAD)
}

/// What wheel `i` turned between the held angles and `wheels`, rad.
fn wheel_sample_delta(wheels: &WheelState, held: &[f64; 4], i: usize) -> f64 {
    wheels.angle_rad[i] - held[i]
}

impl Estimator {
    /// [`Estimator::advance_to`] holds the newest omegas at most this long (see the module
    /// docs), seconds.
    pub const DEFAULT_MAX_INTERVAL_S: f64 = 1.0;

    /// Starts at `initial`, at rest, before any sample.
    pub fn new(geometry: Geometry, initial: Pose2) -> Self {
        Self {
            geometry,
            filter: Filter::Localize(Box::new(Fusion::new(EkfConfig::default(), initial))),
            body: Twist2::ZERO,
            omega: [0.0; 4],
            lag: MotorLag::NONE,
            lagged: [0.0; 4],
            angle_rad: [0.0; 4],
            seq: None,
            stamp_s: None,
            max_interval_s: Self::DEFAULT_MAX_INTERVAL_S,
            rebaselines: 0,
            gaps: Gaps::default(),
            resume_at_s: None,
            resume_marked: false,
            last_rebaseline: None,
        }
    }

    /// Predicts with the wheels' first-order lag ([`omni_mecanum::lag`]): a wheel state says
    /// what the wheels were commanded, the motion follows it by the lag. None (the default):
    /// the commanded speeds at once, dead reckoning of the wheel angles to the bit.
    pub fn with_motor_lag(mut self, lag: MotorLag) -> Self {
        self.lag = lag;
        self
    }

    /// Resumes from `last`, a pose a previous estimator published stamped `stamp_s` (the
    /// stamp of the wheel state it was integrated through): same pose, same gap counts, its
    /// wheel state (when the pose carries it) as the baseline, and the wheel states up to that
    /// stamp not integrated again.
    pub fn resume_from(mut self, last: &PoseEstimate, stamp_s: f64) -> Self {
        self.resume(last, stamp_s);
        self
    }

    /// [`Estimator::resume_from`], in place.
    pub fn resume(&mut self, last: &PoseEstimate, stamp_s: f64) {
        let at = stamp_s.is_finite().then_some(stamp_s);
        self.filter.reset(last.pose, Belief::cov_from_upper(last.covariance), at);
        self.gaps.restore(last.gaps, last.last_gap_s);
        self.resume_at_s = stamp_s.is_finite().then_some(stamp_s);
        self.resume_marked = false;
        if let (Some(mark), Some(t0)) = (last.through, self.resume_at_s) {
            self.seq = Some(mark.seq);
            self.stamp_s = Some(t0);
            self.omega = mark.omega;
            // Not in the mark: taken as at their commanded speed (off by at most a lag's
            // worth of one change of duty).
            self.lagged = mark.omega;
            self.angle_rad = mark.angle_rad;
            self.body = self.geometry.forward(mark.omega);
            self.resume_marked = true;
        }
    }

    /// Whether a wheel state stamped `stamp_s` is already in the pose resumed from (the cache's
    /// history replayed): [`Estimator::on_wheels`] skips it, and a shell publishes nothing.
    pub fn in_pose(&self, stamp_s: f64) -> bool {
        self.resume_at_s.is_some_and(|t0| {
            stamp_s.is_finite()
                && (stamp_s < t0 - SAME_STAMP_S
                    || (self.resume_marked && stamp_s <= t0 + SAME_STAMP_S))
        })
    }

    /// Sets the longest interval between samples that is not a gap, seconds.
    pub fn with_expected_period_s(mut self, expected_period_s: f64) -> Self {
        self.gaps = Gaps::new(expected_period_s);
        self
    }

    /// `n` wheel states are lost for good (the subscription's miss event): the interval they
    /// were in is a gap.
    pub fn on_missed(&mut self, n: u32) {
        self.gaps.on_missed(n);
    }

    /// The gap bookkeeping: how many, the newest one's length.
    pub fn gaps(&self) -> &Gaps {
        &self.gaps
    }

    /// Sets the longest interval integrated, seconds (a non-positive value integrates none).
    pub fn with_max_interval_s(mut self, max_interval_s: f64) -> Self {
        self.max_interval_s = max_interval_s;
        self
    }

    pub fn max_interval_s(&self) -> f64 {
        self.max_interval_s
    }

    /// A wheel sample stamped `stamp_s` (seconds on the sender's clock, the header's stamp):
    /// moves the pose by what the wheels turned since the previous sample, then holds this one's
    /// omegas. Non-finite omegas or angles (never on the wire: the codec refuses them) are held
    /// as zero and counted.
    pub fn on_wheels(&mut self, wheels: &WheelState, stamp_s: f64) -> PoseEstimate {
        if self.in_pose(stamp_s) {
            return self.estimate();
        }
        if let Some(t0) = self.resume_at_s.take()
            && !self.resume_marked
            && stamp_s.is_finite()
            && stamp_s > t0 + SAME_STAMP_S
        {
            // A pose without its wheel state, and the one it was integrated through is gone:
            // what the wheels did from then to this one is unknown, so this is a re-baseline
            // as well as a gap, and the log says so.
            self.gaps.on_unfilled(stamp_s - t0);
            self.filter.lost(t0, stamp_s);
            self.rebaselines += 1;
            self.last_rebaseline = Some(Rebaseline::ResumedStateGone { after_s: stamp_s - t0 });
        }
        let previous = self.seq;
        let restarted = previous.is_some_and(|seq| wheels.header.seq <= seq);
        self.seq = Some(wheels.header.seq);
        let finite = wheels.omega.iter().chain(&wheels.angle_rad).all(|w| w.is_finite());
        let turned: [f64; 4] =
            std::array::from_fn(|i| wheel_sample_delta(wheels, &self.angle_rad, i));
        // Whether the lag's speeds were carried through the interval (else they are taken as
        // the new commands': nothing says what the wheels did in between).
        let mut lag_known = false;
        match self.stamp_s {
            Some(t) if !restarted && finite && bridgeable(stamp_s - t, &turned) => {
                let step = previous.map_or(1, |seq| wheels.header.seq - seq);
                let moved = turned.iter().any(|a| a.abs() > MOVED_RAD);
                let gap = self.gaps.on_interval(stamp_s - t, step, moved);
                // Commanded to stand, the wheels may still be running down (the lag).
                let running =
                    self.lag != MotorLag::NONE && self.lagged.iter().any(|w| w.abs() > MOVED_RAD);
                if moved || (running && stamp_s > t) {
                    let scale = if gap { self.filter.config().gap_noise_scale } else { 1.0 };
                    lag_known = self.moved(t, stamp_s, turned, wheels.omega, scale);
                } else {
                    lag_known = true;
                }
            }
            None => {}
            Some(t) => {
                self.rebaselines += 1;
                let dt = stamp_s - t;
                let most = turned.iter().fold(0.0_f64, |m, a| m.max(a.abs()));
                // A value, not a string: the lockstep steps through here every tick and a tick
                // allocates nothing.
                self.last_rebaseline = Some(if restarted {
                    Rebaseline::SenderRestarted {
                        seq: wheels.header.seq,
                        previous: previous.unwrap_or_default(),
                    }
                } else if !finite {
                    Rebaseline::NonFinite
                } else if !(dt.is_finite() && dt >= 0.0) {
                    Rebaseline::Stamp { dt_s: dt }
                } else {
                    Rebaseline::Implausible { turned_rad: most, dt_s: dt }
                });
                if finite && (restarted || !bridgeable(stamp_s - t, &turned)) {
                    // A restart, or angles no wheel can turn: what came before is not this
                    // sender's, so nothing it missed is owed.
                    self.gaps.forget_missed();
                }
            }
        }
        if stamp_s.is_finite() {
            self.stamp_s = Some(stamp_s);
        }
        if finite {
            self.omega = wheels.omega;
            self.angle_rad = wheels.angle_rad;
            self.body = self.geometry.forward(wheels.omega);
        } else {
            self.omega = [0.0; 4];
            self.body = Twist2::ZERO;
        }
        if !lag_known {
            self.lagged = self.omega;
        }
        self.estimate()
    }

    /// Moves the pose (predicts the EKF) by what the wheels turned, `turned`, over `(t0_s,
    /// t1_s]`, starting at the held omegas and ending at `omega_end`, the process noise's
    /// standard deviations scaled by `noise_scale`. When the angles say the duties changed
    /// once in between (the usual case: the bridge writes about once per sample), the switch
    /// time is recovered from them and the two pieces are integrated exactly; otherwise the
    /// displacement is one arc spread evenly over the interval. Each piece's motion is the
    /// mean of the wheels' lagged response to its omegas (without a lag, the omegas); returns
    /// whether it was (the arc is what the angles say, lag or not).
    fn moved(
        &mut self,
        t0_s: f64,
        t1_s: f64,
        turned: [f64; 4],
        omega_end: [f64; 4],
        noise_scale: f64,
    ) -> bool {
        let dt_s = t1_s - t0_s;
        let (w0, w1) = (self.omega, omega_end);
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..4 {
            // turned = w0 a + w1 (dt - a)  =>  (turned - w1 dt) = (w0 - w1) a
            num += (turned[i] - w1[i] * dt_s) * (w0[i] - w1[i]);
            den += (w0[i] - w1[i]).powi(2);
        }
        // The same omegas all along: one piece, which only the lag makes differ from the arc.
        let constant = den <= 1e-12;
        if dt_s > 0.0 && (!constant || self.lag != MotorLag::NONE) {
            let a = if constant { dt_s } else { (num / den).clamp(0.0, dt_s) };
            let fits = (0..4).all(|i| {
                let model = w0[i] * a + w1[i] * (dt_s - a);
                (model - turned[i]).abs() <= 1e-6 + 1e-3 * turned[i].abs()
            });
            if fits {
                let first = self.lagged_motion(w0, a, noise_scale);
                self.filter.predict(t0_s, t0_s + a, first);
                if !constant {
                    let second = self.lagged_motion(w1, dt_s - a, noise_scale);
                    self.filter.predict(t0_s + a, t1_s, second);
                }
                return true;
            }
        }
        // The displacement as a constant body twist over one unit of time: the same arc as
        // spreading it over the interval.
        let arc = Motion { body: self.geometry.forward(turned), twist_s: 1.0, noise_scale };
        self.filter.predict(t0_s, t1_s, arc);
        false
    }

    /// The wheels commanded `omega` for `twist_s`: the motion at their lagged response's mean.
    fn lagged_motion(&mut self, omega: [f64; 4], twist_s: f64, noise_scale: f64) -> Motion {
        let step = self.lag.over(twist_s);
        let mean = std::array::from_fn(|i| step.hold(&mut self.lagged[i], omega[i]));
        Motion { body: self.geometry.forward(mean), twist_s, noise_scale }
    }

    /// Whether holding the newest omegas for `dt` is a fair guess ([`Estimator::advance_to`]).
    fn integrable(&self, dt: f64) -> bool {
        dt.is_finite() && dt >= 0.0 && dt <= self.max_interval_s
    }

    /// The pose at `now_s` with the newest sample's omegas still in effect (the MegaPi holds
    /// them), which becomes the start of the next interval: the same as receiving a sample that
    /// repeats the newest omegas at `now_s`, angles moved on accordingly. Lets a caller with its
    /// own clock (the lockstep simulator, a timer in a shell) have the pose at a given time.
    pub fn advance_to(&mut self, now_s: f64) -> PoseEstimate {
        match self.stamp_s {
            Some(t) => {
                let dt = now_s - t;
                if self.integrable(dt) {
                    if dt > 0.0 {
                        let held = self.lagged_motion(self.omega, dt, 1.0);
                        self.filter.predict(t, now_s, held);
                        for (a, w) in self.angle_rad.iter_mut().zip(self.omega) {
                            *a += w * dt;
                        }
                    }
                } else {
                    self.rebaselines += 1;
                }
                if now_s.is_finite() {
                    self.stamp_s = Some(now_s);
                }
            }
            None if now_s.is_finite() => self.stamp_s = Some(now_s),
            None => {}
        }
        self.estimate()
    }

    /// The robot is at `pose` now: the next interval starts from there (the wheels keep doing
    /// what the newest sample says).
    pub fn reset(&mut self, pose: Pose2) {
        self.filter.reset(pose, None, self.stamp_s);
    }

    /// The newest estimate: the pose at the newest stamp, the world twist of the newest sample.
    pub fn estimate(&self) -> PoseEstimate {
        let belief = &self.filter.belief();
        PoseEstimate {
            header: Header::default(),
            pose: belief.mean,
            twist: frames::body_to_world(belief.mean.theta, self.body),
            gaps: self.gaps.count(),
            last_gap_s: self.gaps.last_s(),
            covariance: belief.upper(),
            through: self.seq.map(|seq| WheelMark {
                seq,
                omega: self.omega,
                angle_rad: self.angle_rad,
            }),
        }
    }

    /// The newest stamp, seconds.
    pub fn stamp_s(&self) -> Option<f64> {
        self.stamp_s
    }

    /// Samples whose interval was not integrated (or whose omegas were not finite).
    /// Why the newest re-baseline happened.
    pub fn last_rebaseline(&self) -> Option<Rebaseline> {
        self.last_rebaseline
    }

    pub fn rebaselines(&self) -> u64 {
        self.rebaselines
    }
}
