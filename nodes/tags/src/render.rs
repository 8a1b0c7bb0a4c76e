//! What the robot's camera sees, pixel for pixel: the map's tags (tag36h11, white border, the
//! map's size) projected through a pinhole from the true pose onto a plain background, with
//! blur, exposure and noise. The geometry is `omni_landmarks::observe`, the law the estimator
//! inverts, so a rendered frame and a simulated detection agree on where a tag is.

use omni_landmarks::{CameraMount, LandmarkMap, Observation, observe};
use omni_protocol::Pose2;
use serde::{Deserialize, Serialize};

use crate::camera::PinholeCamera;
use crate::family::{BLACK_CELLS, TOTAL_CELLS, TagBitmap};
use crate::image::GrayImage;
use crate::pose::TagPose;

/// How a frame is rendered (`[camera.render]` of a plant file). Absent keys: the defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderOptions {
    /// The wall behind the tags, grey level (128).
    pub background: u8,
    /// A black cell's grey level (25) ...
    pub black: u8,
    /// ... and a white one's (230), before exposure.
    pub white: u8,
    /// Every level is multiplied by this (1: as set; 0.5: a dark room; 1.5: over-exposed,
    /// clipped at 255).
    pub exposure: f64,
    /// A Gaussian blur of this standard deviation, pixels (0.5; 0: none): defocus, motion.
    pub blur_sigma_px: f64,
    /// Gaussian sensor noise of this standard deviation, grey levels (2; 0: none).
    pub noise_sigma: f64,
    /// How far each tag's centre sits below the optical axis, metres (0: at the camera's
    /// height, as the planar map assumes).
    pub tag_below_m: f64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl RenderOptions {
    pub const DEFAULT: RenderOptions = RenderOptions {
        background: 128,
        black: 25,
        white: 230,
        exposure: 1.0,
        blur_sigma_px: 0.5,
        noise_sigma: 2.0,
        tag_below_m: 0.0,
    };

    pub fn validate(&self) -> Result<(), String> {
        if !(self.exposure.is_finite() && (0.05..=10.0).contains(&self.exposure)) {
            return Err(format!("exposure must be 0.05 to 10, got {}", self.exposure));
        }
        if !(self.blur_sigma_px.is_finite() && (0.0..=10.0).contains(&self.blur_sigma_px)) {
            return Err(format!("blur_sigma_px must be 0 to 10, got {}", self.blur_sigma_px));
        }
        if !(self.noise_sigma.is_finite() && (0.0..=100.0).contains(&self.noise_sigma)) {
            return Err(format!("noise_sigma must be 0 to 100, got {}", self.noise_sigma));
        }
        if !(self.tag_below_m.is_finite() && self.tag_below_m.abs() <= 2.0) {
            return Err(format!("tag_below_m must be within +-2 m, got {}", self.tag_below_m));
        }
        Ok(())
    }
}

/// A tag drawn in a frame, with where it truly was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrawnTag {
    pub id: u32,
    pub truth: Observation,
    /// Its black square's corners, pixels, in the detector's order ([`TagPose::corners`]).
    pub corners_px: [[f64; 2]; 4],
}

/// One rendered frame and the tags in it.
#[derive(Debug, Clone)]
pub struct RenderedFrame {
    pub image: GrayImage,
    /// The tags drawn wholly inside the frame, nearest last.
    pub tags: Vec<DrawnTag>,
}

