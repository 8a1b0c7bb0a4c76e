//! `omni plot`: the seed's Figure 2 (trajectory as dots, heading arrows, waypoints as stars)
//! and, with `--wheels`, the four wheels' duties and speeds against time.
//!
//! Input is an MCAP recording (`state/pose`, `sim/truth`, `plan/goal`, `state/wheels`) or the
//! CSV of `omni simulate --trajectory`. Output is SVG (plotters' `svg_backend`) or PNG
//! (`bitmap_backend`, text rasterised by `ab_glyph` from the font bundled in `assets/`, so no
//! fontconfig or system fonts are needed), chosen by the output file's extension.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::Context as _;
use omni_protocol::codec::AnyMessage;
use omni_protocol::{Pose2, Topic, Wheel};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::BadInput;

/// One step of a run: where the estimator thinks the robot is, and where it really is (sim).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySample {
    pub t_s: f64,
    pub estimate: Pose2,
    pub truth: Option<Pose2>,
}

/// Everything the seed's Figure 2 shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrajectoryPlot {
    pub title: String,
    pub samples: Vec<TrajectorySample>,
    pub waypoints: Vec<Pose2>,
}

/// One instant of the four wheels, order fl, fr, rl, rr.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelSample {
    pub t_s: f64,
    /// MegaPi duty, -255..=255.
    pub duty: [f64; 4],
    /// Wheel speed, rad/s; `None` when the source does not carry it (the simulate CSV).
    pub omega: Option<[f64; 4]>,
}

/// What `--wheels` draws.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WheelPlot {
    pub title: String,
    pub samples: Vec<WheelSample>,
}

/// The image formats `omni plot` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    Svg,
    Png,
}

impl ImageFormat {
    /// The format named by `path`'s extension.
    pub fn from_path(path: &Path) -> Result<ImageFormat, BadInput> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("svg") => Ok(ImageFormat::Svg),
            Some("png") => Ok(ImageFormat::Png),
            _ => Err(BadInput(format!("{}: output must end in .svg or .png", path.display()))),
        }
    }
}

const TRAJECTORY_SIZE_PX: (u32, u32) = (900, 900);
const WHEELS_SIZE_PX: (u32, u32) = (1200, 800);
const FONT: &str = "sans-serif";

const ESTIMATE_COLOR: RGBColor = RGBColor(214, 39, 40);
const TRUTH_COLOR: RGBColor = RGBColor(40, 40, 40);
const HEADING_COLOR: RGBColor = RGBColor(44, 160, 44);
const WAYPOINT_COLOR: RGBColor = RGBColor(31, 90, 200);
/// fl, fr, rl, rr.
const WHEEL_COLORS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40)];

/// fl, fr, rl, rr: drawn in that order, widest first.
const WHEEL_LINE_WIDTHS_PX: [u32; 4] = [6, 4, 3, 1];

/// Above this many samples the dots are thinned (every k-th): an SVG of 100k circles is too
/// heavy to open, and at 900 px the picture is the same.
const MAX_DOTS: usize = 4000;

/// DejaVu Sans (Bitstream Vera licence, `assets/DejaVuSans-LICENSE.txt`), compiled in so a
/// PNG renders the same on the robot, in CI and on a laptop.
static FONT_TTF: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Registers the bundled font as plotters' `sans-serif`. With the `ab_glyph` feature on, every
/// backend (SVG too) measures text with it, so this runs before any drawing.
pub(crate) fn register_font() -> anyhow::Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_TTF).is_ok());
    anyhow::ensure!(ok, "the bundled font assets/DejaVuSans.ttf is not a valid TrueType font");
    Ok(())
}

/// Writes the trajectory as SVG or PNG, chosen by the extension of `path`.
pub fn write_trajectory(path: &Path, plot: &TrajectoryPlot) -> anyhow::Result<()> {
    if plot.samples.is_empty() && plot.waypoints.is_empty() {
        let what = if plot.title.is_empty() { "trajectory" } else { plot.title.as_str() };
        return Err(BadInput(format!("{what}: nothing to plot (no poses and no waypoints)")).into());
    }
    render(path, TRAJECTORY_SIZE_PX, &TrajectoryDrawing(plot))
}

