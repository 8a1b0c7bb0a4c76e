//! The trajectory plot's optional layers, drawn only for a run with landmarks: the camera's
//! field of view at a few poses (under the trajectory), 2-sigma ellipses of the estimate's
//! position covariance along it, and the landmarks (true, and SLAM's estimates joined to them).
//! Their geometry is in [`super::geometry`].

use omni_landmarks::LandmarkMap;
use omni_lockstep::{LandmarkResult, Localization, Setup};
use omni_mecanum::RobotConfig;
use omni_protocol::Pose2;
use omni_simulator::{PlantConfig, SimCamera};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::geometry::{
    EllipseAxes, Point, clip_polygon, clip_polyline, ellipse_axes, ellipse_points, every_interval,
    fov_wedge, spread,
};
use super::render::{FONT, text};
use super::trajectory::Bounds;
use super::{CameraView, LandmarkMark, TrajectoryPlot, TrajectorySample};

pub(super) const FOV_COLOR: RGBColor = RGBColor(31, 119, 180);
pub(super) const ELLIPSE_COLOR: RGBColor = RGBColor(148, 103, 189);
pub(super) const LANDMARK_COLOR: RGBColor = RGBColor(140, 86, 75);
pub(super) const SLAM_COLOR: RGBColor = RGBColor(255, 127, 14);

/// Fields of view drawn along a run: enough to show what the camera covers, few enough that
/// the wedges (2.5 m long on a course of 1-3 m) do not bury the trajectory.
pub(super) const FOV_POSES: usize = 4;
/// Covariance ellipses: one a second, fewer on a long run.
pub(super) const ELLIPSE_INTERVAL_S: f64 = 1.0;
pub(super) const MAX_ELLIPSES: usize = 120;
/// Ellipses show two standard deviations.
pub(super) const K_SIGMA: f64 = 2.0;

pub(super) const FOV_LEGEND: &str = "camera field of view";
pub(super) const ELLIPSE_LEGEND: &str = "2-sigma position covariance";
pub(super) const MAP_LEGEND: &str = "landmarks (map)";
pub(super) const TRUE_LEGEND: &str = "landmarks (true)";
pub(super) const SLAM_LEGEND: &str = "landmarks (SLAM estimate)";

/// A run's layers. With `map` (the landmarks on the walls, and the camera that sees them): the
/// landmarks, SLAM's estimates of them when `slam` gives them (a run's `Outcome.landmarks`;
/// `None` with a known map, the estimate is the map) and the camera's field of view. Without:
/// none, and the samples' covariances are dropped (the ellipses show how landmarks hold the
/// estimate; dead reckoning's only grows). One rule for `omni simulate` and `omni demo`.
pub fn add_map_layers(
    plot: &mut TrajectoryPlot,
    map: Option<(&LandmarkMap, CameraView)>,
    slam: Option<&[LandmarkResult]>,
) {
    match map {
        Some((walls, camera)) => {
            plot.landmarks = landmark_marks(walls, slam);
            plot.camera = Some(camera);
        }
        None => plot.samples.iter_mut().for_each(|s| s.covariance = None),
    }
}

/// [`add_map_layers`] for a lockstep run of `setup` that ended with `landmarks`.
pub fn add_lockstep_layers(plot: &mut TrajectoryPlot, setup: &Setup, landmarks: &[LandmarkResult]) {
    let camera = camera_view(&setup.robot, &setup.plant);
    let slam = matches!(setup.localization, Localization::Slam { .. }).then_some(landmarks);
    add_map_layers(plot, setup.localization.walls().map(|w| (w, camera)), slam);
}

/// The landmarks of `walls` for the plot, with SLAM's estimates when `slam` gives them.
fn landmark_marks(walls: &LandmarkMap, slam: Option<&[LandmarkResult]>) -> Vec<LandmarkMark> {
    walls
        .landmarks()
        .map(|truth| LandmarkMark {
            truth,
            estimate: slam.and_then(|r| r.iter().find(|l| l.id == truth.id)?.estimate),
        })
        .collect()
}

/// The camera the simulator gives `robot` on `plant` (robot.toml's `[camera]`, the plant's
/// maximum range; their defaults when absent).
pub fn camera_view(robot: &RobotConfig, plant: &PlantConfig) -> CameraView {
    let camera = SimCamera::for_robot(robot, plant, &LandmarkMap::default());
    CameraView {
        mount: camera.mount(),
        fov_rad: camera.fov_rad(),
        max_range_m: camera.config().max_range_m,
    }
}

/// The poses to draw the field of view at: spread over the run, where the camera really was
/// (the truth) when known.
pub(super) fn fov_poses(samples: &[TrajectorySample]) -> Vec<Pose2> {
    spread(samples.len(), FOV_POSES)
        .into_iter()
        .map(|i| samples[i].truth.unwrap_or(samples[i].estimate))
        .collect()
}

