//! The estimator's EKF side: its numbers, the landmark map, detections fused, their counts.

use omni_landmarks::{CameraMount, LandmarkMap};
use omni_protocol::PoseEstimate;

use crate::{EkfConfig, Estimator, Fusion, LandmarkCounts, Measurement};

impl Estimator {
    /// The EKF's numbers (a validated [`EkfConfig`]); call before any sample (it starts the
    /// filter again at the current pose, landmarks kept).
    pub fn with_ekf(mut self, cfg: EkfConfig) -> Self {
        self.fusion = self.fusion.reconfigured(cfg);
        self
    }

    /// Localizes against `map` (landmarks of known pose), seen by the camera on `mount`.
    pub fn with_landmarks(mut self, map: &LandmarkMap, mount: CameraMount) -> Self {
        self.fusion = self.fusion.with_landmarks(map, mount);
        self
    }

    /// Detections captured at `capture_s` (seconds on the wheel states' clock): each of a
    /// landmark in the map is fused at the state it was captured at, the motion since
    /// re-applied ([`fusion`]). Returns the newest estimate.
    pub fn on_landmarks(&mut self, capture_s: f64, measurements: &[Measurement]) -> PoseEstimate {
        self.fusion.on_measurements(capture_s, self.stamp_s, measurements);
        self.estimate()
    }

    /// What detections came to: used, rejected by the gate, unknown ids, too late.
    pub fn landmark_counts(&self) -> LandmarkCounts {
        self.fusion.counts()
    }

    /// The EKF (its belief, config, counts).
    pub fn fusion(&self) -> &Fusion {
        &self.fusion
    }
}
