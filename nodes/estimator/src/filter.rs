//! The estimator's filter: localization against a known map ([`Fusion`]) or EKF-SLAM
//! ([`Slam`]), behind one set of calls.

use nalgebra::Matrix3;
use omni_protocol::Pose2;

use crate::config::EkfConfig;
use crate::ekf::{Belief, Measurement, Motion};
use crate::fusion::{Fusion, LandmarkCounts};
use crate::slam::Slam;

/// (Boxed: the two differ in size, and the estimator moves.)
#[derive(Debug, Clone)]
pub enum Filter {
    Localize(Box<Fusion>),
    Slam(Box<Slam>),
}

impl Filter {
    pub fn predict(&mut self, t0_s: f64, t1_s: f64, motion: Motion) {
        match self {
            Filter::Localize(f) => f.predict(t0_s, t1_s, motion),
            Filter::Slam(s) => s.predict(t0_s, t1_s, motion),
        }
    }

    pub fn lost(&mut self, t0_s: f64, t1_s: f64) {
        match self {
            Filter::Localize(f) => f.lost(t0_s, t1_s),
            Filter::Slam(s) => s.lost(t0_s, t1_s),
        }
    }

    pub fn reset(&mut self, pose: Pose2, cov: Option<Matrix3<f64>>, at_s: Option<f64>) {
        match self {
            Filter::Localize(f) => f.reset(pose, cov, at_s),
            Filter::Slam(s) => s.reset(pose, cov, at_s),
        }
    }

    /// The robot's pose and covariance now.
    pub fn belief(&self) -> Belief {
        match self {
            Filter::Localize(f) => *f.belief(),
            Filter::Slam(s) => s.robot(),
        }
    }

    pub fn config(&self) -> &EkfConfig {
        match self {
            Filter::Localize(f) => f.config(),
            Filter::Slam(s) => s.config(),
        }
    }

    /// Other numbers from now on, the state kept ([`crate::Estimator::set_ekf`]).
    pub fn set_config(&mut self, cfg: EkfConfig) {
        match self {
            Filter::Localize(f) => f.set_config(cfg),
            Filter::Slam(s) => s.set_config(cfg),
        }
    }

    pub fn on_measurements(&mut self, capture_s: f64, now_s: Option<f64>, ms: &[Measurement]) {
        match self {
            Filter::Localize(f) => f.on_measurements(capture_s, now_s, ms),
            Filter::Slam(s) => s.on_measurements(capture_s, ms),
        }
    }

    pub fn counts(&self) -> LandmarkCounts {
        match self {
            Filter::Localize(f) => f.counts(),
            Filter::Slam(s) => s.counts(),
        }
    }
}
