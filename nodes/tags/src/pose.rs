//! A tag's pose in the camera frame, and how it is found from the four corners a detector
//! gives.
//!
//! The map is planar: tags hang upright on walls, the camera looks level. So a tag's pose in
//! the camera frame has four degrees of freedom, its centre (x, y, z) and its yaw about the
//! camera's vertical axis, and that is what is solved for: four unknowns from eight corner
//! coordinates, with none of the planar-pose ambiguity a free 6-DoF solve has on small, far
//! tags. The yaw is the measurement model's (`omni_landmarks::Observation::yaw_rad`): the
//! direction the tag faces relative to the optical axis, pi when head-on.

use nalgebra::{Matrix4, Vector3, Vector4};
use omni_landmarks::Observation;
use omni_mecanum::wrap_angle;

use crate::camera::PinholeCamera;

/// A tag as the camera sees it: its centre in the camera frame (x right, y down, z along the
/// axis), metres, and the direction it faces relative to the optical axis, radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagPose {
    pub centre_m: Vector3<f64>,
    pub yaw_rad: f64,
}

impl TagPose {
    /// The pose of a tag seen as `obs` whose centre is `below_m` under the optical axis.
    pub fn from_observation(obs: &Observation, below_m: f64) -> Self {
        let (s, c) = obs.bearing_rad.sin_cos();
        // Camera frame: x right = -left, z forward.
        TagPose {
            centre_m: Vector3::new(-obs.range_m * s, below_m, obs.range_m * c),
            yaw_rad: obs.yaw_rad,
        }
    }

    /// The planar measurement: range and bearing of the centre in the level plane, and the yaw.
    pub fn observation(&self) -> Observation {
        let (forward, left) = (self.centre_m.z, -self.centre_m.x);
        Observation {
            range_m: forward.hypot(left),
            bearing_rad: left.atan2(forward),
            yaw_rad: wrap_angle(self.yaw_rad),
        }
    }

    /// The tag's "right" as printed (its columns' direction), in the camera frame.
    pub fn right(&self) -> Vector3<f64> {
        let (s, c) = self.yaw_rad.sin_cos();
        Vector3::new(-c, 0.0, -s)
    }

    /// The tag's "down" as printed (its rows' direction): the camera's down, both being level.
    pub fn down(&self) -> Vector3<f64> {
        Vector3::new(0.0, 1.0, 0.0)
    }

    /// The direction the tag's face points, in the camera frame.
    pub fn normal(&self) -> Vector3<f64> {
        let (s, c) = self.yaw_rad.sin_cos();
        Vector3::new(-s, 0.0, c)
    }

    /// The point `right_m` to the right of the centre and `down_m` below it, on the tag.
    pub fn point(&self, right_m: f64, down_m: f64) -> Vector3<f64> {
        self.centre_m + self.right() * right_m + self.down() * down_m
    }

    /// The tag faces the camera (the camera is in front of its face).
    pub fn faces_camera(&self) -> bool {
        self.normal().dot(&self.centre_m) < 0.0
    }

    /// The black square's corners, in the detector's order: counter-clockwise in the image from
    /// the bottom left (AprilTag's `det->p`), for a tag whose black square is `size_m` across.
    pub fn corners(&self, size_m: f64) -> [Vector3<f64>; 4] {
        let h = size_m / 2.0;
        CORNER_SIGNS.map(|(a, b)| self.point(a * h, b * h))
    }
}

/// (right, down) of each corner, in units of half the black square.
const CORNER_SIGNS: [(f64, f64); 4] = [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)];

/// A tag's pose found from its corners, and how well it explains them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseFit {
    pub pose: TagPose,
    /// The corners' root-mean-square distance from where the pose projects them, pixels.
    pub reprojection_rms_px: f64,
}

/// Why no pose could be found from a tag's corners.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("the tag's corners are degenerate (an edge shorter than a pixel or inverted)")]
    Degenerate,
    #[error("the pose did not converge (reprojection error {0:.2} px)")]
    NoFit(f64),
}

