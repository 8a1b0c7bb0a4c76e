//! The simulated camera: which landmarks of the map the robot's camera sees from the true pose,
//! with the noise, dropouts, wrong ids, rate and latency of a real tag detector
//! (`[camera]` of the plant file, [`PlantCamera`]). Pure and seeded: time in, frames out.
//!
//! A landmark is detected when it is inside the field of view (|bearing| <= fov / 2), between
//! `min_range_m` and `max_range_m` (inclusive), and faces the camera (incidence below
//! `max_incidence_deg`). The geometry is `omni_landmarks`' measurement model, the one the
//! estimator inverts.

use std::collections::VecDeque;

use omni_landmarks::{CameraMount, Landmark, LandmarkMap, Observation, incidence_rad, observe};
use omni_mecanum::config::Invalid;
use omni_mecanum::{RobotConfig, wrap_angle};
use omni_protocol::{Detection, MAX_DETECTIONS, Pose2};
use serde::{Deserialize, Serialize};

use crate::{PlantConfig, Rng};

/// `[camera]` of a plant file: how the simulated camera and its detector behave. Absent keys
/// take the defaults below (those of a plausible AprilTag pipeline on the RB5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantCamera {
    /// Images per second (10).
    pub rate_hz: f64,
    /// From the capture of an image to its detections being delivered, seconds (0.1).
    pub latency_s: f64,
    /// Nearer than this a tag is not detected (it overfills the image), metres (0.15).
    pub min_range_m: f64,
    /// Farther than this a tag is too small to decode, metres (2.5).
    pub max_range_m: f64,
    /// A tag seen at this angle or more from its face is not detected, degrees (70).
    pub max_incidence_deg: f64,
    /// The range noise's standard deviation: this (0.01 m) ...
    pub range_sigma_m: f64,
    /// ... plus this fraction of the range (0.02).
    pub range_sigma_rel: f64,
    /// The bearing noise's standard deviation, degrees (1).
    pub bearing_sigma_deg: f64,
    /// The relative yaw's noise, degrees (2).
    pub yaw_sigma_deg: f64,
    /// The probability that a visible tag is missed in a frame (0.05).
    pub dropout: f64,
    /// The probability that a detection carries another landmark's id (0).
    pub outlier: f64,
    /// `[camera.render]`: how frames are drawn when the simulator renders them
    /// (`--camera rendered`) instead of modelling a detector: background, levels, exposure,
    /// blur and noise ([`omni_tags::RenderOptions`]; the noise, dropout and latency above
    /// are then the real detector's own).
    pub render: omni_tags::RenderOptions,
}

impl Default for PlantCamera {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            latency_s: 0.1,
            min_range_m: 0.15,
            max_range_m: 2.5,
            max_incidence_deg: 70.0,
            range_sigma_m: 0.01,
            range_sigma_rel: 0.02,
            bearing_sigma_deg: 1.0,
            yaw_sigma_deg: 2.0,
            dropout: 0.05,
            outlier: 0.0,
            render: omni_tags::RenderOptions::DEFAULT,
        }
    }
}

