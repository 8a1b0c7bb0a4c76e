//! The EKF over time: the belief, a bounded history of the intervals it was predicted over (with
//! the belief at each one's start) and of the detections fused, so a detection that arrives
//! late is fused at the state it was captured at and the motion since is predicted again
//! (re-propagation). Both histories are rings allocated at construction: nothing allocates per
//! interval or per detection.
//!
//! Time: interval `i` spans `(t0, t1]` of the wheels' clock; a detection captured at `t` in it
//! splits its motion at `t` (a constant twist: the two parts compose to the whole exactly), one
//! captured between two intervals (parked, nothing recorded) is fused at the end of the earlier
//! one. A capture after the newest state is taken as the newest state's (clocks a little
//! apart). A capture older than what can be replayed (before the oldest interval kept, before
//! a reset, older than [`EkfConfig::max_latency_s`], or needing a detection the ring dropped) is
//! too late: counted, not fused.

use omni_landmarks::{CameraMount, Landmark, LandmarkMap};
use omni_protocol::Pose2;

use crate::config::EkfConfig;
use crate::ekf::{self, Belief, Measurement, Motion, Verdict};
use crate::mapped::MappedLandmark;
use crate::ring::Ring;

/// What detections came to, since the start: used (as the newest re-propagation judged them),
/// rejected by the gate, of an id not in the map (SLAM: waiting for confirmation), too late.
/// The wire's counts (`state/map`), so the estimator and the message cannot disagree.
pub use omni_protocol::DetectionCounts as LandmarkCounts;

#[derive(Debug, Clone, Copy)]
enum Step {
    Move(Motion),
    /// Motion lost outright: this much variance added (x, y each; theta).
    Lost([f64; 3]),
}

#[derive(Debug, Clone, Copy)]
struct Interval {
    t0_s: f64,
    t1_s: f64,
    step: Step,
    /// The belief at `t0_s`, every detection up to it fused.
    before: Belief,
}

#[derive(Debug, Clone, Copy)]
struct Stored {
    t_s: f64,
    m: Measurement,
    /// How the latest pass judged it (`None` before the first).
    verdict: Option<Verdict>,
}

/// The filter with its history.
#[derive(Debug, Clone)]
pub struct Fusion {
    cfg: EkfConfig,
    mount: CameraMount,
    landmarks: Vec<Landmark>,
    /// Detections of each of `landmarks` used, as the newest re-propagation judged them.
    used_of: Vec<u32>,
    belief: Belief,
    history: Ring<Interval>,
    stored: Ring<Stored>,
    /// Nothing captured before this can be fused any more, seconds.
    sealed_s: f64,
    counts: LandmarkCounts,
}

impl Fusion {
    /// Starts at `initial` with the configured initial uncertainty, no landmarks.
    pub fn new(cfg: EkfConfig, initial: Pose2) -> Self {
        Self {
            cfg,
            mount: CameraMount::CENTRE,
            landmarks: Vec::new(),
            used_of: Vec::new(),
            belief: Belief::new(initial, cfg.initial_sigma_xy_m, cfg.initial_sigma_theta_rad),
            history: Ring::with_capacity(cfg.history_len),
            stored: Ring::with_capacity(cfg.measurements_len),
            sealed_s: f64::NEG_INFINITY,
            counts: LandmarkCounts::default(),
        }
    }

    /// Localizes against `map`, seen by the camera on `mount`.
    pub fn with_landmarks(mut self, map: &LandmarkMap, mount: CameraMount) -> Self {
        self.landmarks = map.landmarks().collect();
        self.used_of = vec![0; self.landmarks.len()];
        self.mount = mount;
        self
    }

    /// The same landmarks and mount with other numbers, started again at the current mean.
    pub fn reconfigured(self, cfg: EkfConfig) -> Self {
        Self {
            mount: self.mount,
            landmarks: self.landmarks,
            used_of: self.used_of,
            ..Fusion::new(cfg, self.belief.mean)
        }
    }

    /// Whether it has a map to localize against.
    pub fn has_landmarks(&self) -> bool {
        !self.landmarks.is_empty()
    }

    pub fn config(&self) -> &EkfConfig {
        &self.cfg
    }

    /// Other numbers from now on; the belief and the history kept.
    pub fn set_config(&mut self, cfg: EkfConfig) {
        self.cfg = cfg;
    }