/// Writes the wheels' duties (and speeds, when known) against time, SVG or PNG by extension.
pub fn write_wheels(path: &Path, plot: &WheelPlot) -> anyhow::Result<()> {
    if plot.samples.is_empty() {
        let what = if plot.title.is_empty() { "wheels" } else { plot.title.as_str() };
        return Err(BadInput(format!("{what}: no wheel states to plot")).into());
    }
    render(path, WHEELS_SIZE_PX, &WheelsDrawing(plot))
}

/// A picture that can be drawn on any plotters backend. Errors are flattened to text because
/// plotters' error type is generic over the backend.
trait Drawing {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

fn render(path: &Path, size: (u32, u32), drawing: &impl Drawing) -> anyhow::Result<()> {
    let format = ImageFormat::from_path(path)?;
    register_font()?;
    let failed = |e: String| anyhow::anyhow!("drawing {}: {e}", path.display());
    match format {
        ImageFormat::Svg => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
                drawing.draw(&root).map_err(failed)?;
                root.present().map_err(|e| failed(e.to_string()))?;
            }
            std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))?;
        }
        ImageFormat::Png => {
            let (w, h) = size;
            let mut rgb = vec![0u8; w as usize * h as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
                drawing.draw(&root).map_err(failed)?;
                root.present().map_err(|e| failed(e.to_string()))?;
            }
            write_png(path, size, &rgb).with_context(|| format!("writing {}", path.display()))?;
        }
    }
    Ok(())
}

fn write_png(path: &Path, (w, h): (u32, u32), rgb: &[u8]) -> anyhow::Result<()> {
    let file = std::fs::File::create(path)?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(())
}

fn text<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

// ---------------------------------------------------------------- trajectory (Figure 2)

struct TrajectoryDrawing<'a>(&'a TrajectoryPlot);

/// Axis-aligned bounds in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bounds {
    x: (f64, f64),
    y: (f64, f64),
}

impl Bounds {
    fn of(points: impl Iterator<Item = (f64, f64)>) -> Option<Bounds> {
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
    fn equal_aspect(self, w_px: f64, h_px: f64) -> Bounds {
        let span = (self.x.1 - self.x.0).max(self.y.1 - self.y.0).max(0.5);
        let pad = (0.08 * span).max(0.15);
        let (cx, cy) = ((self.x.0 + self.x.1) / 2.0, (self.y.0 + self.y.1) / 2.0);
        let half_w = (self.x.1 - self.x.0) / 2.0 + pad;
        let half_h = (self.y.1 - self.y.0) / 2.0 + pad;
        let m_per_px = (2.0 * half_w / w_px).max(2.0 * half_h / h_px);
        let (half_w, half_h) = (m_per_px * w_px / 2.0, m_per_px * h_px / 2.0);
        Bounds { x: (cx - half_w, cx + half_w), y: (cy - half_h, cy + half_h) }
    }

    fn span(&self) -> f64 {
        (self.x.1 - self.x.0).max(self.y.1 - self.y.0)
    }
}

/// Where to put heading arrows: at the start, then whenever the robot has moved `spacing_m`
/// or turned `turn_rad` since the last one, and at the end. Turning in place gives a fan.
fn arrow_indices(poses: &[Pose2], spacing_m: f64, turn_rad: f64) -> Vec<usize> {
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
fn star(outer_px: f64, inner_px: f64) -> Vec<(i32, i32)> {
    (0..10)
        .map(|k| {
            let r = if k % 2 == 0 { outer_px } else { inner_px };
            let a = -std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI / 5.0;
            ((r * a.cos()).round() as i32, (r * a.sin()).round() as i32)
        })
        .collect()
}

/// Waypoints at the same place (a looped course) share one star, labelled "1, 7".
fn waypoint_labels(waypoints: &[Pose2]) -> Vec<(Pose2, String)> {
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
fn legend_corner(bounds: &Bounds, points: &[(f64, f64)]) -> SeriesLabelPosition {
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
        let all_points: Vec<(f64, f64)> =
            estimates.iter().chain(&truths).chain(&plot.waypoints).map(|p| (p.x, p.y)).collect();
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

// ---------------------------------------------------------------- wheels

struct WheelsDrawing<'a>(&'a WheelPlot);

fn padded_range(values: impl Iterator<Item = f64>, at_least: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let pad = ((hi - lo) * 0.08).max(at_least);
    (lo - pad, hi + pad)
}

/// Tick label decimals for an axis spanning `span`: whole numbers once ticks are >= 1 apart.
fn decimals_for(span: f64) -> usize {
    if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    }
}

fn draw_wheel_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    t: (f64, f64),
    series: [Vec<(f64, f64)>; 4],
) -> Result<(), String> {
    let y = padded_range(series.iter().flatten().map(|p| p.1), 1e-3);
    // Room on the right for the legend, so it never covers a line.
    let t = (t.0, t.1 + 0.1 * (t.1 - t.0));
    let y_decimals = decimals_for(y.1 - y.0);
    let t_decimals = decimals_for(t.1 - t.0);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(t.0..t.1, y.0..y.1)
        .map_err(text)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .x_label_formatter(&|v| format!("{:.t_decimals$}", if v.abs() < 1e-9 { 0.0 } else { *v }))
        .y_label_formatter(&|v| format!("{:.y_decimals$}", if v.abs() < 1e-9 { 0.0 } else { *v }))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(text)?;
    for (wheel, points) in Wheel::ALL.into_iter().zip(series) {
        let color = WHEEL_COLORS[wheel.index()];
        // Wheels often run at the same speed (fl = rr when driving straight): each line is
        // narrower than the one before, so a line on top of another still shows both.
        let width = WHEEL_LINE_WIDTHS_PX[wheel.index()];
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(width)))
            .map_err(text)?
            .label(wheel.short())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(width.max(2)))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(text)?;
    Ok(())
}