impl PlantCamera {
    /// No noise, no dropouts, no wrong ids; the default rate, ranges and latency.
    pub const PERFECT: PlantCamera = PlantCamera {
        rate_hz: 10.0,
        latency_s: 0.1,
        min_range_m: 0.15,
        max_range_m: 2.5,
        max_incidence_deg: 70.0,
        range_sigma_m: 0.0,
        range_sigma_rel: 0.0,
        bearing_sigma_deg: 0.0,
        yaw_sigma_deg: 0.0,
        dropout: 0.0,
        outlier: 0.0,
        render: omni_tags::RenderOptions::DEFAULT,
    };

    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        let within = |key: &str, v: f64, ok: bool, what: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(Invalid::new(format!("camera.{key}"), format!("must be {what}, got {v}")))
            }
        };
        let c = self;
        within("rate_hz", c.rate_hz, c.rate_hz > 0.0 && c.rate_hz <= 1000.0, "0 < rate <= 1000")?;
        within(
            "latency_s",
            c.latency_s,
            (0.0..10.0).contains(&c.latency_s),
            "0 <= latency < 10 s",
        )?;
        within("min_range_m", c.min_range_m, c.min_range_m >= 0.0, ">= 0")?;
        within(
            "max_range_m",
            c.max_range_m,
            c.max_range_m > c.min_range_m,
            "greater than min_range_m",
        )?;
        let incidence = c.max_incidence_deg;
        within(
            "max_incidence_deg",
            incidence,
            incidence > 0.0 && incidence <= 90.0,
            "0 < it <= 90",
        )?;
        for (key, v) in [
            ("range_sigma_m", c.range_sigma_m),
            ("range_sigma_rel", c.range_sigma_rel),
            ("bearing_sigma_deg", c.bearing_sigma_deg),
            ("yaw_sigma_deg", c.yaw_sigma_deg),
        ] {
            within(key, v, v >= 0.0, ">= 0")?;
        }
        for (key, p) in [("dropout", c.dropout), ("outlier", c.outlier)] {
            within(key, p, (0.0..=1.0).contains(&p), "a probability 0..=1")?;
        }
        c.render.validate().map_err(|e| Invalid::new("camera.render", e))
    }
}

/// A camera's frame clock: when images are taken, at `rate_hz`. The simulated detector's
/// camera and the rendered camera keep time by it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameClock {
    rate_hz: f64,
    /// The time of a capture on schedule and how many periods after it the next one is due;
    /// `None` until the first capture, which is at once.
    schedule: Option<(f64, u64)>,
}

impl FrameClock {
    pub fn new(rate_hz: f64) -> Self {
        Self { rate_hz, schedule: None }
    }

    /// Whether an image is taken at `t_s` (the first call always, then every 1 / `rate_hz`).
    pub fn tick(&mut self, t_s: f64) -> bool {
        if self.next_s().is_some_and(|next| t_s < next - EPS_S) {
            return false;
        }
        // On schedule (counted from its origin, so rounding does not add up over a long run),
        // like a camera's frame clock; a tick more than half a period late starts the schedule
        // again from now, so two images are never closer than half a period (no catch-up burst
        // after a stall).
        let half_period_s = 0.5 / self.rate_hz;
        self.schedule = match (self.schedule, self.next_s()) {
            (Some((origin_s, n)), Some(next)) if t_s - next <= half_period_s => {
                Some((origin_s, n + 1))
            }
            _ => Some((t_s, 1)),
        };
        true
    }

    /// When the next image is due; `None` before the first (due at once).
    pub fn next_s(&self) -> Option<f64> {
        self.schedule.map(|(origin_s, n)| origin_s + n as f64 / self.rate_hz)
    }
}

/// One image's detections, with when it was taken.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// When the image was taken, seconds on the caller's clock (the truth it was taken from).
    pub capture_s: f64,
    /// Each with the standard deviations its noise was drawn with.
    pub detections: Vec<Detection>,
}

/// Detection lists kept for reuse at most (and frames in flight made room for).
const SPARE_MAX: usize = 16;

/// Slack on the schedule, seconds: a tick that lands a rounding error short of a capture or a
/// delivery still takes it (steps of 0.02 s add up to 0.1 only approximately).
const EPS_S: f64 = 1e-9;

/// What the camera can see at all: where it is and the detector's limits.
#[derive(Debug, Clone, Copy)]
struct Field {
    mount: CameraMount,
    half_fov_rad: f64,
    max_incidence_rad: f64,
    min_range_m: f64,
    max_range_m: f64,
}

impl Field {
    fn sees(&self, robot: Pose2, landmark: &Landmark) -> Option<Observation> {
        let obs = observe(robot, self.mount, landmark);
        let visible = (self.min_range_m..=self.max_range_m).contains(&obs.range_m)
            && obs.bearing_rad.abs() <= self.half_fov_rad
            && incidence_rad(robot, self.mount, landmark) < self.max_incidence_rad;
        visible.then_some(obs)
    }
}