/// The pose of a tag whose black square is `size_m` across from its four corners in pixels,
/// in the detector's order (see [`TagPose::corners`]).
pub fn solve_pose(
    camera: &PinholeCamera,
    size_m: f64,
    corners_px: &[[f64; 2]; 4],
) -> Result<PoseFit, PoseError> {
    let rays = corners_px.map(|uv| camera.ray(uv));
    // Closed form for a level camera: each vertical edge is `size_m` tall at its own depth.
    let edge = |top: (f64, f64), bottom: (f64, f64)| -> Option<Vector3<f64>> {
        let span = bottom.1 - top.1;
        if !(span.is_finite() && span > 1e-6) {
            return None;
        }
        let z = size_m / span;
        let x = (top.0 + bottom.0) / 2.0 * z;
        let y = (top.1 + bottom.1) / 2.0 * z;
        Some(Vector3::new(x, y, z))
    };
    let (Some(left), Some(right)) = (edge(rays[3], rays[0]), edge(rays[2], rays[1])) else {
        return Err(PoseError::Degenerate);
    };
    let across = right - left;
    if across.norm() < 1e-6 {
        return Err(PoseError::Degenerate);
    }
    let centre = (left + right) / 2.0;
    let mut x = Vector4::new(centre.x, centre.y, centre.z, (-across.z).atan2(-across.x));

    // Gauss-Newton on the eight normalized-coordinate residuals, numerical Jacobian.
    let residuals = |x: &Vector4<f64>| -> Option<[f64; 8]> {
        let pose = TagPose { centre_m: Vector3::new(x[0], x[1], x[2]), yaw_rad: x[3] };
        let mut r = [0.0; 8];
        for (i, p) in pose.corners(size_m).iter().enumerate() {
            if p.z <= 1e-6 {
                return None;
            }
            r[2 * i] = p.x / p.z - rays[i].0;
            r[2 * i + 1] = p.y / p.z - rays[i].1;
        }
        Some(r)
    };
    let cost = |r: &[f64; 8]| r.iter().map(|v| v * v).sum::<f64>();
    let mut r = residuals(&x).ok_or(PoseError::Degenerate)?;
    for _ in 0..20 {
        let mut jtj = Matrix4::zeros();
        let mut jtr = Vector4::zeros();
        let mut cols = [[0.0; 8]; 4];
        for (k, col) in cols.iter_mut().enumerate() {
            let h = if k == 3 { 1e-6 } else { 1e-7 * x[2].abs().max(0.1) };
            let mut xp = x;
            xp[k] += h;
            let rp = residuals(&xp).ok_or(PoseError::Degenerate)?;
            for i in 0..8 {
                col[i] = (rp[i] - r[i]) / h;
            }
        }
        for a in 0..4 {
            for b in 0..4 {
                jtj[(a, b)] = (0..8).map(|i| cols[a][i] * cols[b][i]).sum();
            }
            jtr[a] = (0..8).map(|i| cols[a][i] * r[i]).sum();
        }
        let Some(step) = jtj.try_inverse().map(|inv| inv * jtr) else { break };
        let next = x - step;
        match residuals(&next) {
            Some(rn) if cost(&rn) <= cost(&r) => {
                let done = step.norm() < 1e-12;
                (x, r) = (next, rn);
                if done {
                    break;
                }
            }
            _ => break,
        }
    }
    let pose = TagPose { centre_m: Vector3::new(x[0], x[1], x[2]), yaw_rad: wrap_angle(x[3]) };
    // The residuals are in normalized coordinates: back to pixels for the figure of merit.
    let f = (camera.fx_px + camera.fy_px) / 2.0;
    let rms_px = (cost(&r) / 4.0).sqrt() * f;
    if !(rms_px.is_finite() && rms_px < 5.0) {
        return Err(PoseError::NoFit(rms_px));
    }
    Ok(PoseFit { pose, reprojection_rms_px: rms_px })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> PinholeCamera {
        PinholeCamera { k1: -0.2, k2: 0.05, ..PinholeCamera::ideal(640, 480, 70f64.to_radians()) }
    }

    #[test]
    fn an_observation_and_its_pose_agree() {
        let obs = Observation { range_m: 1.3, bearing_rad: 0.3, yaw_rad: 2.8 };
        let pose = TagPose::from_observation(&obs, 0.02);
        let back = pose.observation();
        assert!((back.range_m - 1.3).abs() < 1e-12 && (back.bearing_rad - 0.3).abs() < 1e-12);
        assert!((back.yaw_rad - 2.8).abs() < 1e-12);
        assert!(pose.faces_camera());
        // Head-on: the tag's right is the camera's right, its face toward the camera.
        let ahead = TagPose::from_observation(
            &Observation { range_m: 1.0, bearing_rad: 0.0, yaw_rad: std::f64::consts::PI },
            0.0,
        );
        assert!((ahead.right() - Vector3::x()).norm() < 1e-12);
        assert!((ahead.normal() + Vector3::z()).norm() < 1e-12);
        let [bl, br, tr, tl] = ahead.corners(0.2).map(|p| p / p.z);
        assert!(bl.x < br.x && bl.y > tl.y && tr.x > tl.x && tr.y < br.y);
    }

    #[test]
    fn exact_corners_give_the_exact_pose_through_a_distorting_lens() {
        let cam = camera();
        for &(range, bearing_deg, yaw_deg) in
            &[(0.5, 0.0, 180.0), (1.0, 20.0, 130.0), (2.5, -25.0, -125.0), (1.7, 10.0, 150.0)]
        {
            let obs = Observation {
                range_m: range,
                bearing_rad: f64::to_radians(bearing_deg),
                yaw_rad: f64::to_radians(yaw_deg),
            };
            let truth = TagPose::from_observation(&obs, 0.01);
            let corners = truth.corners(0.16).map(|p| cam.project(&p).unwrap());
            let fit = solve_pose(&cam, 0.16, &corners).unwrap();
            assert!((fit.pose.centre_m - truth.centre_m).norm() < 1e-6, "{fit:?} vs {truth:?}");
            assert!(wrap_angle(fit.pose.yaw_rad - truth.yaw_rad).abs() < 1e-6);
            assert!(fit.reprojection_rms_px < 1e-3);
        }
    }

    #[test]
    fn degenerate_corners_are_refused() {
        let cam = camera();
        let flat = [[100.0, 100.0]; 4];
        assert_eq!(solve_pose(&cam, 0.16, &flat), Err(PoseError::Degenerate));
        // Upside down: the bottom corners above the top ones.
        let flipped = [[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]];
        assert_eq!(solve_pose(&cam, 0.16, &flipped), Err(PoseError::Degenerate));
    }
}
