//! Unit tests of the plot room's pure helpers (bounds, arrows, stars, legend, pairing).

use std::path::Path;

use omni_protocol::Pose2;
use plotters::prelude::SeriesLabelPosition;

use super::ImageFormat;
use super::inputs::nearest;
use super::trajectory::{Bounds, arrow_indices, legend_corner, waypoint_labels};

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
