//! Sub-pixel corners: the detector's corners are good to about 0.2 px, and at 2 m a tag's yaw
//! rests on the difference of its two vertical edges' heights (1 deg: 0.03 px), so each
//! corner is found again from the black square's edges. Along each edge, every half pixel, the
//! grey profile across it is read and the point where it crosses half-way between the black
//! inside and the white ring outside is taken; a line is fitted through those points in the
//! camera's undistorted coordinates (where edges are straight), and neighbouring lines meet at
//! the corners.

use crate::camera::PinholeCamera;
use crate::family::BLACK_CELLS;
use crate::image::GrayImage;

/// The grey level at a point, pixel centres at +0.5, bilinear; `None` off the image.
fn sample(image: &GrayImage, x: f64, y: f64) -> Option<f64> {
    let (fx, fy) = (x - 0.5, y - 0.5);
    let (x0, y0) = (fx.floor(), fy.floor());
    if x0 < 0.0
        || y0 < 0.0
        || x0 + 1.0 >= f64::from(image.width())
        || y0 + 1.0 >= f64::from(image.height())
    {
        return None;
    }
    let (ax, ay) = (fx - x0, fy - y0);
    let (i, j) = (x0 as u32, y0 as u32);
    let p = |dx, dy| f64::from(image.get(i + dx, j + dy));
    Some(
        (1.0 - ay) * ((1.0 - ax) * p(0, 0) + ax * p(1, 0))
            + ay * ((1.0 - ax) * p(0, 1) + ax * p(1, 1)),
    )
}

/// A line through `point` along `dir` (unit), in normalized camera coordinates.
#[derive(Debug, Clone, Copy)]
struct Line {
    point: [f64; 2],
    dir: [f64; 2],
}

fn fit_line(points: &[[f64; 2]]) -> Option<Line> {
    if points.len() < 6 {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = points.iter().fold((0.0, 0.0), |a, p| (a.0 + p[0] / n, a.1 + p[1] / n));
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p[0] - mx, p[1] - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    // The principal axis of the scatter: total least squares.
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some(Line { point: [mx, my], dir: [angle.cos(), angle.sin()] })
}

fn intersect(a: &Line, b: &Line) -> Option<[f64; 2]> {
    let det = a.dir[0] * b.dir[1] - a.dir[1] * b.dir[0];
    if det.abs() < 1e-9 {
        return None;
    }
    let (dx, dy) = (b.point[0] - a.point[0], b.point[1] - a.point[1]);
    let s = (dx * b.dir[1] - dy * b.dir[0]) / det;
    Some([a.point[0] + s * a.dir[0], a.point[1] + s * a.dir[1]])
}

/// The corners found again from the edges, in the detector's order; where an edge cannot be
/// traced (too short, off the image, too little contrast) or a corner would move more than
/// 1.5 px, the detector's corners are returned unchanged.
pub fn refine_corners(
    image: &GrayImage,
    camera: &PinholeCamera,
    corners_px: &[[f64; 2]; 4],
) -> [[f64; 2]; 4] {
    // Twice: the second pass centres its profiles on the edges the first one found.
    refined(image, camera, corners_px)
        .and_then(|once| refined(image, camera, &once))
        .unwrap_or(*corners_px)
}

fn refined(image: &GrayImage, camera: &PinholeCamera, c: &[[f64; 2]; 4]) -> Option<[[f64; 2]; 4]> {
    let centre =
        [c.iter().map(|p| p[0]).sum::<f64>() / 4.0, c.iter().map(|p| p[1]).sum::<f64>() / 4.0];
    let mut lines = Vec::with_capacity(4);
    for k in 0..4 {
        let (a, b) = (c[k], c[(k + 1) % 4]);
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let len = ex.hypot(ey);
        if len < 8.0 {
            return None;
        }
        let t = [ex / len, ey / len];
        // The normal that points out of the square.
        let mut n = [-t[1], t[0]];
        let mid = [(a[0] + b[0]) / 2.0 - centre[0], (a[1] + b[1]) / 2.0 - centre[1]];
        if n[0] * mid[0] + n[1] * mid[1] < 0.0 {
            n = [-n[0], -n[1]];
        }
        // Half a cell either side, the black ring inside and the white ring outside; a cell
        // across this edge is an eighth of the edges beside it (this one is foreshortened
        // differently when the tag is turned).
        let across = |i: usize, j: usize| (c[i][0] - c[j][0]).hypot(c[i][1] - c[j][1]);
        let beside = (across(k, (k + 3) % 4) + across((k + 1) % 4, (k + 2) % 4)) / 2.0;
        let reach = (0.45 * beside / BLACK_CELLS as f64).clamp(1.0, 6.0);
        let steps = (2.0 * reach / 0.25).ceil() as usize;
        let mut points = Vec::new();
        let mut s = 0.08 * len;
        while s <= 0.92 * len {
            let base = [a[0] + t[0] * s, a[1] + t[1] * s];
            let profile: Option<Vec<f64>> = (0..=steps)
                .map(|i| {
                    let d = -reach + 2.0 * reach * i as f64 / steps as f64;
                    sample(image, base[0] + n[0] * d, base[1] + n[1] * d)
                })
                .collect();
            s += 0.5;
            let Some(profile) = profile else { continue };
            // The plateaus either side: the black ring inside, the white ring outside.
            let ends = 3.min(profile.len() / 4).max(1);
            let lo = profile[..ends].iter().sum::<f64>() / ends as f64;
            let hi = profile[profile.len() - ends..].iter().sum::<f64>() / ends as f64;
            if hi - lo < 20.0 {
                continue;
            }
            // The edge by area: the dark span from the inner end is the integral of how dark
            // each step is. Unlike a half-way crossing it does not depend on how the pixels'
            // footprint and the interpolation shape the ramp, nor on where the edge falls
            // between pixel centres.
            let step = 2.0 * reach / steps as f64;
            let dark: f64 = profile
                .windows(2)
                .map(|w| ((hi - (w[0] + w[1]) / 2.0) / (hi - lo)).clamp(0.0, 1.0) * step)
                .sum();
            let best = Some(-reach + dark);
            if let Some(d) = best {
                let (x, y) = camera.ray([base[0] + n[0] * d, base[1] + n[1] * d]);
                points.push([x, y]);
            }
        }
        lines.push(fit_line(&points)?);
    }
    let mut out = *c;
    for k in 0..4 {
        // Corner k starts edge k and ends edge k - 1.
        let [x, y] = intersect(&lines[(k + 3) % 4], &lines[k])?;
        let px = camera.project(&nalgebra::Vector3::new(x, y, 1.0))?;
        if (px[0] - c[k][0]).hypot(px[1] - c[k][1]) > 1.5 {
            return None;
        }
        out[k] = px;
    }
    Some(out)
}
