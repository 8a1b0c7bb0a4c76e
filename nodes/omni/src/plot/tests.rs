//! Unit tests of the plot room's pure helpers (bounds, arrows, stars, legend, pairing), the
//! layers' geometry (ellipses, wedges, clipping), and the layers in a rendered SVG.

use std::path::Path;

use omni_protocol::Pose2;
use plotters::prelude::SeriesLabelPosition;

use omni_landmarks::{CameraMount, Landmark};

use super::geometry::{
    clip_polygon, clip_polyline, clip_segment, ellipse_axes, ellipse_points, every_interval,
    fov_wedge, spread,
};
use super::inputs::nearest;
use super::layers::{self, ELLIPSE_COLOR, ELLIPSE_LEGEND, FOV_COLOR, FOV_LEGEND};
use super::trajectory::{Bounds, arrow_indices, legend_corner, waypoint_labels};
use super::{CameraView, ImageFormat, LandmarkMark, TrajectoryPlot, TrajectorySample};

#[test]
fn equal_aspect_gives_the_same_metres_per_pixel_on_both_axes() {
    let b = Bounds { x: (-2.0, 0.0), y: (0.0, 0.5) }.equal_aspect(800.0, 600.0);
    let mx = (b.x.1 - b.x.0) / 800.0;
    let my = (b.y.1 - b.y.0) / 600.0;
    assert!((mx - my).abs() < 1e-12, "{mx} vs {my}");
    assert!(b.x.0 < -2.0 && b.x.1 > 0.0 && b.y.0 < 0.0 && b.y.1 > 0.5);
}

#[test]
fn arrows_at_start_end_on_distance_and_on_turns() {
    let mut poses: Vec<Pose2> = (0..=10).map(|i| Pose2::new(i as f64 * 0.1, 0.0, 0.0)).collect();
    // Then turn in place by 0.25 rad a step.
    poses.extend((1..=4).map(|k| Pose2::new(1.0, 0.0, k as f64 * 0.25)));
    let idx = arrow_indices(&poses, 0.35, 0.5);
    assert_eq!(idx, vec![0, 4, 8, 12, 14]);
}

#[test]
fn repeated_waypoints_share_a_star() {
    let w = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0), Pose2::new(0.0, 0.0, 1.0)];
    let labels = waypoint_labels(&w);
    assert_eq!(labels.len(), 2);
    assert_eq!(labels[0].1, "1, 3");
    assert_eq!(labels[1].1, "2");
}

#[test]
fn legend_avoids_the_busy_corner() {
    let b = Bounds { x: (0.0, 10.0), y: (0.0, 10.0) };
    let points: Vec<(f64, f64)> = (0..10).map(|i| (9.0 + i as f64 * 0.05, 9.5)).collect();
    assert_ne!(legend_corner(&b, &points), SeriesLabelPosition::UpperRight);
}

#[test]
fn nearest_truth_within_a_window() {
    let s = [(0.0, Pose2::new(0.0, 0.0, 0.0)), (1.0, Pose2::new(1.0, 0.0, 0.0))];
    assert_eq!(nearest(&s, 0.9, 0.25).map(|p| p.x), Some(1.0));
    assert_eq!(nearest(&s, 0.4, 0.25), None);
    assert_eq!(nearest(&s, -0.1, 0.25).map(|p| p.x), Some(0.0));
    assert_eq!(nearest(&[], 0.0, 1.0), None);
}

