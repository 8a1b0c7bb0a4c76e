//! `omni-landmarks`: what a camera sees of tags on the walls, as pure math.
//!
//! * [`map`]: `configs/maps/*.toml`, the landmarks (id, pose, size), loaded and validated.
//! * [`model`]: the measurement model: the range, bearing and relative yaw of a landmark as
//!   the camera (mounted on the robot at [`CameraMount`]) sees it from a robot pose, their
//!   Jacobians, and the inverse (where a landmark is, from one observation). The simulated
//!   camera and the EKF both use it: one law.

pub mod map;
pub mod model;

pub use map::{Landmark, LandmarkMap};
pub use model::{
    CameraMount, Observation, incidence_rad, landmark_from, landmark_from_jacobians, observe,
    observe_jacobians,
};
