//! EKF-SLAM: the map unknown at the start. The state is the robot (x, y, theta) and each
//! landmark seen so far (x, y, the yaw it faces), with their joint covariance; a landmark
//! enters at first sight (or after `confirm_after` sightings), placed by the inverse of the
//! measurement model ([`omni_landmarks::landmark_from`]) with the robot's and the detection's uncertainty
//! propagated through its Jacobians. Same laws as localization ([`crate::ekf`]): the wheels'
//! exact motion, the same process and measurement noise, the same gate, the Joseph form (here
//! expanded, `O(n^2)` per detection). State and covariance are allocated for `max_landmarks`
//! at construction: nothing allocates per interval or per detection.
//!
//! Late detections: the filter runs `lag_s` behind the wheels ([`SlamConfig::lag_s`]): the
//! intervals of the last `lag_s` and the detections captured in them wait, and each detection
//! rebuilds the state now from the lagged one (a copy, then those intervals and detections in
//! capture order), so a detection up to `lag_s` late is fused at the state it was captured at,
//! and at once. Older ones are too late (counted). The estimator runs it with
//! [`crate::Estimator::with_slam`].

use omni_landmarks::{CameraMount, Landmark, LandmarkMap};
use omni_protocol::Pose2;
use serde::{Deserialize, Serialize};

use crate::config::EkfConfig;
use crate::ekf::{Belief, Measurement, Motion};
use crate::fusion::LandmarkCounts;
use crate::joint::Joint;
use crate::mapped::MappedLandmark;
use crate::ring::Ring;

/// `[slam]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlamConfig {
    /// Landmarks the state has room for (32: the arena has 8).
    pub max_landmarks: usize,
    /// Sightings of an id before it enters the map (1: at first sight; more keeps a one-off
    /// wrong id out).
    pub confirm_after: u32,
    /// The edge length written for a landmark in the map file, metres.
    pub size_m: f64,
    /// How far the filter runs behind the wheels: detections up to this late are fused where
    /// they were captured, seconds (0.6: the RB5 reports say up to 0.5 s).
    pub lag_s: f64,
}

impl SlamConfig {
    /// The most landmarks a state may hold (its covariance is `(3 + 3n)^2`).
    pub const MAX_LANDMARKS: usize = 64;
}

impl Default for SlamConfig {
    fn default() -> Self {
        Self { max_landmarks: 32, confirm_after: 1, size_m: 0.16, lag_s: 0.6 }
    }
}

/// Intervals waiting behind the lag (at 50 Hz with a duty change each, 0.6 s is 60).
const PENDING_INTERVALS: usize = 256;
/// Detections waiting behind the lag.
const PENDING_DETECTIONS: usize = 512;

/// EKF-SLAM with its lag.
#[derive(Debug, Clone)]
pub struct Slam {
    slam: SlamConfig,
    mount: CameraMount,
    lag_s: f64,
    /// The state at `committed_s`: every interval and detection up to then fused for good.
    committed: Joint,
    committed_s: Option<f64>,
    /// The state now: `committed` and everything pending.
    head: Joint,
    pending: Ring<(f64, f64, Motion)>,
    /// Captured after `committed_s`, in capture order.
    detections: Ring<(f64, Measurement)>,
    too_late: u64,
}

impl Slam {
    pub fn new(cfg: EkfConfig, slam: SlamConfig, mount: CameraMount, initial: Pose2) -> Self {
        let committed = Joint::new(cfg, slam, mount, initial);
        Self {
            slam,
            mount,
            lag_s: slam.lag_s.max(0.0),
            // Built, not cloned: a clone's lists have no spare capacity, and the head is
            // copied into on every detection (that must not allocate).
            head: Joint::new(cfg, slam, mount, initial),
            committed,
            committed_s: None,
            pending: Ring::with_capacity(PENDING_INTERVALS),
            detections: Ring::with_capacity(PENDING_DETECTIONS),
            too_late: 0,
        }
    }

    /// The wheels moved `motion` over `(t0_s, t1_s]`.
    pub fn predict(&mut self, t0_s: f64, t1_s: f64, motion: Motion) {
        if self.pending.is_full() {
            self.commit_one();
        }
        self.pending.push((t0_s, t1_s, motion));
        // Committing repeats what the head already did, in the same order: the head stays.
        while self.pending.first().is_some_and(|&(_, t1, _)| t1 <= t1_s - self.lag_s) {
            self.commit_one();
        }
        if self.detections.last().is_some_and(|&(t, _)| t > t0_s) {
            // A detection the head fused after the newest interval belongs inside this one.
            self.rebuild();
        } else {
            self.head.predict(motion);
        }
    }

    /// Detections captured at `capture_s` (the wheels' clock).
    pub fn on_measurements(&mut self, capture_s: f64, ms: &[Measurement]) {
        for m in ms {
            let late = self.committed_s.is_some_and(|c| capture_s < c);
            if !capture_s.is_finite() || late || self.detections.is_full() {
                self.too_late += 1;
                continue;
            }
            self.detections.push((capture_s, *m));
            let mut i = self.detections.len() - 1;
            while i > 0 && self.detections.get(i - 1).is_some_and(|d| d.0 > capture_s) {
                self.detections.swap(i - 1, i);
                i -= 1;
            }
        }
        self.rebuild();
    }

