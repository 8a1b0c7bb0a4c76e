//! From one frame to `sense/landmarks`: detect, refine the corners, solve each tag's pose
//! with its size from the map, and turn it into a planar detection with its uncertainty. The
//! pure core of `omni tags` (no I/O, no clock); the rendered-grid check uses it too.

use std::collections::BTreeSet;

use omni_landmarks::LandmarkMap;
use omni_protocol::{Detection, MAX_DETECTIONS};

use crate::camera::PinholeCamera;
use crate::detect::{DetectorError, DetectorOptions, TagDetector};
use crate::image::GrayImage;
use crate::pose::{PoseError, solve_pose};
use crate::refine::refine_corners;

/// A refined corner's standard deviation, pixels: what the uncertainties below assume (the
/// rendered grid's corners at noise 2 and blur 0.5 px scatter by about this).
pub const CORNER_SIGMA_PX: f64 = 0.05;
/// The least uncertainty a detection claims, whatever the geometry says: the camera's
/// calibration and the tag's placement on the wall are not better than this.
pub const MIN_SIGMA_RANGE_M: f64 = 0.01;
pub const MIN_SIGMA_BEARING_RAD: f64 = 0.25 * std::f64::consts::PI / 180.0;
pub const MIN_SIGMA_YAW_RAD: f64 = std::f64::consts::PI / 180.0;

/// What one frame gave.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sighting {
    /// The map's tags seen, at most [`MAX_DETECTIONS`], nearest first.
    pub detections: Vec<Detection>,
    /// Ids decoded that the map does not have (not used: their size is unknown).
    pub unknown: Vec<u32>,
    /// Tags of the map whose pose could not be solved, and why.
    pub unsolved: Vec<(u32, PoseError)>,
    /// Every tag decoded, with its refined corners, for drawing.
    pub outlines: Vec<crate::draw::Outline>,
}

/// The detector with the camera and the map it needs to measure what it finds.
pub struct TagSight {
    detector: TagDetector,
    camera: PinholeCamera,
    map: LandmarkMap,
}

impl TagSight {
    pub fn new(
        options: DetectorOptions,
        camera: PinholeCamera,
        map: LandmarkMap,
    ) -> Result<Self, DetectorError> {
        Ok(Self { detector: TagDetector::new(options)?, camera, map })
    }

    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    /// Looks at one frame (its size must be the camera's: the caller checks).
    pub fn look(&mut self, image: &GrayImage) -> Sighting {
        let mut out = Sighting::default();
        let mut seen = BTreeSet::new();
        for tag in self.detector.detect(image) {
            let Some(landmark) = self.map.get(tag.id) else {
                out.unknown.push(tag.id);
                let corners_px = tag.corners_px;
                out.outlines.push(crate::draw::Outline { id: tag.id, corners_px, known: false });
                continue;
            };
            // The same id twice in one frame: one is a false decode; neither is trusted.
            if !seen.insert(tag.id) {
                out.detections.retain(|d: &Detection| d.id != tag.id);
                continue;
            }
            let corners = refine_corners(image, &self.camera, &tag.corners_px);
            out.outlines.push(crate::draw::Outline {
                id: tag.id,
                corners_px: corners,
                known: true,
            });
            match solve_pose(&self.camera, landmark.size_m, &corners) {
                Ok(fit) => out.detections.push(self.detection(tag.id, landmark.size_m, &fit.pose)),
                Err(e) => out.unsolved.push((tag.id, e)),
            }
        }
        out.detections.sort_by(|a, b| a.range_m.total_cmp(&b.range_m));
        out.detections.truncate(MAX_DETECTIONS);
        out
    }

