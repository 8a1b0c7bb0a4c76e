//! The measurement model: a landmark seen by the camera from a robot pose.
//!
//! Frames: the robot's body frame (x forward, y left), the camera frame on it (mounted at
//! `CameraMount`: x along the optical axis, y to the left; a planar model, the height does not
//! enter), the world frame. An [`Observation`] is what a tag detector measures in the camera
//! frame: the range to the tag's centre, its bearing (counter-clockwise from the optical axis)
//! and the yaw of the direction the tag faces, relative to the optical axis (a tag facing the
//! camera head-on has a relative yaw of pi).

use nalgebra::{Matrix3, Matrix3x2};
use omni_mecanum::wrap_angle;
use omni_protocol::Pose2;
use serde::{Deserialize, Serialize};

use crate::Landmark;

/// Where the camera sits on the robot, in the body frame (`[camera]` in `robot.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    /// Forward of the robot's centre, metres.
    pub x_m: f64,
    /// Left of the robot's centre, metres.
    pub y_m: f64,
    /// The optical axis, counter-clockwise from the robot's forward axis, radians.
    pub yaw_rad: f64,
}

impl CameraMount {
    /// On the centre, looking forward.
    pub const CENTRE: CameraMount = CameraMount { x_m: 0.0, y_m: 0.0, yaw_rad: 0.0 };

    /// The camera's pose in the world when the robot is at `robot`.
    pub fn world_pose(&self, robot: Pose2) -> Pose2 {
        let (s, c) = robot.theta.sin_cos();
        Pose2::new(
            robot.x + c * self.x_m - s * self.y_m,
            robot.y + s * self.x_m + c * self.y_m,
            robot.theta + self.yaw_rad,
        )
    }
}

/// The mount `[camera]` of `robot.toml` describes (its yaw in degrees there).
impl From<&omni_mecanum::CameraConfig> for CameraMount {
    fn from(c: &omni_mecanum::CameraConfig) -> Self {
        CameraMount { x_m: c.x_m, y_m: c.y_m, yaw_rad: c.yaw_deg.to_radians() }
    }
}

impl Default for CameraMount {
    fn default() -> Self {
        Self::CENTRE
    }
}

/// A landmark in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Metres, > 0.
    pub range_m: f64,
    /// Counter-clockwise from the optical axis, radians in (-pi, pi].
    pub bearing_rad: f64,
    /// The direction the tag faces, relative to the optical axis, radians in (-pi, pi].
    pub yaw_rad: f64,
}

impl Observation {
    /// As a vector (range, bearing, yaw), for the filter.
    pub fn as_array(&self) -> [f64; 3] {
        [self.range_m, self.bearing_rad, self.yaw_rad]
    }
}

/// What the camera on `mount` sees of the landmark at (`x_m`, `y_m`) facing `yaw_rad` when
/// the robot is at `robot`.
pub fn observe(robot: Pose2, mount: CameraMount, landmark: &Landmark) -> Observation {
    let cam = mount.world_pose(robot);
    let (dx, dy) = (landmark.x_m - cam.x, landmark.y_m - cam.y);
    Observation {
        range_m: dx.hypot(dy),
        bearing_rad: wrap_angle(dy.atan2(dx) - cam.theta),
        yaw_rad: wrap_angle(landmark.yaw_rad - cam.theta),
    }
}

/// The Jacobians of [`observe`] (rows: range, bearing, yaw) with respect to the robot pose
/// (x, y, theta) and to the landmark's position (x, y). Undefined at range 0 (returns zeros
/// there rather than NaN: a filter gates such a measurement out on its range first).
pub fn observe_jacobians(
    robot: Pose2,
    mount: CameraMount,
    landmark: &Landmark,
) -> (Matrix3<f64>, Matrix3x2<f64>) {
    let cam = mount.world_pose(robot);
    let (dx, dy) = (landmark.x_m - cam.x, landmark.y_m - cam.y);
    let q = dx * dx + dy * dy;
    if q <= f64::EPSILON {
        return (Matrix3::zeros(), Matrix3x2::zeros());
    }
    let r = q.sqrt();
    // How the camera's position moves with theta (the mount's lever arm).
    let (s, c) = robot.theta.sin_cos();
    let dcx = -s * mount.x_m - c * mount.y_m;
    let dcy = c * mount.x_m - s * mount.y_m;
    // d(range) and d(bearing) with respect to the landmark's position; the camera's is minus.
    let (dr_dl, db_dl) = ([dx / r, dy / r], [-dy / q, dx / q]);
    let h_robot = Matrix3::new(
        -dr_dl[0],
        -dr_dl[1],
        -(dr_dl[0] * dcx + dr_dl[1] * dcy),
        -db_dl[0],
        -db_dl[1],
        -(db_dl[0] * dcx + db_dl[1] * dcy) - 1.0,
        0.0,
        0.0,
        -1.0,
    );
    let h_landmark = Matrix3x2::new(dr_dl[0], dr_dl[1], db_dl[0], db_dl[1], 0.0, 0.0);
    (h_robot, h_landmark)
}

/// Where a landmark is in the world (x, y, facing yaw), from one observation made at `robot`:
/// the inverse of [`observe`], for a landmark seen for the first time.
pub fn landmark_from(robot: Pose2, mount: CameraMount, obs: &Observation) -> (f64, f64, f64) {
    let cam = mount.world_pose(robot);
    let heading = cam.theta + obs.bearing_rad;
    (
        cam.x + obs.range_m * heading.cos(),
        cam.y + obs.range_m * heading.sin(),
        wrap_angle(cam.theta + obs.yaw_rad),
    )
}

/// The angle between the direction a landmark faces and the direction from it to the camera
/// (0: seen head-on; beyond 90 deg the camera is behind the tag), radians in [0, pi].
pub fn incidence_rad(robot: Pose2, mount: CameraMount, landmark: &Landmark) -> f64 {
    let cam = mount.world_pose(robot);
    let to_camera = (cam.y - landmark.y_m).atan2(cam.x - landmark.x_m);
    wrap_angle(to_camera - landmark.yaw_rad).abs()
}

/// The Jacobians of [`landmark_from`] (rows: x, y, yaw of the landmark) with respect to the
/// robot pose (x, y, theta) and to the observation (range, bearing, yaw): how a landmark seen
/// for the first time inherits the robot's uncertainty and the detection's (EKF-SLAM).
pub fn landmark_from_jacobians(
    robot: Pose2,
    mount: CameraMount,
    obs: &Observation,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let cam = mount.world_pose(robot);
    let (sp, cp) = (cam.theta + obs.bearing_rad).sin_cos();
    let (s, c) = robot.theta.sin_cos();
    let dcx = -s * mount.x_m - c * mount.y_m;
    let dcy = c * mount.x_m - s * mount.y_m;
    let r = obs.range_m;
    let g_robot = Matrix3::new(1.0, 0.0, dcx - r * sp, 0.0, 1.0, dcy + r * cp, 0.0, 0.0, 1.0);
    let g_obs = Matrix3::new(cp, -r * sp, 0.0, sp, r * cp, 0.0, 0.0, 0.0, 1.0);
    (g_robot, g_obs)
}