    /// The robot is at `pose` (uncertain by `cov`, else the configured initial) as of `at_s`:
    /// the map starts again, nothing captured before `at_s` is fused.
    pub fn reset(&mut self, pose: Pose2, cov: Option<nalgebra::Matrix3<f64>>, at_s: Option<f64>) {
        self.committed.restart(pose, cov);
        self.head.copy_from(&self.committed);
        self.pending.clear();
        self.detections.clear();
        self.committed_s = at_s.filter(|t| t.is_finite());
    }

    /// Resumes the map a previous filter published (`state/map`), after [`Slam::reset`] put the
    /// robot where that filter left it: each landmark enters the state with its position
    /// covariance, its yaw as uncertain as one detection makes it ([`EkfConfig::yaw_sigma_rad`]:
    /// the map does not carry the yaw's), uncorrelated with the robot and the others
    /// ([`Joint::insert`]); the detection counts carry on. Detections fused from then on refine
    /// them as if they had been mapped here. Returns how many landmarks entered: not those
    /// mapped already, those past [`SlamConfig::max_landmarks`], or those whose covariance no
    /// filter can hold (negative variances, a correlation beyond 1, not finite).
    pub fn resume_with(&mut self, landmarks: &[MappedLandmark], counts: LandmarkCounts) -> usize {
        let yaw_var = self.config().yaw_sigma_rad.powi(2);
        let entered =
            landmarks.iter().filter(|l| l.is_sound() && self.committed.insert(l, yaw_var)).count();
        self.committed.restore_counts(LandmarkCounts { too_late: 0, ..counts });
        self.too_late = counts.too_late;
        self.rebuild();
        entered
    }

    /// The motion over `(t0_s, t1_s]` is lost: the robot's covariance grows as in
    /// localization ([`crate::fusion::Fusion::lost`]), at once.
    pub fn lost(&mut self, t0_s: f64, t1_s: f64) {
        let var = self.config().lost_variance(t1_s - t0_s);
        self.committed.inflate(var);
        self.head.inflate(var);
    }

    pub fn config(&self) -> &EkfConfig {
        self.committed.config()
    }

    /// Other numbers from now on; the map and what is pending kept.
    pub fn set_config(&mut self, cfg: EkfConfig) {
        self.committed.set_config(cfg);
        self.head.set_config(cfg);
    }

    pub fn slam_config(&self) -> SlamConfig {
        self.slam
    }

    pub fn mount(&self) -> CameraMount {
        self.mount
    }

    /// Fuses everything pending for good (the end of a run, before the map is written).
    pub fn flush(&mut self) {
        while !self.pending.is_empty() {
            self.commit_one();
        }
        while let Some((_, m)) = self.detections.pop_front() {
            self.committed.on_measurements(std::slice::from_ref(&m));
        }
        self.rebuild();
    }

    /// The oldest pending interval, and the detections captured up to its end, fused for good.
    fn commit_one(&mut self) {
        let Some(iv) = self.pending.pop_front() else { return };
        let used = through(&mut self.committed, iv, &self.detections, 0);
        for _ in 0..used {
            self.detections.pop_front();
        }
        self.committed_s = Some(iv.1);
    }

    fn rebuild(&mut self) {
        self.head.copy_from(&self.committed);
        let mut j = 0;
        for i in 0..self.pending.len() {
            if let Some(&iv) = self.pending.get(i) {
                j = through(&mut self.head, iv, &self.detections, j);
            }
        }
        while let Some(&(_, m)) = self.detections.get(j) {
            self.head.on_measurements(std::slice::from_ref(&m));
            j += 1;
        }
    }

    /// The robot's pose now and its own covariance block.
    pub fn robot(&self) -> Belief {
        self.head.robot()
    }

    /// Detections used, rejected, waiting for confirmation (`unknown`), too late.
    pub fn counts(&self) -> LandmarkCounts {
        LandmarkCounts { too_late: self.too_late, ..self.head.counts() }
    }

    /// The landmarks mapped so far, in the order first seen.
    pub fn landmarks(&self) -> impl Iterator<Item = Landmark> + '_ {
        self.head.landmarks()
    }

    /// A landmark's position covariance (x, y), m^2.
    pub fn landmark_cov(&self, id: u32) -> Option<[[f64; 2]; 2]> {
        self.head.landmark_cov(id)
    }

    /// The landmarks mapped so far with their position covariance and the detections fused,
    /// in the order first seen (what `state/map` carries).
    pub fn mapped(&self) -> impl Iterator<Item = MappedLandmark> + '_ {
        self.head.mapped()
    }

    /// The map built (what `--slam` writes and `--map` loads).
    pub fn map(&self) -> LandmarkMap {
        self.head.map()
    }
}

/// Moves `joint` through interval `iv`, fusing the detections from index `j` on captured up
/// to its end (splitting its motion at each one inside it); returns the index of the first
/// detection left.
fn through(
    joint: &mut Joint,
    iv: (f64, f64, Motion),
    detections: &Ring<(f64, Measurement)>,
    mut j: usize,
) -> usize {
    let (t0, t1, motion) = iv;
    let mut done = 0.0;
    while let Some(&(t, m)) = detections.get(j)
        && t < t1
    {
        let f = if t1 > t0 { ((t - t0) / (t1 - t0)).clamp(0.0, 1.0) } else { 0.0 };
        if f > done {
            joint.predict(Motion { twist_s: (f - done) * motion.twist_s, ..motion });
            done = f;
        }
        joint.on_measurements(std::slice::from_ref(&m));
        j += 1;
    }
    if done < 1.0 {
        joint.predict(Motion { twist_s: (1.0 - done) * motion.twist_s, ..motion });
    }
    j
}