impl Drawing for WheelsDrawing<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let plot = self.0;
        root.fill(&WHITE).map_err(text)?;
        let title = if plot.title.is_empty() { "wheels" } else { plot.title.as_str() };
        let area = root.titled(title, (FONT, 24)).map_err(text)?;
        let t0 = plot.samples.first().map_or(0.0, |s| s.t_s);
        let t1 = plot.samples.last().map_or(1.0, |s| s.t_s).max(t0 + 1e-3);
        let duty =
            std::array::from_fn(|i| plot.samples.iter().map(|s| (s.t_s, s.duty[i])).collect());
        let has_omega = plot.samples.iter().any(|s| s.omega.is_some());
        if has_omega {
            let omega = std::array::from_fn(|i| {
                plot.samples.iter().filter_map(|s| s.omega.map(|o| (s.t_s, o[i]))).collect()
            });
            let panels = area.split_evenly((2, 1));
            draw_wheel_panel(&panels[0], "duty", "MegaPi duty", (t0, t1), duty)?;
            draw_wheel_panel(&panels[1], "wheel speed", "omega (rad/s)", (t0, t1), omega)?;
        } else {
            draw_wheel_panel(
                &area,
                "duty (no wheel speeds in this source)",
                "MegaPi duty",
                (t0, t1),
                duty,
            )?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------- sources

/// The columns of `omni simulate --trajectory`.
pub const CSV_HEADER: &str =
    "t,x,y,theta,truth_x,truth_y,truth_theta,vx,vy,wz,duty_fl,duty_fr,duty_rl,duty_rr";

fn csv_error(path: &Path, line: usize, msg: impl std::fmt::Display) -> anyhow::Error {
    BadInput(format!("{}:{line}: {msg}", path.display())).into()
}

/// Reads the `omni simulate --trajectory` CSV: the trajectory, and the wheel duties (the CSV
/// has no wheel speeds). Columns are found by name; `truth_*` and `duty_*` may be missing.
pub fn read_csv(path: &Path) -> anyhow::Result<(TrajectoryPlot, WheelPlot)> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| BadInput(format!("{}: cannot read: {e}", path.display())))?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(csv_error(path, 1, format!("empty file; expected the header {CSV_HEADER}")));
    };
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| columns.iter().position(|c| *c == name);
    let required = |name: &str| {
        find(name).ok_or_else(|| {
            csv_error(path, 1, format!("no column {name:?} in the header (expected {CSV_HEADER})"))
        })
    };
    let (it, ix, iy, ith) = (required("t")?, required("x")?, required("y")?, required("theta")?);
    let truth = match (find("truth_x"), find("truth_y"), find("truth_theta")) {
        (Some(a), Some(b), Some(c)) => Some((a, b, c)),
        _ => None,
    };
    let duty_cols: Option<Vec<usize>> =
        Wheel::ALL.iter().map(|w| find(&format!("duty_{}", w.short()))).collect();

    let name =
        path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into());
    let mut trajectory = TrajectoryPlot { title: name.clone(), ..Default::default() };
    let mut wheels = WheelPlot { title: format!("{name}: wheels"), samples: Vec::new() };
    for (index, line) in lines {
        let line_no = index + 1;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != columns.len() {
            return Err(csv_error(
                path,
                line_no,
                format!("{} fields, the header has {}", fields.len(), columns.len()),
            ));
        }
        let num = |i: usize| -> anyhow::Result<f64> {
            let v: f64 = fields[i].parse().map_err(|_| {
                csv_error(path, line_no, format!("{}: {:?} is not a number", columns[i], fields[i]))
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(csv_error(path, line_no, format!("{}: {v} is not finite", columns[i])))
            }
        };
        let t_s = num(it)?;
        let estimate = Pose2::new(num(ix)?, num(iy)?, num(ith)?);
        let truth = match truth {
            Some((a, b, c)) => Some(Pose2::new(num(a)?, num(b)?, num(c)?)),
            None => None,
        };
        trajectory.samples.push(TrajectorySample { t_s, estimate, truth });
        if let Some(cols) = &duty_cols {
            let mut duty = [0.0; 4];
            for (d, &c) in duty.iter_mut().zip(cols) {
                *d = num(c)?;
            }
            wheels.samples.push(WheelSample { t_s, duty, omega: None });
        }
    }
    Ok((trajectory, wheels))
}