/// Renders what the camera (`camera` intrinsics, on `mount`) sees of `map` with the robot at
/// `robot`. `normal` draws standard normal numbers for the noise (seeded by the caller, so a
/// run repeats exactly). Tags whose id tag36h11 lacks, that face away or that lie partly
/// behind the camera are not drawn.
pub fn render(
    camera: &PinholeCamera,
    mount: CameraMount,
    robot: Pose2,
    map: &LandmarkMap,
    options: &RenderOptions,
    normal: &mut impl FnMut() -> f64,
) -> RenderedFrame {
    let (w, h) = (camera.width_px, camera.height_px);
    let mut level = vec![f64::from(options.background); w as usize * h as usize];
    // Painter's order, farthest first: a nearer tag covers a farther one.
    let mut views: Vec<_> = map
        .landmarks()
        .filter_map(|l| {
            let bitmap = TagBitmap::tag36h11(l.id)?;
            let truth = observe(robot, mount, &l);
            let pose = TagPose::from_observation(&truth, options.tag_below_m);
            pose.faces_camera().then_some((bitmap, truth, pose, l.size_m))
        })
        .collect();
    views.sort_by(|a, b| b.1.range_m.total_cmp(&a.1.range_m));
    let mut tags = Vec::new();
    for (bitmap, truth, pose, size_m) in views {
        if let Some(corners_px) = draw_tag(camera, &pose, &bitmap, size_m, options, &mut level) {
            tags.push(DrawnTag { id: bitmap.id, truth, corners_px });
        }
    }
    if options.blur_sigma_px > 0.0 {
        blur(&mut level, w as usize, h as usize, options.blur_sigma_px);
    }
    let pixels = level
        .iter()
        .map(|&v| {
            let noisy = v * options.exposure
                + if options.noise_sigma > 0.0 { options.noise_sigma * normal() } else { 0.0 };
            noisy.round().clamp(0.0, 255.0) as u8
        })
        .collect();
    let image = GrayImage::from_pixels(w, h, pixels).expect("the camera's own size");
    RenderedFrame { image, tags }
}

/// Draws one tag into `level`; returns its black square's corners when the whole tag (white
/// border included) lies in front of the camera and inside the frame.
///
/// Each cell is a quadrilateral in the image (a pinhole maps straight edges to straight
/// edges), and each pixel takes the exact area of it that it covers: the box filter of an
/// ideal sensor, with no sampling pattern for a sub-pixel edge locator to measure instead of
/// the edge. Through a distorting lens the cells are split 4 x 4 so their edges bend.
fn draw_tag(
    camera: &PinholeCamera,
    pose: &TagPose,
    bitmap: &TagBitmap,
    size_m: f64,
    options: &RenderOptions,
    level: &mut [f64],
) -> Option<[[f64; 2]; 4]> {
    let cell_m = size_m / BLACK_CELLS as f64;
    let half_total_m = cell_m * TOTAL_CELLS as f64 / 2.0;
    let (w, h) = (camera.width_px as usize, camera.height_px as usize);
    let mut outer_px = [[0.0; 2]; 4];
    for (px, p) in outer_px.iter_mut().zip(pose.corners(half_total_m * 2.0)) {
        *px = camera.project(&p)?;
    }
    let (black, white) = (f64::from(options.black), f64::from(options.white));
    let split = if camera.is_distorted() { 4 } else { 1 };
    let sub_m = cell_m / f64::from(split);
    // The tag's coverage of each pixel of its box, and the level it brings there.
    let (x0, x1) =
        outer_px.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p[0]), a.1.max(p[0])));
    let (y0, y1) =
        outer_px.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p[1]), a.1.max(p[1])));
    // Through a distorting lens the edges bow out past the corners' box.
    let margin = if camera.is_distorted() { 0.1 * (x1 - x0).max(y1 - y0) + 2.0 } else { 1.0 };
    let bx = (x0 - margin).floor().clamp(0.0, w as f64) as usize
        ..(x1 + margin).ceil().clamp(0.0, w as f64) as usize;
    let by = (y0 - margin).floor().clamp(0.0, h as f64) as usize
        ..(y1 + margin).ceil().clamp(0.0, h as f64) as usize;
    let bw = bx.len();
    let mut cover = vec![(0.0f64, 0.0f64); bw * by.len()];
    for (row, cells) in bitmap.white.iter().enumerate() {
        for (col, &is_white) in cells.iter().enumerate() {
            let value = if is_white { white } else { black };
            for i in 0..split {
                for j in 0..split {
                    let a0 = col as f64 * cell_m + f64::from(i) * sub_m - half_total_m;
                    let b0 = row as f64 * cell_m + f64::from(j) * sub_m - half_total_m;
                    let mut quad = [[0.0; 2]; 4];
                    for (q, (a, b)) in quad.iter_mut().zip([
                        (a0, b0),
                        (a0 + sub_m, b0),
                        (a0 + sub_m, b0 + sub_m),
                        (a0, b0 + sub_m),
                    ]) {
                        *q = camera.project(&pose.point(a, b))?;
                    }
                    rasterize(&quad, &bx, &by, |x, y, area| {
                        let e = &mut cover[(y - by.start) * bw + (x - bx.start)];
                        e.0 += area;
                        e.1 += area * value;
                    });
                }
            }
        }
    }
    for (k, &(area, sum)) in cover.iter().enumerate() {
        if area > 0.0 {
            let i = (by.start + k / bw) * w + bx.start + k % bw;
            level[i] = level[i] * (1.0 - area.min(1.0)) + sum;
        }
    }
    let within =
        |p: &[f64; 2]| (0.0..=w as f64).contains(&p[0]) && (0.0..=h as f64).contains(&p[1]);
    if !outer_px.iter().all(within) {
        return None;
    }
    let mut corners = [[0.0; 2]; 4];
    for (c, p) in corners.iter_mut().zip(pose.corners(size_m)) {
        *c = camera.project(&p)?;
    }
    Some(corners)
}

