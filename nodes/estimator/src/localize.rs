//! The estimator's EKF side: its numbers, the mode (localization against a map, or SLAM),
//! detections fused, their counts.

use omni_landmarks::{CameraMount, LandmarkMap};
use omni_protocol::PoseEstimate;

use crate::filter::Filter;
use crate::{
    EkfConfig, Estimator, FilterConfig, Fusion, LandmarkCounts, Measurement, Slam, SlamConfig,
};

impl Estimator {
    /// The EKF's numbers (a validated [`EkfConfig`]); call before any sample (it starts the
    /// filter again at the current pose, the mode and landmarks kept).
    pub fn with_ekf(mut self, cfg: EkfConfig) -> Self {
        self.filter = match self.filter {
            Filter::Localize(f) => Filter::Localize(Box::new(f.reconfigured(cfg))),
            Filter::Slam(s) => {
                let pose = s.robot().mean;
                Filter::Slam(Box::new(Slam::new(cfg, s.slam_config(), s.mount(), pose)))
            }
        };
        self
    }

    /// The numbers it runs with, as a `configs/estimator/*.toml` has them (SLAM's defaults
    /// when not mapping).
    pub fn filter_config(&self) -> FilterConfig {
        let slam = match &self.filter {
            Filter::Slam(s) => s.slam_config(),
            Filter::Localize(_) => SlamConfig::default(),
        };
        FilterConfig { ekf: *self.filter.config(), slam }
    }

    /// New EKF numbers (validated) from the next sample on, set at runtime: unlike
    /// [`Estimator::with_ekf`], the belief, the history and SLAM's map are kept. The buffer
    /// sizes are read-only ([`FilterConfig::read_only`]): this keeps the buffers as they are.
    pub fn set_ekf(&mut self, cfg: EkfConfig) {
        self.filter.set_config(cfg);
    }

    /// Localizes against `map` (landmarks of known pose), seen by the camera on `mount`.
    pub fn with_landmarks(mut self, map: &LandmarkMap, mount: CameraMount) -> Self {
        self.filter = match self.filter {
            Filter::Localize(f) => Filter::Localize(Box::new(f.with_landmarks(map, mount))),
            Filter::Slam(s) => {
                let fusion = Fusion::new(*s.config(), s.robot().mean);
                Filter::Localize(Box::new(fusion.with_landmarks(map, mount)))
            }
        };
        self
    }

    /// EKF-SLAM instead: no map at the start, each landmark mapped as it is first seen by the
    /// camera on `mount` ([`Slam`]); call before any sample.
    pub fn with_slam(mut self, slam: SlamConfig, mount: CameraMount) -> Self {
        let (cfg, pose) = (*self.filter.config(), self.filter.belief().mean);
        self.filter = Filter::Slam(Box::new(Slam::new(cfg, slam, mount, pose)));
        self
    }

    /// Detections captured at `capture_s` (seconds on the wheel states' clock), fused at the
    /// state they were captured at, the motion since re-applied (localization: [`Fusion`],
    /// within its history; SLAM: within its lag). Returns the newest estimate.
    pub fn on_landmarks(&mut self, capture_s: f64, measurements: &[Measurement]) -> PoseEstimate {
        self.filter.on_measurements(capture_s, self.stamp_s, measurements);
        self.estimate()
    }

    /// Whether detections mean anything to it: a map to localize against, or SLAM.
    pub fn uses_landmarks(&self) -> bool {
        match &self.filter {
            Filter::Localize(f) => f.has_landmarks(),
            Filter::Slam(_) => true,
        }
    }

    /// What detections came to: used, rejected by the gate, unknown ids (SLAM: waiting for
    /// confirmation), too late.
    pub fn landmark_counts(&self) -> LandmarkCounts {
        self.filter.counts()
    }

    /// The localization filter (its belief, config, counts), unless in SLAM mode.
    pub fn fusion(&self) -> Option<&Fusion> {
        match &self.filter {
            Filter::Localize(f) => Some(f),
            Filter::Slam(_) => None,
        }
    }

    /// The SLAM filter (its map), in SLAM mode; [`Slam::flush`] it before writing the map.
    pub fn slam_mut(&mut self) -> Option<&mut Slam> {
        match &mut self.filter {
            Filter::Slam(s) => Some(s),
            Filter::Localize(_) => None,
        }
    }
}