/// The simulated camera and detector (see the module doc).
#[derive(Debug, Clone)]
pub struct SimCamera {
    landmarks: Vec<Landmark>,
    field: Field,
    config: PlantCamera,
    rng: Rng,
    clock: FrameClock,
    /// Captured, not yet delivered, oldest first.
    pending: VecDeque<Frame>,
    /// Lists handed back ([`SimCamera::recycle`]), so a long run allocates nothing per frame.
    spare: Vec<Vec<Detection>>,
}

impl SimCamera {
    /// Mixed into the plant's seed, so the camera's draws are a stream of their own: adding a
    /// camera changes nothing of the wheels' noise.
    pub const SEED_SALT: u64 = 0xCA3E_7A00_5EED_0001;

    /// A camera on `mount` with a field of view of `fov_rad`, seeing `map`, behaving as
    /// `config`, its noise seeded with `seed`.
    pub fn new(
        map: &LandmarkMap,
        mount: CameraMount,
        fov_rad: f64,
        config: PlantCamera,
        seed: u64,
    ) -> Self {
        // Every list a run has in flight at once (the frames waiting out the latency, and the
        // one being delivered), made now: a tick allocates nothing, not even at the start.
        let in_flight = ((config.latency_s * config.rate_hz).ceil() as usize + 2).min(SPARE_MAX);
        let spare = (0..in_flight).map(|_| Vec::with_capacity(MAX_DETECTIONS)).collect();
        Self {
            landmarks: map.landmarks().collect(),
            field: Field {
                mount,
                half_fov_rad: fov_rad / 2.0,
                max_incidence_rad: config.max_incidence_deg.to_radians(),
                min_range_m: config.min_range_m,
                max_range_m: config.max_range_m,
            },
            config,
            rng: Rng::new(seed ^ Self::SEED_SALT),
            clock: FrameClock::new(config.rate_hz),
            pending: VecDeque::with_capacity(SPARE_MAX),
            spare,
        }
    }

    /// The camera of `robot.toml`'s `[camera]` (absent: on the centre looking forward, 70 deg)
    /// with the plant file's `[camera]` (absent: [`PlantCamera::default`]) and the plant's seed.
    pub fn for_robot(robot: &RobotConfig, plant: &PlantConfig, map: &LandmarkMap) -> Self {
        let c = robot.camera.unwrap_or_default();
        let (mount, fov_rad) = (CameraMount::from(&c), c.fov_rad());
        Self::new(map, mount, fov_rad, plant.camera.unwrap_or_default(), plant.seed)
    }

    pub fn config(&self) -> &PlantCamera {
        &self.config
    }

    pub fn mount(&self) -> CameraMount {
        self.field.mount
    }

    /// The field of view, radians.
    pub fn fov_rad(&self) -> f64 {
        2.0 * self.field.half_fov_rad
    }

