//! The rendered camera: instead of the detections a model of a detector would give, the
//! frames a real camera would, pixel for pixel (`omni_tags::render`: the map's tags through
//! robot.toml's intrinsics from the true pose, with the plant file's noise, blur and
//! exposure), for `omni tags` to look at on `sense/image`. So the whole chain simulator ->
//! `sense/image` -> `omni tags` -> `sense/landmarks` -> estimator runs as it does on the robot.

use omni_landmarks::{CameraMount, LandmarkMap};
use omni_mecanum::RobotConfig;
use omni_protocol::{Header, ImageFrame, PixelFormat, Pose2};
use omni_tags::{PinholeCamera, RenderOptions, RenderedFrame, render};

use crate::camera::FrameClock;
use crate::{PlantConfig, Rng, SimCamera};

/// What a rendered frame is made from; its own noise stream.
#[derive(Debug, Clone)]
pub struct Renderer {
    camera: PinholeCamera,
    mount: CameraMount,
    map: LandmarkMap,
    options: RenderOptions,
    rng: Rng,
    seq: u64,
}

impl Renderer {
    /// Mixed into the plant's seed: the pixels' noise is a stream of its own.
    pub const SEED_SALT: u64 = 0x9E4D_E7ED_CA3E_0002;

    /// The camera of `robot.toml`'s `[camera]` (its intrinsics; absent: the centre, an ideal
    /// 640 x 480 pinhole of 70 deg) with the plant file's `[camera.render]`, and its frame
    /// clock at the plant camera's rate.
    pub fn for_robot(
        robot: &RobotConfig,
        plant: &PlantConfig,
        map: &LandmarkMap,
    ) -> (Self, FrameClock) {
        let c = robot.camera.unwrap_or_default();
        let (mount, camera) = (CameraMount::from(&c), c.pinhole());
        let config = plant.camera.unwrap_or_default();
        let renderer = Self {
            camera,
            mount,
            map: map.clone(),
            options: config.render,
            rng: Rng::new(plant.seed ^ Self::SEED_SALT ^ SimCamera::SEED_SALT),
            seq: 0,
        };
        (renderer, FrameClock::new(config.rate_hz))
    }

    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    /// What the camera sees from the true pose `truth`: the image and the tags drawn in it.
    pub fn image(&mut self, truth: Pose2) -> RenderedFrame {
        let Self { camera, mount, map, options, rng, .. } = self;
        render(camera, *mount, truth, map, options, &mut || rng.normal())
    }

    /// The frame taken from the true pose `truth` at `capture_stamp_ns`, ready to publish
    /// (its header stamped by `publish_stamp_ns`, read once it is rendered), and the ids of the
    /// tags drawn wholly inside it.
    pub fn frame(
        &mut self,
        truth: Pose2,
        capture_stamp_ns: u64,
        publish_stamp_ns: impl FnOnce() -> u64,
    ) -> (ImageFrame, Vec<u32>) {
        let rendered = self.image(truth);
        let frame = ImageFrame {
            header: Header::new(self.seq, publish_stamp_ns()),
            capture_stamp_ns,
            width_px: self.camera.width_px,
            height_px: self.camera.height_px,
            format: PixelFormat::Gray8,
            pixels: rendered.image.into_pixels(),
        };
        self.seq += 1;
        (frame, rendered.tags.iter().map(|t| t.id).collect())
    }
}
