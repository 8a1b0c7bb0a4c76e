//! The seed's Figure 2: the trajectory as dots (estimate, and truth from the simulator),
//! heading arrows, waypoints as stars, equal aspect; and with landmarks the [`super::layers`].

use omni_protocol::Pose2;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::render::{
    Drawing, ESTIMATE_COLOR, FONT, HEADING_COLOR, MAX_DOTS, TRUTH_COLOR, WAYPOINT_COLOR,
    decimals_for, text,
};
use super::{TrajectoryPlot, layers};

pub(super) struct TrajectoryDrawing<'a>(pub(super) &'a TrajectoryPlot);

/// Axis-aligned bounds in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Bounds {
    pub(super) x: (f64, f64),
    pub(super) y: (f64, f64),
}

impl Bounds {
    pub(super) fn of(points: impl Iterator<Item = (f64, f64)>) -> Option<Bounds> {
        points.filter(|(x, y)| x.is_finite() && y.is_finite()).fold(None, |b, (x, y)| {
            Some(match b {
                None => Bounds { x: (x, x), y: (y, y) },
                Some(b) => {
                    Bounds { x: (b.x.0.min(x), b.x.1.max(x)), y: (b.y.0.min(y), b.y.1.max(y)) }
                }
            })
        })
    }

    /// Pads the bounds and grows the shorter side so one metre is as many pixels along x as
    /// along y in a plotting area of `w_px` x `h_px` (equal aspect).
    pub(super) fn equal_aspect(self, w_px: f64, h_px: f64) -> Bounds {
        let span = (self.x.1 - self.x.0).max(self.y.1 - self.y.0).max(0.5);
        let pad = (0.08 * span).max(0.15);
        let (cx, cy) = ((self.x.0 + self.x.1) / 2.0, (self.y.0 + self.y.1) / 2.0);
        let half_w = (self.x.1 - self.x.0) / 2.0 + pad;
        let half_h = (self.y.1 - self.y.0) / 2.0 + pad;
        let m_per_px = (2.0 * half_w / w_px).max(2.0 * half_h / h_px);
        let (half_w, half_h) = (m_per_px * w_px / 2.0, m_per_px * h_px / 2.0);
        Bounds { x: (cx - half_w, cx + half_w), y: (cy - half_h, cy + half_h) }
    }

    pub(super) fn span(&self) -> f64 {
        (self.x.1 - self.x.0).max(self.y.1 - self.y.0)
    }
}

/// Where to put heading arrows: at the start, then whenever the robot has moved `spacing_m`
/// or turned `turn_rad` since the last one, and at the end. Turning in place gives a fan.
pub(super) fn arrow_indices(poses: &[Pose2], spacing_m: f64, turn_rad: f64) -> Vec<usize> {
    let mut out = Vec::new();
    let mut last: Option<Pose2> = None;
    for (i, p) in poses.iter().enumerate() {
        let due = match last {
            None => true,
            Some(l) => {
                let moved = (p.x - l.x).hypot(p.y - l.y);
                let turned = omni_mecanum::se2::wrap_angle(p.theta - l.theta).abs();
                moved >= spacing_m || turned >= turn_rad
            }
        };
        if due {
            out.push(i);
            last = Some(*p);
        }
    }
    if let Some(end) = poses.len().checked_sub(1)
        && out.last() != Some(&end)
    {
        out.push(end);
    }
    out
}

/// A five-pointed star around (0, 0) in pixel offsets (y down), point up.
pub(super) fn star(outer_px: f64, inner_px: f64) -> Vec<(i32, i32)> {
    (0..10)
        .map(|k| {
            let r = if k % 2 == 0 { outer_px } else { inner_px };
            let a = -std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI / 5.0;
            ((r * a.cos()).round() as i32, (r * a.sin()).round() as i32)
        })
        .collect()
}

/// Waypoints at the same place (a looped course) share one star, labelled "1, 7".
pub(super) fn waypoint_labels(waypoints: &[Pose2]) -> Vec<(Pose2, String)> {
    let mut out: Vec<(Pose2, String)> = Vec::new();
    for (i, w) in waypoints.iter().enumerate() {
        let number = (i + 1).to_string();
        match out.iter_mut().find(|(p, _)| (p.x - w.x).hypot(p.y - w.y) < 1e-3) {
            Some((_, label)) => {
                label.push_str(", ");
                label.push_str(&number);
            }
            None => out.push((*w, number)),
        }
    }
    out
}

/// The legend goes in the corner of the plot with the fewest points under it.
pub(super) fn legend_corner(bounds: &Bounds, points: &[(f64, f64)]) -> SeriesLabelPosition {
    let (w, h) = (bounds.x.1 - bounds.x.0, bounds.y.1 - bounds.y.0);
    let (box_w, box_h) = (0.35 * w, 0.22 * h);
    let corners = [
        (SeriesLabelPosition::UpperRight, bounds.x.1 - box_w, bounds.y.1 - box_h),
        (SeriesLabelPosition::UpperLeft, bounds.x.0, bounds.y.1 - box_h),
        (SeriesLabelPosition::LowerRight, bounds.x.1 - box_w, bounds.y.0),
        (SeriesLabelPosition::LowerLeft, bounds.x.0, bounds.y.0),
    ];
    let mut best = (SeriesLabelPosition::UpperRight, usize::MAX);
    for (pos, x0, y0) in corners {
        let n = points
            .iter()
            .filter(|(x, y)| (x0..=x0 + box_w).contains(x) && (y0..=y0 + box_h).contains(y))
            .count();
        if n < best.1 {
            best = (pos, n);
        }
    }
    best.0
}