#[test]
fn unknown_output_extension_is_bad_input() {
    let err = ImageFormat::from_path(Path::new("out.jpg")).unwrap_err();
    assert!(err.0.contains("out.jpg"), "{err}");
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

#[test]
fn a_diagonal_covariance_gives_axis_aligned_two_sigma_semi_axes() {
    let a = ellipse_axes(4e-4, 0.0, 1e-4, 2.0).unwrap();
    assert!(close(a.major_m, 2.0 * 0.02) && close(a.minor_m, 2.0 * 0.01), "{a:?}");
    assert!(close(a.angle_rad, 0.0), "{a:?}");
    // Larger along y: the major axis is vertical.
    let a = ellipse_axes(1e-4, 0.0, 9e-4, 2.0).unwrap();
    assert!(close(a.major_m, 0.06) && close(a.minor_m, 0.02), "{a:?}");
    assert!(close(a.angle_rad.abs(), std::f64::consts::FRAC_PI_2), "{a:?}");
    // A point (no uncertainty) is an ellipse of size zero; a NaN none at all.
    let a = ellipse_axes(0.0, 0.0, 0.0, 2.0).unwrap();
    assert_eq!((a.major_m, a.minor_m), (0.0, 0.0));
    assert_eq!(ellipse_axes(f64::NAN, 0.0, 1.0, 2.0), None);
}

#[test]
fn a_correlated_covariance_gives_the_eigenvectors_and_the_points_lie_on_two_sigma() {
    // Variances 9e-4 and 1e-4 along axes turned 45 degrees.
    let (l1, l2) = (9e-4, 1e-4);
    let (xx, xy, yy) = ((l1 + l2) / 2.0, (l1 - l2) / 2.0, (l1 + l2) / 2.0);
    let a = ellipse_axes(xx, xy, yy, 2.0).unwrap();
    assert!(close(a.major_m, 0.06) && close(a.minor_m, 0.02), "{a:?}");
    assert!(close(a.angle_rad, std::f64::consts::FRAC_PI_4), "{a:?}");
    // Every point is at Mahalanobis distance 2 from the centre, and the ring is closed.
    let centre = (1.0, -2.0);
    let points = ellipse_points(centre, a, 36);
    assert_eq!(points.len(), 37);
    assert_eq!(points.first(), points.last());
    let det = xx * yy - xy * xy;
    for (x, y) in points {
        let (dx, dy) = (x - centre.0, y - centre.1);
        let d2 = (yy * dx * dx - 2.0 * xy * dx * dy + xx * dy * dy) / det;
        assert!((d2 - 4.0).abs() < 1e-9, "{d2}");
    }
}

#[test]
fn the_fov_wedge_starts_at_the_camera_and_spans_the_field_at_max_range() {
    let camera = CameraView {
        mount: CameraMount { x_m: 0.05, y_m: 0.0, yaw_rad: 0.0 },
        fov_rad: 70f64.to_radians(),
        max_range_m: 2.5,
    };
    let robot = Pose2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2);
    let w = fov_wedge(robot, &camera, 8);
    assert_eq!(w.len(), 9);
    let eye = w[0];
    assert!(close(eye.0, 1.0) && close(eye.1, 0.05), "{eye:?}");
    let bearing = |p: (f64, f64)| (p.1 - eye.1).atan2(p.0 - eye.0);
    for &p in &w[1..] {
        assert!(((p.0 - eye.0).hypot(p.1 - eye.1) - 2.5).abs() < 1e-9);
    }
    // From the right edge (90 - 35 deg) to the left (90 + 35 deg).
    assert!((bearing(w[1]).to_degrees() - 55.0).abs() < 1e-9);
    assert!((bearing(w[8]).to_degrees() - 125.0).abs() < 1e-9);
}

/// Twice the signed area (shoelace).
fn area2(poly: &[(f64, f64)]) -> f64 {
    let n = poly.len();
    (0..n).map(|i| poly[i].0 * poly[(i + 1) % n].1 - poly[(i + 1) % n].0 * poly[i].1).sum()
}