    /// The planar measurement of a tag at `pose`, with first-order uncertainties for corners
    /// good to [`CORNER_SIGMA_PX`].
    fn detection(&self, id: u32, size_m: f64, pose: &crate::pose::TagPose) -> Detection {
        let obs = pose.observation();
        let f = (self.camera.fx_px + self.camera.fy_px) / 2.0;
        let r = obs.range_m;
        // The tag's height in the image, pixels; a range is as good as it is across.
        let height_px = f * size_m / r;
        let sigma_range = r * CORNER_SIGMA_PX * std::f64::consts::SQRT_2 / height_px;
        let sigma_bearing = CORNER_SIGMA_PX / f;
        // The yaw rests on how much taller one vertical edge is than the other: 1 rad of yaw
        // makes a difference of height_px * size_m * cos(incidence) / r pixels.
        let incidence =
            omni_mecanum::wrap_angle(obs.bearing_rad + std::f64::consts::PI - obs.yaw_rad).abs();
        let lever = height_px * size_m * incidence.cos().max(0.5) / r;
        let sigma_yaw = CORNER_SIGMA_PX * 2.0 / lever;
        Detection {
            id,
            range_m: r,
            bearing_rad: obs.bearing_rad,
            yaw_rad: obs.yaw_rad,
            sigma_range_m: sigma_range.max(MIN_SIGMA_RANGE_M),
            sigma_bearing_rad: sigma_bearing.max(MIN_SIGMA_BEARING_RAD),
            sigma_yaw_rad: sigma_yaw.max(MIN_SIGMA_YAW_RAD),
        }
    }
}

/// A frame off `sense/image` that the detector cannot look at.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameRefused {
    #[error(transparent)]
    Decode(#[from] omni_protocol::ImageError),
    #[error(
        "a {width} x {height} px frame, but the camera (robot.toml [camera]) is {camera_width} x {camera_height} px"
    )]
    Size { width: u32, height: u32, camera_width: u32, camera_height: u32 },
    #[error("omni.Image: {0}")]
    Pixels(String),
}

/// A frame to look at, when it was exposed and when its camera sent it (the publisher's
/// clock).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub image: GrayImage,
    pub capture_stamp_ns: u64,
    /// `omni.Image`'s header stamp: when the camera process put it (the time from the capture
    /// to this is the camera's: exposure, readout, or the simulator's rendering). A file or a
    /// device read here: the capture stamp.
    pub sent_stamp_ns: u64,
}

/// The grey image of a `sense/image` payload, refused unless it decodes and is the camera's
/// size (the intrinsics are for that size only).
pub fn frame_of(
    encoding: &str,
    payload: &[u8],
    camera: &PinholeCamera,
) -> Result<Frame, FrameRefused> {
    omni_protocol::ImageFrame::check_encoding(encoding)?;
    let frame = omni_protocol::ImageFrame::decode(payload)?;
    camera_sized(frame.width_px, frame.height_px, camera)?;
    let image = GrayImage::from_pixels(frame.width_px, frame.height_px, frame.luma())
        .map_err(|e| FrameRefused::Pixels(e.to_string()))?;
    Ok(Frame {
        image,
        capture_stamp_ns: frame.capture_stamp_ns,
        sent_stamp_ns: frame.header.stamp_ns,
    })
}

/// A frame of an image from a file or a camera driver, refused unless it is the camera's size.
pub fn frame_from(
    image: GrayImage,
    capture_stamp_ns: u64,
    camera: &PinholeCamera,
) -> Result<Frame, FrameRefused> {
    camera_sized(image.width(), image.height(), camera)?;
    Ok(Frame { image, capture_stamp_ns, sent_stamp_ns: capture_stamp_ns })
}

/// The intrinsics hold for the size they were calibrated at only.
fn camera_sized(width: u32, height: u32, camera: &PinholeCamera) -> Result<(), FrameRefused> {
    if (width, height) == (camera.width_px, camera.height_px) {
        return Ok(());
    }
    Err(FrameRefused::Size {
        width,
        height,
        camera_width: camera.width_px,
        camera_height: camera.height_px,
    })
}