impl Drawing for TrajectoryDrawing<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let plot = self.0;
        root.fill(&WHITE).map_err(text)?;
        let title = if plot.title.is_empty() { "trajectory" } else { plot.title.as_str() };
        let area = root.titled(title, (FONT, 24)).map_err(text)?;

        let estimates: Vec<Pose2> = plot.samples.iter().map(|s| s.estimate).collect();
        let truths: Vec<Pose2> = plot.samples.iter().filter_map(|s| s.truth).collect();
        let landmarks = plot.landmarks.iter().flat_map(|l| {
            std::iter::once((l.truth.x_m, l.truth.y_m)).chain(l.estimate.map(|[x, y]| (x, y)))
        });
        let all_points: Vec<(f64, f64)> = estimates
            .iter()
            .chain(&truths)
            .chain(&plot.waypoints)
            .map(|p| (p.x, p.y))
            .chain(landmarks)
            .collect();
        let Some(data) = Bounds::of(all_points.iter().copied()) else {
            return Err("no finite poses to plot".into());
        };

        const MARGIN_PX: u32 = 20;
        const X_LABEL_PX: u32 = 50;
        const Y_LABEL_PX: u32 = 65;
        let (w, h) = area.dim_in_pixel();
        let plot_w = w.saturating_sub(2 * MARGIN_PX + Y_LABEL_PX).max(10) as f64;
        let plot_h = h.saturating_sub(2 * MARGIN_PX + X_LABEL_PX).max(10) as f64;
        let view = data.equal_aspect(plot_w, plot_h);

        let mut chart = ChartBuilder::on(&area)
            .margin(MARGIN_PX)
            .x_label_area_size(X_LABEL_PX)
            .y_label_area_size(Y_LABEL_PX)
            .build_cartesian_2d(view.x.0..view.x.1, view.y.0..view.y.1)
            .map_err(text)?;
        let decimals = decimals_for(view.span());
        let metres = |v: &f64| format!("{:.decimals$}", if v.abs() < 1e-9 { 0.0 } else { *v });
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .x_label_formatter(&metres)
            .y_label_formatter(&metres)
            .label_style((FONT, 16))
            .axis_desc_style((FONT, 18))
            .light_line_style(RGBColor(238, 238, 238))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(text)?;

        layers::draw_under(&mut chart, plot, &view)?;
        let stride = estimates.len().div_ceil(MAX_DOTS).max(1);
        if !estimates.is_empty() {
            chart
                .draw_series(
                    estimates
                        .iter()
                        .step_by(stride)
                        .map(|p| Circle::new((p.x, p.y), 3, ESTIMATE_COLOR.filled())),
                )
                .map_err(text)?
                .label("estimate")
                .legend(|(x, y)| Circle::new((x + 10, y), 4, ESTIMATE_COLOR.filled()));
        }
        if !truths.is_empty() {
            // Smaller and on top: where truth and estimate agree, a dark centre in a red dot.
            let stride = truths.len().div_ceil(MAX_DOTS).max(1);
            chart
                .draw_series(
                    truths
                        .iter()
                        .step_by(stride)
                        .map(|p| Circle::new((p.x, p.y), 1, TRUTH_COLOR.filled())),
                )
                .map_err(text)?
                .label("truth (simulator)")
                .legend(|(x, y)| Circle::new((x + 10, y), 2, TRUTH_COLOR.filled()));
        }

        if !estimates.is_empty() {
            let arrow_m = 0.045 * view.span();
            let head_m = 0.4 * arrow_m;
            let arrows = arrow_indices(&estimates, 1.6 * arrow_m, 0.5);
            let style = HEADING_COLOR.stroke_width(2);
            let shaft = |p: &Pose2| {
                let tip = (p.x + arrow_m * p.theta.cos(), p.y + arrow_m * p.theta.sin());
                PathElement::new(vec![(p.x, p.y), tip], style)
            };
            let head = |p: &Pose2| {
                let tip = (p.x + arrow_m * p.theta.cos(), p.y + arrow_m * p.theta.sin());
                let side = |da: f64| {
                    let a = p.theta + std::f64::consts::PI + da;
                    (tip.0 + head_m * a.cos(), tip.1 + head_m * a.sin())
                };
                PathElement::new(vec![side(-0.45), tip, side(0.45)], style)
            };
            chart
                .draw_series(arrows.iter().map(|&i| shaft(&estimates[i])))
                .map_err(text)?
                .label("heading")
                .legend(move |(x, y)| {
                    PathElement::new(
                        vec![(x, y), (x + 20, y), (x + 14, y - 5), (x + 20, y), (x + 14, y + 5)],
                        style,
                    )
                });
            chart.draw_series(arrows.iter().map(|&i| head(&estimates[i]))).map_err(text)?;
        }

        if !plot.waypoints.is_empty() {
            let outer = 11.0;
            let shape = star(outer, outer * 0.42);
            let legend_shape = star(8.0, 3.4);
            chart
                .draw_series(waypoint_labels(&plot.waypoints).into_iter().map(|(p, label)| {
                    EmptyElement::at((p.x, p.y))
                        + Polygon::new(shape.clone(), WAYPOINT_COLOR.filled())
                        + PathElement::new(
                            shape.iter().chain(shape.first()).copied().collect::<Vec<_>>(),
                            BLACK.stroke_width(1),
                        )
                        + Text::new(label, (10, -22), (FONT, 15).into_font().color(&WAYPOINT_COLOR))
                }))
                .map_err(text)?
                .label("waypoints")
                .legend(move |(x, y)| {
                    EmptyElement::at((x + 10, y))
                        + Polygon::new(legend_shape.clone(), WAYPOINT_COLOR.filled())
                });
        }

        layers::draw_over(&mut chart, plot, &view)?;
        chart
            .configure_series_labels()
            .position(legend_corner(&view, &all_points))
            .margin(12)
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(text)?;
        Ok(())
    }
}