#[test]
fn clipping_keeps_what_is_inside_the_plot() {
    let unit = Bounds { x: (0.0, 1.0), y: (0.0, 1.0) };
    // A big triangle over the unit square: the square is left.
    let clipped = clip_polygon(&[(-1.0, -1.0), (4.0, -1.0), (-1.0, 4.0)], &unit);
    assert!((area2(&clipped) / 2.0 - 1.0).abs() < 1e-12, "{clipped:?}");
    assert!(clipped.iter().all(|&(x, y)| (0.0..=1.0).contains(&x) && (0.0..=1.0).contains(&y)));
    // Half in: half the area.
    let half = clip_polygon(&[(0.5, 0.0), (1.5, 0.0), (1.5, 1.0), (0.5, 1.0)], &unit);
    assert!((area2(&half) / 2.0 - 0.5).abs() < 1e-12, "{half:?}");
    assert!(clip_polygon(&[(2.0, 2.0), (3.0, 2.0), (3.0, 3.0)], &unit).is_empty());
    assert_eq!(clip_segment((-1.0, 0.5), (2.0, 0.5), &unit), Some(((0.0, 0.5), (1.0, 0.5))));
    assert_eq!(clip_segment((0.2, 0.2), (0.4, 0.6), &unit), Some(((0.2, 0.2), (0.4, 0.6))));
    assert_eq!(clip_segment((2.0, 0.0), (2.0, 1.0), &unit), None);
    assert!(clip_segment((-1.0, 3.0), (3.0, -1.5), &unit).is_some());
    assert_eq!(clip_segment((1.5, 0.0), (3.0, -1.5), &unit), None);
}

#[test]
fn a_polyline_is_clipped_into_the_parts_inside() {
    let unit = Bounds { x: (0.0, 1.0), y: (0.0, 1.0) };
    let inside = [(0.1, 0.1), (0.5, 0.2), (0.9, 0.9)];
    assert_eq!(clip_polyline(&inside, &unit), vec![inside.to_vec()]);
    // Out through the right side and back in: two parts, each ending on the side.
    let zigzag = [(0.5, 0.2), (1.5, 0.2), (1.5, 0.8), (0.5, 0.8)];
    assert_eq!(
        clip_polyline(&zigzag, &unit),
        vec![vec![(0.5, 0.2), (1.0, 0.2)], vec![(1.0, 0.8), (0.5, 0.8)]]
    );
    assert!(clip_polyline(&[(2.0, 2.0), (3.0, 3.0)], &unit).is_empty());
}

#[test]
fn marks_every_interval_and_spread_evenly() {
    let times = (0..20).map(|k| k as f64 * 0.25);
    assert_eq!(every_interval(times, 1.0), vec![0, 4, 8, 12, 16]);
    assert_eq!(every_interval(std::iter::empty(), 1.0), Vec::<usize>::new());
    assert_eq!(spread(3, 6), vec![0, 1, 2]);
    let s = spread(100, 6);
    assert_eq!(s.len(), 6);
    assert!(s.windows(2).all(|w| w[0] < w[1]) && *s.last().unwrap() < 100, "{s:?}");
}

/// A straight 10 s drive along x at 50 Hz with a growing covariance, and two tags.
fn run_with_layers() -> TrajectoryPlot {
    let samples = (0..=500)
        .map(|k| {
            let t_s = k as f64 * 0.02;
            let p = Pose2::new(0.1 * t_s, 0.0, 0.0);
            let var = 1e-4 * (1.0 + t_s);
            TrajectorySample {
                t_s,
                estimate: p,
                truth: Some(p),
                covariance: Some([var, 0.0, 0.0, 2.0 * var, 0.0, 1e-3]),
            }
        })
        .collect();
    let tag = |id, x_m, y_m, yaw_deg: f64| Landmark {
        id,
        x_m,
        y_m,
        yaw_rad: yaw_deg.to_radians(),
        size_m: 0.16,
    };
    TrajectoryPlot {
        title: "layers".into(),
        samples,
        waypoints: vec![Pose2::new(1.0, 0.0, 0.0)],
        landmarks: vec![
            LandmarkMark { truth: tag(7, 1.5, 0.5, -90.0), estimate: Some([1.52, 0.47]) },
            LandmarkMark { truth: tag(12, 0.4, -0.6, 90.0), estimate: None },
        ],
        camera: Some(CameraView {
            mount: CameraMount { x_m: 0.05, y_m: 0.0, yaw_rad: 0.0 },
            fov_rad: 70f64.to_radians(),
            max_range_m: 2.5,
        }),
    }
}

fn svg_of(plot: &TrajectoryPlot, name: &str) -> String {
    let path = std::env::temp_dir().join(format!("omni-plot-{name}-{}.svg", std::process::id()));
    super::write_trajectory(&path, plot).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    svg
}