/// One decoded message of a recording, as the plot needs it.
#[derive(Debug, Clone)]
pub struct PlotMessage {
    /// The Zenoh key, `omni/<robot>/<topic>`.
    pub key: String,
    /// Receive time at the recorder, ns.
    pub log_time_ns: u64,
    pub message: AnyMessage,
}

/// Builds both plots from a recording's messages: `state/pose` (estimate), `sim/truth` (paired
/// with the estimate nearest in receive time), `plan/goal` (waypoints, one per goal id),
/// `state/wheels`. `robot` picks one robot when the recording has several.
pub fn plots_from_messages(
    title: &str,
    messages: &[PlotMessage],
    robot: Option<&str>,
) -> anyhow::Result<(TrajectoryPlot, WheelPlot)> {
    let mut robots = BTreeSet::new();
    let parsed: Vec<(&PlotMessage, omni_protocol::Key)> = messages
        .iter()
        .filter_map(|m| m.key.parse::<omni_protocol::Key>().ok().map(|k| (m, k)))
        .inspect(|(_, k)| {
            robots.insert(k.robot.to_string());
        })
        .collect();
    let robot = match robot {
        Some(r) => {
            if !robots.contains(r) {
                return Err(BadInput(format!(
                    "{title}: no robot {r:?} in the recording (robots: {})",
                    robots.iter().cloned().collect::<Vec<_>>().join(", ")
                ))
                .into());
            }
            r.to_owned()
        }
        None => match robots.len() {
            0 => return Err(BadInput(format!("{title}: no omni messages in the recording")).into()),
            1 => robots.iter().next().cloned().unwrap_or_default(),
            _ => {
                return Err(BadInput(format!(
                    "{title}: the recording has several robots ({}); choose one with --robot",
                    robots.iter().cloned().collect::<Vec<_>>().join(", ")
                ))
                .into());
            }
        },
    };
    let mine: Vec<(&PlotMessage, Topic)> = parsed
        .iter()
        .filter(|(_, k)| k.robot.as_str() == robot)
        .map(|(m, k)| (*m, k.topic))
        .collect();
    let t0 = mine.iter().map(|(m, _)| m.log_time_ns).min().unwrap_or(0);
    let t_s = |m: &PlotMessage| m.log_time_ns.saturating_sub(t0) as f64 * 1e-9;

    let mut truth: Vec<(f64, Pose2)> = Vec::new();
    let mut poses: Vec<(f64, Pose2)> = Vec::new();
    let mut goals: Vec<(u32, Pose2)> = Vec::new();
    let mut wheels = WheelPlot { title: format!("{title}: wheels"), samples: Vec::new() };
    for (m, topic) in &mine {
        match (topic, &m.message) {
            (Topic::StatePose, AnyMessage::PoseEstimate(p)) => poses.push((t_s(m), p.pose)),
            (Topic::SimTruth, AnyMessage::PoseEstimate(p)) => truth.push((t_s(m), p.pose)),
            (Topic::PlanGoal, AnyMessage::Goal(g)) if !goals.iter().any(|(id, _)| *id == g.id) => {
                goals.push((g.id, g.pose));
            }
            (Topic::StateWheels, AnyMessage::WheelState(w)) => wheels.samples.push(WheelSample {
                t_s: t_s(m),
                duty: w.duty.map(f64::from),
                omega: Some(w.omega),
            }),
            _ => {}
        }
    }
    poses.sort_by(|a, b| a.0.total_cmp(&b.0));
    truth.sort_by(|a, b| a.0.total_cmp(&b.0));
    wheels.samples.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));

    // Truth without estimates (a simulator alone) is still worth a picture.
    let samples = if poses.is_empty() {
        truth.iter().map(|&(t, p)| TrajectorySample { t_s: t, estimate: p, truth: None }).collect()
    } else {
        poses
            .iter()
            .map(|&(t, estimate)| TrajectorySample {
                t_s: t,
                estimate,
                truth: nearest(&truth, t, 0.25),
            })
            .collect()
    };
    let trajectory = TrajectoryPlot {
        title: format!("{title} ({robot})"),
        samples,
        waypoints: goals.into_iter().map(|(_, p)| p).collect(),
    };
    Ok((trajectory, wheels))
}