/// Calls `add(x, y, area)` for every pixel of the box `cols` x `rows` that the convex
/// quadrilateral `quad` (pixel coordinates) covers, with the area covered.
fn rasterize(
    quad: &[[f64; 2]; 4],
    cols: &std::ops::Range<usize>,
    rows: &std::ops::Range<usize>,
    mut add: impl FnMut(usize, usize, f64),
) {
    let (x0, x1) = quad.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p[0]), a.1.max(p[0])));
    let (y0, y1) = quad.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p[1]), a.1.max(p[1])));
    let span = |lo: f64, hi: f64, r: &std::ops::Range<usize>| {
        let (a, b) = (r.start as f64, r.end as f64);
        (lo.floor().clamp(a, b) as usize)..(hi.ceil().clamp(a, b) as usize)
    };
    let xs = span(x0, x1, cols);
    for y in span(y0, y1, rows) {
        for x in xs.clone() {
            let area = clipped_area(quad, x as f64, y as f64);
            if area > 0.0 {
                add(x, y, area);
            }
        }
    }
}

/// The area of `quad` inside the unit pixel whose top left is (`x`, `y`): Sutherland-Hodgman
/// against the pixel's four sides, then the shoelace formula.
fn clipped_area(quad: &[[f64; 2]; 4], x: f64, y: f64) -> f64 {
    // A convex quadrilateral clipped by four half-planes has at most eight vertices.
    let mut poly = [[0.0; 2]; 8];
    let mut n = 4;
    poly[..4].copy_from_slice(quad);
    // (axis, bound, keep the side where the coordinate is >= bound)
    for (axis, bound, above) in
        [(0, x, true), (0, x + 1.0, false), (1, y, true), (1, y + 1.0, false)]
    {
        let inside = |p: &[f64; 2]| if above { p[axis] >= bound } else { p[axis] <= bound };
        let mut out = [[0.0; 2]; 8];
        let mut m = 0;
        for k in 0..n {
            let (p, q) = (poly[k], poly[(k + 1) % n]);
            let (pin, qin) = (inside(&p), inside(&q));
            if pin && m < 8 {
                out[m] = p;
                m += 1;
            }
            if pin != qin && m < 8 {
                let t = (bound - p[axis]) / (q[axis] - p[axis]);
                out[m] = [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])];
                m += 1;
            }
        }
        if m == 0 {
            return 0.0;
        }
        (poly, n) = (out, m);
    }
    let twice: f64 =
        (0..n).map(|k| poly[k][0] * poly[(k + 1) % n][1] - poly[(k + 1) % n][0] * poly[k][1]).sum();
    (twice / 2.0).abs()
}

/// A separable Gaussian blur, edges clamped.
fn blur(level: &mut [f64], w: usize, h: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> =
        (-radius..=radius).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let total: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
    let mut tmp = vec![0.0; level.len()];
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = kernel
                .iter()
                .enumerate()
                .map(|(k, kv)| kv * level[y * w + clamp(x as isize + k as isize - radius, w)])
                .sum();
        }
    }
    for y in 0..h {
        for x in 0..w {
            level[y * w + x] = kernel
                .iter()
                .enumerate()
                .map(|(k, kv)| kv * tmp[clamp(y as isize + k as isize - radius, h) * w + x])
                .sum();
        }
    }
}