    /// The landmarks of the map, in its order.
    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }

    /// What the camera sees of `landmark` from `robot`, noise-free, if it is detectable at all
    /// (field of view, range, incidence).
    pub fn sees(&self, robot: Pose2, landmark: &Landmark) -> Option<Observation> {
        self.field.sees(robot, landmark)
    }

    /// Every landmark detectable from `robot`, noise-free.
    pub fn visible(&self, robot: Pose2) -> impl Iterator<Item = (&Landmark, Observation)> + '_ {
        self.landmarks.iter().filter_map(move |l| self.sees(robot, l).map(|o| (l, o)))
    }

    /// Takes an image at `t_s` from the true pose `truth` if one is due (the first call always,
    /// then every 1 / `rate_hz`); whether it did. Its frame is delivered by [`SimCamera::due`].
    pub fn capture(&mut self, t_s: f64, truth: Pose2) -> bool {
        if !self.clock.tick(t_s) {
            return false;
        }
        let mut detections = self.spare.pop().unwrap_or_default();
        detections.clear();
        self.model(truth, &mut detections);
        self.pending.push_back(Frame { capture_s: t_s, detections });
        true
    }

    /// [`SimCamera::capture`], but what the image shows is `see`'s to say (the rendered camera:
    /// the pixels through the real detector); the frame clock and the latency are the camera's.
    pub fn capture_seen(&mut self, t_s: f64, see: impl FnOnce(&mut Vec<Detection>)) -> bool {
        if !self.clock.tick(t_s) {
            return false;
        }
        let mut detections = self.spare.pop().unwrap_or_default();
        detections.clear();
        see(&mut detections);
        detections.truncate(MAX_DETECTIONS);
        self.pending.push_back(Frame { capture_s: t_s, detections });
        true
    }

    /// The model's detections from the true pose `truth`, with their noise, dropouts and
    /// outliers.
    fn model(&mut self, truth: Pose2, detections: &mut Vec<Detection>) {
        let Self { landmarks, field, config: c, rng, .. } = self;
        for (i, landmark) in landmarks.iter().enumerate() {
            if detections.len() == MAX_DETECTIONS {
                break; // all one message may carry (a real detector's frame has a limit too)
            }
            let Some(obs) = field.sees(truth, landmark) else {
                continue;
            };
            if c.dropout > 0.0 && rng.uniform() < c.dropout {
                continue;
            }
            let sigma = [
                c.range_sigma_m + c.range_sigma_rel * obs.range_m,
                c.bearing_sigma_deg.to_radians(),
                c.yaw_sigma_deg.to_radians(),
            ];
            // Angles wrapped only when noise moved them: without noise, the model's exact values.
            let mut noisy = |v: f64, s: f64, wrap: fn(f64) -> f64| {
                if s > 0.0 { wrap(v + s * rng.normal()) } else { v }
            };
            // A range is positive (a draw 30 sigma short would not be).
            let range_m = noisy(obs.range_m, sigma[0], |r| r.max(1e-6));
            let bearing_rad = noisy(obs.bearing_rad, sigma[1], wrap_angle);
            let yaw_rad = noisy(obs.yaw_rad, sigma[2], wrap_angle);
            let mut id = landmark.id;
            if c.outlier > 0.0 && landmarks.len() > 1 && rng.uniform() < c.outlier {
                // Another landmark's id, each of the others equally likely.
                let k = (rng.next_u64() % (landmarks.len() as u64 - 1)) as usize;
                id = landmarks[if k < i { k } else { k + 1 }].id;
            }
            detections.push(Detection {
                id,
                range_m,
                bearing_rad,
                yaw_rad,
                sigma_range_m: sigma[0],
                sigma_bearing_rad: sigma[1],
                sigma_yaw_rad: sigma[2],
            });
        }
    }

    /// The oldest frame whose latency has passed at `now_s`, if any (call until `None`).
    pub fn due(&mut self, now_s: f64) -> Option<Frame> {
        let ready = self
            .pending
            .front()
            .is_some_and(|f| f.capture_s + self.config.latency_s <= now_s + EPS_S);
        if ready { self.pending.pop_front() } else { None }
    }

    /// [`SimCamera::capture`] then [`SimCamera::due`]: the frame delivered at `now_s`, if any.
    pub fn step(&mut self, now_s: f64, truth: Pose2) -> Option<Frame> {
        self.capture(now_s, truth);
        self.due(now_s)
    }

    /// Hands a delivered frame's list back for reuse.
    pub fn recycle(&mut self, frame: Frame) {
        if self.spare.len() < SPARE_MAX {
            self.spare.push(frame.detections);
        }
    }

    /// When something next happens: the next capture or the next delivery, whichever is first
    /// (`None` before the first capture: it is due at once). A real-time shell sleeps until then.
    pub fn next_event_s(&self) -> Option<f64> {
        let delivery = self.pending.front().map(|f| f.capture_s + self.config.latency_s);
        match (self.clock.next_s(), delivery) {
            (Some(c), Some(d)) => Some(c.min(d)),
            (c, d) => c.or(d),
        }
    }
}