/// The value in `series` (sorted by time) nearest to `t`, if within `within_s`.
fn nearest(series: &[(f64, Pose2)], t: f64, within_s: f64) -> Option<Pose2> {
    let i = series.partition_point(|(ts, _)| *ts < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| series.get(j))
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .filter(|(ts, _)| (ts - t).abs() <= within_s)
        .map(|(_, p)| *p)
}

/// Reads a recording and builds the plots.
pub fn read_mcap(path: &Path, robot: Option<&str>) -> anyhow::Result<(TrajectoryPlot, WheelPlot)> {
    let recording = crate::bag::mcap_io::read_file(path)?;
    let messages: Vec<PlotMessage> = recording
        .messages
        .into_iter()
        .filter_map(|m| {
            let message = m.decoded.ok()?;
            Some(PlotMessage { key: m.key, log_time_ns: m.log_time_ns, message })
        })
        .collect();
    let title =
        path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into());
    plots_from_messages(&title, &messages, robot)
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A recording (`.mcap`) or `omni simulate --trajectory` output (`.csv`).
    pub input: PathBuf,
    /// The picture to write: `.svg` or `.png`.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Plot the four wheels' duties and speeds against time instead of the trajectory.
    #[arg(long)]
    pub wheels: bool,
    /// The robot to plot, when the recording has several.
    #[arg(long)]
    pub robot: Option<String>,
    /// Draw this course's waypoints (a CSV has none; a recording has its `plan/goal`s).
    #[arg(long, value_name = "FILE")]
    pub course: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    ImageFormat::from_path(&args.output)?;
    let ext = args.input.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let (trajectory, wheels) = match ext.as_deref() {
        Some("csv") => read_csv(&args.input)?,
        Some("mcap") => read_mcap(&args.input, args.robot.as_deref())?,
        _ => {
            return Err(BadInput(format!(
                "{}: input must be a .mcap recording or a .csv trajectory",
                args.input.display()
            ))
            .into());
        }
    };
    let mut trajectory = trajectory;
    if let Some(path) = &args.course {
        let course = crate::configs::course(Some(path))?;
        let planner = omni_planner::Planner::new(&course);
        trajectory.waypoints = planner.goals().iter().map(|(pose, _)| *pose).collect();
    }
    if args.wheels {
        write_wheels(&args.output, &wheels)?;
        eprintln!("wrote {} ({} wheel samples)", args.output.display(), wheels.samples.len());
    } else {
        write_trajectory(&args.output, &trajectory)?;
        eprintln!(
            "wrote {} ({} poses, {} waypoints)",
            args.output.display(),
            trajectory.samples.len(),
            trajectory.waypoints.len()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let mut poses: Vec<Pose2> =
            (0..=10).map(|i| Pose2::new(i as f64 * 0.1, 0.0, 0.0)).collect();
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
}