/// The covariance ellipses along the estimate: one every [`ELLIPSE_INTERVAL_S`] (longer on a
/// run that would have more than [`MAX_ELLIPSES`]), of the samples that carry a covariance;
/// degenerate ones (zero, not finite) are left out.
pub(super) fn ellipses(samples: &[TrajectorySample]) -> Vec<(Point, EllipseAxes)> {
    let with: Vec<(&TrajectorySample, [f64; 6])> =
        samples.iter().filter_map(|s| Some((s, s.covariance?))).collect();
    let (Some(first), Some(last)) = (with.first(), with.last()) else { return Vec::new() };
    let duration_s = last.0.t_s - first.0.t_s;
    let interval_s = ELLIPSE_INTERVAL_S.max(duration_s / MAX_ELLIPSES as f64);
    every_interval(with.iter().map(|(s, _)| s.t_s), interval_s)
        .into_iter()
        .filter_map(|i| {
            let (s, c) = with[i];
            let axes = ellipse_axes(c[0], c[1], c[3], K_SIGMA)?;
            let centre = (s.estimate.x, s.estimate.y);
            (axes.major_m > 0.0 && axes.major_m.is_finite()).then_some((centre, axes))
        })
        .collect()
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Under the trajectory: the camera's field of view, clipped to the plotted area.
pub(super) fn draw_under<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    plot: &TrajectoryPlot,
    view: &Bounds,
) -> Result<(), String> {
    let Some(camera) = &plot.camera else { return Ok(()) };
    let wedges: Vec<Vec<Point>> =
        fov_poses(&plot.samples).iter().map(|&p| fov_wedge(p, camera, 24)).collect();
    if wedges.is_empty() {
        return Ok(());
    }
    let fill = FOV_COLOR.mix(0.06).filled();
    chart
        .draw_series(wedges.iter().map(|w| Polygon::new(clip_polygon(w, view), fill)))
        .map_err(text)?
        .label(FOV_LEGEND)
        .legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + Polygon::new(vec![(0, 0), (20, -7), (20, 7)], FOV_COLOR.mix(0.25).filled())
        });
    // The outline: apex, arc, apex.
    let outline = FOV_COLOR.mix(0.45).stroke_width(1);
    let parts = wedges.iter().flat_map(|w| {
        let closed: Vec<Point> = w.iter().chain(w.first()).copied().collect();
        clip_polyline(&closed, view)
    });
    chart.draw_series(parts.map(|part| PathElement::new(part, outline))).map_err(text)?;
    Ok(())
}

/// Over the trajectory: the covariance ellipses (clipped to the plotted area: a lost robot's
/// are large), then the landmarks.
pub(super) fn draw_over<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    plot: &TrajectoryPlot,
    view: &Bounds,
) -> Result<(), String> {
    let ellipses = ellipses(&plot.samples);
    if !ellipses.is_empty() {
        let style = ELLIPSE_COLOR.stroke_width(1);
        let parts =
            ellipses.iter().flat_map(|&(c, a)| clip_polyline(&ellipse_points(c, a, 40), view));
        chart
            .draw_series(parts.map(|part| PathElement::new(part, style)))
            .map_err(text)?
            .label(ELLIPSE_LEGEND)
            .legend(move |(x, y)| {
                let a = EllipseAxes { major_m: 9.0, minor_m: 4.0, angle_rad: 0.0 };
                let px = ellipse_points((f64::from(x) + 10.0, f64::from(y)), a, 24);
                PathElement::new(
                    px.iter().map(|p| (p.0.round() as i32, p.1.round() as i32)).collect::<Vec<_>>(),
                    style,
                )
            });
    }
    if plot.landmarks.is_empty() {
        return Ok(());
    }
    let slam = plot.landmarks.iter().any(|l| l.estimate.is_some());
    // A tag: its face as a thick segment across the direction it faces, a tick along it.
    let face = |l: &LandmarkMark| {
        let t = l.truth;
        let (s, c) = t.yaw_rad.sin_cos();
        let h = t.size_m / 2.0;
        vec![(t.x_m + s * h, t.y_m - c * h), (t.x_m - s * h, t.y_m + c * h)]
    };
    let normal = |l: &LandmarkMark| {
        let t = l.truth;
        let (s, c) = t.yaw_rad.sin_cos();
        vec![(t.x_m, t.y_m), (t.x_m + c * t.size_m * 0.6, t.y_m + s * t.size_m * 0.6)]
    };
    let thick = LANDMARK_COLOR.stroke_width(4);
    chart
        .draw_series(plot.landmarks.iter().map(|l| PathElement::new(face(l), thick)))
        .map_err(text)?
        .label(if slam { TRUE_LEGEND } else { MAP_LEGEND })
        .legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(4, 0), (16, 0)], thick)
                + PathElement::new(vec![(10, 0), (10, -7)], LANDMARK_COLOR.stroke_width(2))
        });
    let thin = LANDMARK_COLOR.stroke_width(2);
    chart
        .draw_series(plot.landmarks.iter().map(|l| PathElement::new(normal(l), thin)))
        .map_err(text)?;
    let font = (FONT, 15).into_font().color(&LANDMARK_COLOR);
    chart
        .draw_series(plot.landmarks.iter().map(|l| {
            EmptyElement::at((l.truth.x_m, l.truth.y_m))
                + Text::new(format!("tag {}", l.truth.id), (8, 4), font.clone())
        }))
        .map_err(text)?;
    if slam {
        let mapped: Vec<(Point, Point)> = plot
            .landmarks
            .iter()
            .filter_map(|l| l.estimate.map(|[x, y]| ((l.truth.x_m, l.truth.y_m), (x, y))))
            .collect();
        let join = SLAM_COLOR.mix(0.8).stroke_width(1);
        chart
            .draw_series(mapped.iter().map(|&(t, e)| PathElement::new(vec![t, e], join)))
            .map_err(text)?;
        let cross = SLAM_COLOR.stroke_width(2);
        chart
            .draw_series(mapped.iter().map(|&(_, e)| Cross::new(e, 6, cross)))
            .map_err(text)?
            .label(SLAM_LEGEND)
            .legend(move |(x, y)| Cross::new((x + 10, y), 6, cross));
    }
    Ok(())
}
