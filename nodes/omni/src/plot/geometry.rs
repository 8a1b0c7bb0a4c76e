//! The geometry of the trajectory plot's optional layers, pure: covariance ellipses, the
//! camera's field-of-view wedge, clipping to the plotted area, and which samples get a mark.

use omni_protocol::Pose2;

use super::CameraView;
use super::trajectory::Bounds;

/// A point in the world frame, metres.
pub(super) type Point = (f64, f64);

/// An ellipse's semi-axes (metres, major first) and the major axis' angle from +x (radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct EllipseAxes {
    pub(super) major_m: f64,
    pub(super) minor_m: f64,
    pub(super) angle_rad: f64,
}

/// The `k_sigma` ellipse of the 2x2 position covariance `[[xx, xy], [xy, yy]]` (m^2): its
/// semi-axes are `k_sigma * sqrt(eigenvalue)` along the eigenvectors. `None` when not finite;
/// a slightly negative eigenvalue (rounding) counts as zero.
pub(super) fn ellipse_axes(xx: f64, xy: f64, yy: f64, k_sigma: f64) -> Option<EllipseAxes> {
    if !(xx.is_finite() && xy.is_finite() && yy.is_finite()) {
        return None;
    }
    // The symmetric 2x2's eigenvalues in closed form, and the angle of the larger one's vector.
    let mean = (xx + yy) / 2.0;
    let half_diff = (xx - yy) / 2.0;
    let r = half_diff.hypot(xy);
    let (l1, l2) = ((mean + r).max(0.0), (mean - r).max(0.0));
    let angle_rad = 0.5 * (2.0 * xy).atan2(xx - yy);
    Some(EllipseAxes { major_m: k_sigma * l1.sqrt(), minor_m: k_sigma * l2.sqrt(), angle_rad })
}

/// `n` points around the ellipse `axes` centred on `centre`, closed (the first repeated last).
pub(super) fn ellipse_points(centre: Point, axes: EllipseAxes, n: usize) -> Vec<Point> {
    let (s, c) = axes.angle_rad.sin_cos();
    let n = n.max(3);
    (0..=n)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / n as f64;
            let (u, v) = (axes.major_m * t.cos(), axes.minor_m * t.sin());
            (centre.0 + c * u - s * v, centre.1 + s * u + c * v)
        })
        .collect()
}

/// The camera's field of view from `robot`: the camera's position, then `arc_points` points
/// along the arc at the camera's maximum range from the right edge of the view to the left.
pub(super) fn fov_wedge(robot: Pose2, camera: &CameraView, arc_points: usize) -> Vec<Point> {
    let eye = camera.mount.world_pose(robot);
    let n = arc_points.max(2);
    let half = camera.fov_rad / 2.0;
    let arc = (0..n).map(|k| {
        let a = eye.theta - half + camera.fov_rad * k as f64 / (n - 1) as f64;
        (eye.x + camera.max_range_m * a.cos(), eye.y + camera.max_range_m * a.sin())
    });
    std::iter::once((eye.x, eye.y)).chain(arc).collect()
}

/// The part of the convex or concave polygon `poly` inside `b` (Sutherland-Hodgman against
/// the rectangle's four sides); empty when none is.
pub(super) fn clip_polygon(poly: &[Point], b: &Bounds) -> Vec<Point> {
    type Side = (fn(Point, f64) -> f64, f64);
    // Each side as "inside when f(p, edge) >= 0".
    let sides: [Side; 4] = [
        (|p, e| p.0 - e, b.x.0),
        (|p, e| e - p.0, b.x.1),
        (|p, e| p.1 - e, b.y.0),
        (|p, e| e - p.1, b.y.1),
    ];
    let mut out = poly.to_vec();
    for (inside, edge) in sides {
        let input = std::mem::take(&mut out);
        let Some(&last) = input.last() else { break };
        let mut prev = last;
        for &p in &input {
            let (dp, dq) = (inside(prev, edge), inside(p, edge));
            if (dp >= 0.0) != (dq >= 0.0) {
                let f = dp / (dp - dq);
                out.push((prev.0 + f * (p.0 - prev.0), prev.1 + f * (p.1 - prev.1)));
            }
            if dq >= 0.0 {
                out.push(p);
            }
            prev = p;
        }
    }
    out
}

/// The part of the segment `a`-`b` inside `bounds` (Liang-Barsky), if any.
pub(super) fn clip_segment(a: Point, b: Point, bounds: &Bounds) -> Option<(Point, Point)> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - bounds.x.0),
        (dx, bounds.x.1 - a.0),
        (-dy, a.1 - bounds.y.0),
        (dy, bounds.y.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else if p < 0.0 {
            t0 = t0.max(q / p);
        } else {
            t1 = t1.min(q / p);
        }
    }
    // The ends exactly where not clipped (a + 1 * (b - a) is not always b).
    let at = |t: f64| match t {
        0.0 => a,
        1.0 => b,
        _ => (a.0 + t * dx, a.1 + t * dy),
    };
    (t0 <= t1).then(|| (at(t0), at(t1)))
}

/// The parts of the polyline `points` inside `bounds`, each a polyline of its own (a part
/// leaves the plot and another comes back in: two).
pub(super) fn clip_polyline(points: &[Point], bounds: &Bounds) -> Vec<Vec<Point>> {
    let mut out: Vec<Vec<Point>> = Vec::new();
    for pair in points.windows(2) {
        let Some((a, b)) = clip_segment(pair[0], pair[1], bounds) else { continue };
        match out.last_mut() {
            // Unclipped at its start: it goes on from where the last part ended.
            Some(part) if a == pair[0] && part.last() == Some(&a) => part.push(b),
            _ => out.push(vec![a, b]),
        }
    }
    out
}

/// The indices of `times_s` (ascending) to mark: the first, then each one at least
/// `interval_s` after the last marked.
pub(super) fn every_interval(times_s: impl Iterator<Item = f64>, interval_s: f64) -> Vec<usize> {
    let mut last: Option<f64> = None;
    let mut out = Vec::new();
    for (i, t) in times_s.enumerate() {
        if last.is_none_or(|l| t - l >= interval_s) {
            out.push(i);
            last = Some(t);
        }
    }
    out
}

/// `n` indices spread evenly over `0..len` (each in the middle of its share); all of them when
/// `len <= n`.
pub(super) fn spread(len: usize, n: usize) -> Vec<usize> {
    if len <= n {
        return (0..len).collect();
    }
    (0..n).map(|k| ((k as f64 + 0.5) * len as f64 / n as f64) as usize).collect()
}
