//! The camera's intrinsics (`[camera.intrinsics]` of `robot.toml`): the pinhole camera with
//! Brown-Conrady distortion (OpenCV's k1, k2, p1, p2, k3): from a
//! point in the camera frame to a pixel, and from a pixel back to its ray.
//!
//! Camera frame as in OpenCV and AprilTag: x to the right of the image, y down, z along the
//! optical axis. Pixel coordinates: x along a row, y down the columns, the centre of pixel
//! (i, j) at (i + 0.5, j + 0.5), so an image of width w spans 0..w.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A camera's intrinsics: image size, focal lengths and principal point in pixels, and the
/// distortion coefficients (all 0: an ideal pinhole).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinholeCamera {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    #[serde(default)]
    pub k1: f64,
    #[serde(default)]
    pub k2: f64,
    #[serde(default)]
    pub p1: f64,
    #[serde(default)]
    pub p2: f64,
    #[serde(default)]
    pub k3: f64,
}

/// Intrinsics no camera has, naming the field.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("camera intrinsics: {field} {rule}, got {value}")]
pub struct BadIntrinsics {
    pub field: &'static str,
    pub rule: &'static str,
    pub value: f64,
}

impl PinholeCamera {
    /// An ideal pinhole of `width_px` x `height_px` whose image spans `hfov_rad` across, the
    /// principal point in the middle, square pixels.
    pub fn ideal(width_px: u32, height_px: u32, hfov_rad: f64) -> Self {
        let f = f64::from(width_px) / 2.0 / (hfov_rad / 2.0).tan();
        Self {
            width_px,
            height_px,
            fx_px: f,
            fy_px: f,
            cx_px: f64::from(width_px) / 2.0,
            cy_px: f64::from(height_px) / 2.0,
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        }
    }

    pub fn validate(&self) -> Result<(), BadIntrinsics> {
        let bad = |field, rule, value| Err(BadIntrinsics { field, rule, value });
        for (field, v) in [("width_px", self.width_px), ("height_px", self.height_px)] {
            if !(16..=8192).contains(&v) {
                return bad(field, "must be 16 to 8192 px", f64::from(v));
            }
        }
        for (field, v) in [("fx_px", self.fx_px), ("fy_px", self.fy_px)] {
            if !(v.is_finite() && v > 1.0) {
                return bad(field, "must be a focal length > 1 px", v);
            }
        }
        for (field, v, side) in
            [("cx_px", self.cx_px, self.width_px), ("cy_px", self.cy_px, self.height_px)]
        {
            if !(v.is_finite() && (0.0..=f64::from(side)).contains(&v)) {
                return bad(field, "must lie inside the image", v);
            }
        }
        for (field, v) in
            [("k1", self.k1), ("k2", self.k2), ("p1", self.p1), ("p2", self.p2), ("k3", self.k3)]
        {
            if !(v.is_finite() && v.abs() <= 10.0) {
                return bad(field, "must be a finite coefficient within +-10", v);
            }
        }
        Ok(())
    }

    /// Any distortion coefficient is not zero.
    pub fn is_distorted(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3].iter().any(|&k| k != 0.0)
    }

    /// Ideal normalized coordinates (x/z, y/z) -> distorted normalized coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The pixel a point in the camera frame lands on; `None` behind or on the image plane.
    pub fn project(&self, p: &Vector3<f64>) -> Option<[f64; 2]> {
        if p.z <= 1e-9 {
            return None;
        }
        let (x, y) = self.distort(p.x / p.z, p.y / p.z);
        Some([self.fx_px * x + self.cx_px, self.fy_px * y + self.cy_px])
    }

    /// The ideal normalized coordinates (x/z, y/z) of the ray through pixel `uv`: distortion
    /// undone by fixed-point iteration (OpenCV's way; exact in one step without distortion).
    pub fn ray(&self, uv: [f64; 2]) -> (f64, f64) {
        let (xd, yd) = ((uv[0] - self.cx_px) / self.fx_px, (uv[1] - self.cy_px) / self.fy_px);
        if !self.is_distorted() {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            (x, y) = ((xd - dx) / radial, (yd - dy) / radial);
        }
        (x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> PinholeCamera {
        PinholeCamera {
            k1: -0.28,
            k2: 0.07,
            p1: 0.0008,
            p2: -0.0004,
            ..PinholeCamera::ideal(640, 480, 70f64.to_radians())
        }
    }

    #[test]
    fn the_ideal_camera_spans_its_field_of_view() {
        let cam = PinholeCamera::ideal(640, 480, 70f64.to_radians());
        let half = 35f64.to_radians().tan();
        let right = cam.project(&Vector3::new(half, 0.0, 1.0)).unwrap();
        assert!((right[0] - 640.0).abs() < 1e-9 && (right[1] - 240.0).abs() < 1e-9);
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert_eq!(cam.validate(), Ok(()));
    }

    #[test]
    fn a_ray_undoes_the_projection_through_a_distorting_lens() {
        let cam = lens();
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.6, 0.45), (0.65, 0.5)] {
            let uv = cam.project(&Vector3::new(x, y, 1.0)).unwrap();
            let (rx, ry) = cam.ray(uv);
            assert!((rx - x).abs() < 1e-6 && (ry - y).abs() < 1e-6, "({x}, {y}) -> ({rx}, {ry})");
        }
    }

    #[test]
    fn bad_intrinsics_name_the_field() {
        let e = PinholeCamera { fx_px: f64::NAN, ..lens() }.validate().unwrap_err();
        assert_eq!(e.field, "fx_px");
        let e = PinholeCamera { cx_px: 700.0, ..lens() }.validate().unwrap_err();
        assert_eq!(e.to_string(), "camera intrinsics: cx_px must lie inside the image, got 700");
        let e = PinholeCamera { width_px: 0, ..lens() }.validate().unwrap_err();
        assert_eq!(e.field, "width_px");
    }
}
