//! `omni-tags`: seeing the tags, from pixels to the planar measurements the estimator takes.
//!
//! * [`family`]: the tag families, and tag36h11's bitmaps from its own codes.
//! * [`camera`] (`omni_mecanum::camera`): the pinhole camera with lens distortion.
//! * [`render`]: the frame a camera sees of a map from a pose, pixel for pixel (the simulator's
//!   rendered camera, and the detector's tests).
//! * [`detect`]: the AprilTag 3 reference detector: ids and corners.
//! * [`refine`]: sub-pixel corners from the black square's edges.
//! * [`pose`]: a tag's pose from its corners (level camera, upright tags), and back to
//!   `omni_landmarks::Observation`.
//! * [`sight`]: one frame to the detections `sense/landmarks` carries: detect, refine, solve,
//!   with each measurement's uncertainty (the core of `omni tags`).
//! * [`draw`]: a frame with the tags found outlined and numbered (`omni tags --draw`).
//! * [`grid`]: the detector checked on a grid of rendered frames against where each tag was.
//! * [`mailbox`]: the newest frame wins, between a camera and the detector's thread.
//! * [`image`]: 8-bit grey images and their files (PNG, PGM).

/// The camera model lives with `robot.toml`, which configures it.
pub use omni_mecanum::camera;
pub mod bench;
pub mod detect;
pub mod draw;
pub mod family;
pub mod grid;
pub mod image;
pub mod latency;
pub mod mailbox;
pub mod pose;
pub mod refine;
pub mod render;
pub mod sight;
mod tag36h11;

pub use camera::PinholeCamera;
pub use detect::{DetectorError, DetectorOptions, TagCorners, TagDetector};
pub use family::{TagBitmap, TagFamily};
pub use image::GrayImage;
pub use pose::{PoseFit, TagPose, solve_pose};
pub use refine::refine_corners;
pub use render::{DrawnTag, RenderOptions, RenderedFrame, render};
pub use sight::{Sighting, TagSight};
