//! Drawing `omni plot`'s pictures: SVG (plotters' `svg_backend`) or PNG (`bitmap_backend`, text
//! rasterised by `ab_glyph` from the font bundled in `assets/`, so no fontconfig or system
//! fonts are needed), chosen by the output file's extension. The pictures themselves are in
//! [`super::trajectory`] and [`super::wheels`].

use std::path::Path;
use std::sync::OnceLock;

use anyhow::Context as _;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::trajectory::TrajectoryDrawing;
use super::wheels::WheelsDrawing;
use super::{TrajectoryPlot, WheelPlot};
use crate::BadInput;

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
pub(super) const FONT: &str = "sans-serif";

pub(super) const ESTIMATE_COLOR: RGBColor = RGBColor(214, 39, 40);
pub(super) const TRUTH_COLOR: RGBColor = RGBColor(40, 40, 40);
pub(super) const HEADING_COLOR: RGBColor = RGBColor(44, 160, 44);
pub(super) const WAYPOINT_COLOR: RGBColor = RGBColor(31, 90, 200);
/// fl, fr, rl, rr.
pub(super) const WHEEL_COLORS: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40)];

/// fl, fr, rl, rr: drawn in that order, widest first.
pub(super) const WHEEL_LINE_WIDTHS_PX: [u32; 4] = [6, 4, 3, 1];

/// Above this many samples the dots are thinned (every k-th): an SVG of 100k circles is too
/// heavy to open, and at 900 px the picture is the same.
pub(super) const MAX_DOTS: usize = 4000;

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
pub(super) trait Drawing {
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

pub(super) fn text<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}
/// Tick label decimals for an axis spanning `span`: whole numbers once ticks are >= 1 apart.
pub(super) fn decimals_for(span: f64) -> usize {
    if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    }
}