    pub fn belief(&self) -> &Belief {
        &self.belief
    }

    pub fn counts(&self) -> LandmarkCounts {
        self.counts
    }

    /// The map's landmarks, each with the detections of it used (their covariance zero: the
    /// map is known).
    pub fn mapped(&self) -> impl Iterator<Item = MappedLandmark> + '_ {
        self.landmarks.iter().zip(&self.used_of).map(|(&landmark, &detections)| MappedLandmark {
            landmark,
            cov_xy: [[0.0; 2]; 2],
            detections,
        })
    }

    /// Carries on the counts of an estimator that ran before (`state/map`): the totals, and
    /// each landmark's used detections by id (`before`: id and count).
    pub fn restore_counts(&mut self, counts: LandmarkCounts, before: &[(u32, u32)]) {
        self.counts = counts;
        for (l, n) in self.landmarks.iter().zip(&mut self.used_of) {
            *n = before.iter().find(|(id, _)| *id == l.id).map_or(0, |&(_, c)| c);
        }
    }

    /// The robot is at `pose` (uncertain by `cov`, else by the configured initial) as of
    /// `at_s`: what came before is forgotten and nothing captured before `at_s` is fused.
    pub fn reset(&mut self, pose: Pose2, cov: Option<nalgebra::Matrix3<f64>>, at_s: Option<f64>) {
        self.belief =
            Belief::new(pose, self.cfg.initial_sigma_xy_m, self.cfg.initial_sigma_theta_rad);
        if let Some(cov) = cov {
            self.belief.cov = cov;
        }
        self.history.clear();
        self.stored.clear();
        self.sealed_s = at_s.filter(|t| t.is_finite()).unwrap_or(f64::NEG_INFINITY);
    }

    /// The wheels moved `motion` over `(t0_s, t1_s]`.
    pub fn predict(&mut self, t0_s: f64, t1_s: f64, motion: Motion) {
        let before = self.belief;
        self.belief = ekf::predict(&before, &motion, motion.twist_s, &self.cfg);
        if !motion.is_still() {
            self.record(Interval { t0_s, t1_s, step: Step::Move(motion), before });
        }
    }

    /// The motion over `(t0_s, t1_s]` is lost: the covariance grows by what the robot could
    /// have done in that time ([`EkfConfig::lost_speed_m_s`], [`EkfConfig::lost_turn_rad_s`]).
    pub fn lost(&mut self, t0_s: f64, t1_s: f64) {
        let var = self.cfg.lost_variance(t1_s - t0_s);
        let before = self.belief;
        self.belief = ekf::inflate(&before, var);
        self.record(Interval { t0_s, t1_s, step: Step::Lost(var), before });
    }

    fn record(&mut self, interval: Interval) {
        self.history.push(interval);
    }

    fn landmark(&self, id: u32) -> Option<Landmark> {
        self.landmarks.iter().copied().find(|l| l.id == id)
    }

    /// Detections captured at `capture_s` (the wheels' clock), the newest state being at
    /// `now_s` (`None` before the first wheel state).
    pub fn on_measurements(&mut self, capture_s: f64, now_s: Option<f64>, ms: &[Measurement]) {
        for m in ms {
            self.on_measurement(capture_s, now_s, m);
        }
    }

    fn on_measurement(&mut self, capture_s: f64, now_s: Option<f64>, m: &Measurement) {
        if self.landmark(m.id).is_none() {
            self.counts.unknown += 1;
            return;
        }
        let t = now_s.map_or(capture_s, |now| capture_s.min(now));
        let stale = now_s.is_some_and(|now| t < now - self.cfg.max_latency_s);
        if !t.is_finite() || stale || t < self.sealed_s {
            self.counts.too_late += 1;
            return;
        }
        let newest = self.history.last().map(|i| i.t1_s);
        if newest.is_none_or(|t1| t >= t1) {
            // At (or after) the newest interval's end: the current belief is the state then.
            let (b, verdict) = self.fuse(&self.belief, m);
            self.belief = b;
            self.count(m.id, None, verdict);
            self.store(Stored { t_s: t, m: *m, verdict: Some(verdict) });
            return;
        }
        // The interval it was captured in (or the one before the parked spell it fell in).
        let Some(k) = (0..self.history.len())
            .rev()
            .find(|&i| self.history.get(i).is_some_and(|iv| iv.t0_s < t))
        else {
            self.counts.too_late += 1;
            return;
        };
        let t0 = self.history.get(k).map_or(f64::INFINITY, |iv| iv.t0_s);
        let would_drop_needed =
            self.stored.is_full() && self.stored.first().is_some_and(|s| s.t_s > t0);
        if t0 < self.sealed_s || would_drop_needed {
            self.counts.too_late += 1;
            return;
        }
        self.store(Stored { t_s: t, m: *m, verdict: None });
        self.replay_from(k);
    }

    /// Keeps `s` in capture order (after any captured at the same time).
    fn store(&mut self, s: Stored) {
        if let Some(dropped) = self.stored.push(s) {
            self.sealed_s = self.sealed_s.max(dropped.t_s);
        }
        let mut i = self.stored.len() - 1;
        while i > 0 && self.stored.get(i - 1).is_some_and(|p| p.t_s > s.t_s) {
            self.stored.swap(i - 1, i);
            i -= 1;
        }
    }

    fn fuse(&self, b: &Belief, m: &Measurement) -> (Belief, Verdict) {
        match self.landmark(m.id) {
            Some(l) => ekf::update(b, &self.cfg, self.mount, &l, m),
            None => (*b, Verdict::Rejected),
        }
    }

    /// A detection of landmark `id` judged `new` (it was `old` in the previous pass).
    fn count(&mut self, id: u32, old: Option<Verdict>, new: Verdict) {
        let mut used = 0;
        match old {
            Some(Verdict::Used) => {
                self.counts.used -= 1;
                used -= 1;
            }
            Some(Verdict::Rejected) => self.counts.rejected -= 1,
            None => {}
        }
        match new {
            Verdict::Used => {
                self.counts.used += 1;
                used += 1;
            }
            Verdict::Rejected => self.counts.rejected += 1,
        }
        let of = self.landmarks.iter().position(|l| l.id == id);
        if let Some(n) = of.and_then(|i| self.used_of.get_mut(i)) {
            *n = n.saturating_add_signed(used);
        }
    }

    /// Fuses stored detection `j` into `b` again, recounting it.
    fn refuse(&mut self, b: Belief, j: usize) -> Belief {
        let Some(s) = self.stored.get(j).copied() else { return b };
        let (next, verdict) = self.fuse(&b, &s.m);
        self.count(s.m.id, s.verdict, verdict);
        if let Some(slot) = self.stored.get_mut(j) {
            slot.verdict = Some(verdict);
        }
        next
    }

    /// Re-propagates from the start of interval `k`: every interval since predicted again,
    /// every detection since fused again at its capture time.
    fn replay_from(&mut self, k: usize) {
        let Some(first) = self.history.get(k).copied() else { return };
        let mut b = first.before;
        let mut j = self.stored.len();
        while j > 0 && self.stored.get(j - 1).is_some_and(|s| s.t_s > first.t0_s) {
            j -= 1;
        }
        for i in k..self.history.len() {
            let Some(iv) = self.history.get_mut(i) else { break };
            iv.before = b;
            let iv = *iv;
            match iv.step {
                Step::Lost(var) => b = ekf::inflate(&b, var),
                Step::Move(motion) => {
                    let mut done = 0.0;
                    while let Some(s) = self.stored.get(j).copied()
                        && s.t_s < iv.t1_s
                    {
                        let f = ((s.t_s - iv.t0_s) / (iv.t1_s - iv.t0_s)).clamp(0.0, 1.0);
                        if f > done {
                            b = ekf::predict(&b, &motion, (f - done) * motion.twist_s, &self.cfg);
                            done = f;
                        }
                        b = self.refuse(b, j);
                        j += 1;
                    }
                    if done < 1.0 {
                        b = ekf::predict(&b, &motion, (1.0 - done) * motion.twist_s, &self.cfg);
                    }
                }
            }
            let end = self.history.get(i + 1).map_or(f64::INFINITY, |n| n.t0_s);
            while self.stored.get(j).is_some_and(|s| s.t_s <= end) {
                b = self.refuse(b, j);
                j += 1;
            }
        }
        self.belief = b;
    }
}