fn stroke(c: plotters::style::RGBColor) -> String {
    format!("stroke=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2)
}

fn fill(c: plotters::style::RGBColor) -> String {
    format!("fill=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2)
}

#[test]
fn the_layers_are_in_the_svg_with_a_map_and_absent_without() {
    let plot = run_with_layers();
    assert_eq!(layers::ellipses(&plot.samples).len(), 11, "one a second over 10 s");
    let svg = svg_of(&plot, "layers");
    for label in ["tag 7", "tag 12", FOV_LEGEND, ELLIPSE_LEGEND, "landmarks (true)"] {
        assert!(svg.contains(label), "no {label:?} in the SVG");
    }
    assert!(svg.contains("landmarks (SLAM estimate)"), "tag 7 was mapped");
    // 11 ellipses (inside the plot, one path each) and the legend's; a wedge per field of view
    // drawn and the legend's, and each wedge's outline (its arc, 2.5 m away, is off this plot).
    assert_eq!(svg.matches(&stroke(ELLIPSE_COLOR)).count(), 12);
    assert_eq!(svg.matches(&fill(FOV_COLOR)).count(), layers::FOV_POSES + 1);
    assert!(svg.matches(&stroke(FOV_COLOR)).count() >= layers::FOV_POSES);

    // The same run without landmarks, camera or covariance: none of it.
    let mut bare = plot.clone();
    bare.landmarks.clear();
    bare.camera = None;
    bare.samples.iter_mut().for_each(|s| s.covariance = None);
    let svg = svg_of(&bare, "bare");
    for label in ["tag 7", FOV_LEGEND, ELLIPSE_LEGEND, "landmarks ("] {
        assert!(!svg.contains(label), "{label:?} in the SVG without a map");
    }
    assert!(!svg.contains(&stroke(ELLIPSE_COLOR)) && !svg.contains(&stroke(FOV_COLOR)));
    assert!(!svg.contains(&fill(FOV_COLOR)));

    // A known map: the landmarks are the map's, no SLAM marks.
    let mut known = plot;
    known.landmarks.iter_mut().for_each(|l| l.estimate = None);
    let svg = svg_of(&known, "known");
    assert!(svg.contains("landmarks (map)") && !svg.contains("SLAM"));
}

#[test]
fn the_layers_fit_a_png_too() {
    let path = std::env::temp_dir().join(format!("omni-plot-layers-{}.png", std::process::id()));
    super::write_trajectory(&path, &run_with_layers()).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > 1000);
    let _ = std::fs::remove_file(&path);
}

#[test]
fn without_a_map_a_run_has_no_layers_and_no_covariance() {
    let drawn = run_with_layers();
    let mut plot = TrajectoryPlot { landmarks: Vec::new(), camera: None, ..drawn.clone() };
    layers::add_map_layers(&mut plot, None, None);
    assert!(plot.samples.iter().all(|s| s.covariance.is_none()));
    assert!(plot.landmarks.is_empty() && plot.camera.is_none());
    // With one: the map's landmarks (SLAM's estimates only when given), the camera, and the
    // covariances kept.
    let walls = omni_landmarks::LandmarkMap::new(&[drawn.landmarks[0].truth]);
    let camera = drawn.camera.unwrap();
    let mut plot = TrajectoryPlot { landmarks: Vec::new(), camera: None, ..drawn.clone() };
    layers::add_map_layers(&mut plot, Some((&walls, camera)), None);
    assert_eq!(plot.landmarks.len(), 1);
    assert_eq!(plot.landmarks[0].estimate, None);
    assert_eq!(plot.camera, Some(camera));
    assert_eq!(plot.samples, drawn.samples);
    let slam =
        [omni_lockstep::LandmarkResult { id: 7, estimate: Some([1.0, 2.0]), truth: [1.5, 0.5] }];
    layers::add_map_layers(&mut plot, Some((&walls, camera)), Some(&slam));
    assert_eq!(plot.landmarks[0].estimate, Some([1.0, 2.0]));
}
