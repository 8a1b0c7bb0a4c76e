//! The seed's Figure 1 as SVG: per wheel, the measured points and the fitted models.

use anyhow::{Result, anyhow};
use omni_protocol::Wheel;
use plotters::prelude::*;

use super::wheels::WheelResult;
// The font `omni plot` bundles (DejaVu Sans): plotters is built with `ab_glyph`, under which
// every backend, SVG too, measures text with a registered font.
use crate::plot::register_font;

const SIZE: (u32, u32) = (1000, 800);

const FONT: &str = "sans-serif";

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("cannot draw the calibration figure: {e}")
}

/// Four panels laid out like the wheels (fl fr over rl rr); each measured point is one
/// `<circle>`, the seed model (eq. 1) a solid red line, the affine alternative dashed blue.
pub fn wheels_svg(results: &[WheelResult]) -> Result<String> {
    register_font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root
            .titled(
                "Wheel calibration: measured points, seed eq. (1) fit (red), affine fit (blue, dashed)",
                (FONT, 18),
            )
            .map_err(err)?;
        let panels = root.split_evenly((2, 2));
        for (wheel, panel) in Wheel::ALL.iter().zip(panels.iter()) {
            match results.iter().find(|r| r.wheel == *wheel) {
                Some(r) => draw_wheel(panel, r)?,
                None => {
                    panel
                        .draw(&Text::new(
                            format!("{wheel}: no data"),
                            (SIZE.0 as i32 / 5, SIZE.1 as i32 / 5),
                            (FONT, 16),
                        ))
                        .map_err(err)?;
                }
            }
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

fn draw_wheel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    r: &WheelResult,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let d = r.fit.dead_zone;
    let duties = r.samples.iter().map(|s| s.duty);
    let x_min = duties.clone().fold(0.0f64, f64::min);
    let x_max = duties.fold(0.0f64, f64::max);
    let pad = 0.05 * (x_max - x_min).max(1.0);
    let (x_min, x_max) = (x_min - pad, x_max + pad);
    // The y range holds every point and both models at the ends of the x range.
    let mut ys: Vec<f64> = r.samples.iter().map(|s| s.omega_rad_s).collect();
    ys.extend([d.predict(x_min), d.predict(x_max), 0.0]);
    if let Some(a) = r.fit.affine {
        ys.extend([a.predict(x_min), a.predict(x_max)]);
    }
    let y_min = ys.iter().copied().fold(f64::INFINITY, f64::min);
    let y_max = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let y_pad = 0.05 * (y_max - y_min).max(1e-3);

    let caption = format!(
        "{}: gain {:.4} rad/s per duty, dead zone {}",
        r.wheel, d.gain_rad_s_per_duty, d.dead_zone_duty
    );
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 16))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(x_min..x_max, (y_min - y_pad)..(y_max + y_pad))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_label_formatter(&|x| format!("{x:.0}"))
        .x_desc("duty")
        .y_desc("omega (rad/s)")
        .draw()
        .map_err(err)?;

    // Seed eq. (1): two rays and the flat dead zone between them (drawn apart: the model jumps).
    let dz = d.dead_zone_duty;
    let red = RED.stroke_width(2);
    for (i, (a, b)) in [(x_min, -dz), (-dz, dz), (dz, x_max)].into_iter().enumerate() {
        let (a, b) = (a.max(x_min), b.min(x_max));
        if a >= b {
            continue;
        }
        let ends = if i == 1 {
            [(a, 0.0), (b, 0.0)]
        } else {
            [(a, d.gain_rad_s_per_duty * a), (b, d.gain_rad_s_per_duty * b)]
        };
        chart.draw_series(LineSeries::new(ends, red)).map_err(err)?;
    }

    if let Some(a) = r.fit.affine {
        let c = a.offset_duty;
        let mut xs: Vec<f64> =
            [x_min, -c, c, x_max].into_iter().filter(|x| (x_min..=x_max).contains(x)).collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        chart
            .draw_series(DashedLineSeries::new(
                xs.into_iter().map(|x| (x, a.predict(x))),
                8,
                5,
                BLUE.stroke_width(2),
            ))
            .map_err(err)?;
    }

    chart
        .draw_series(
            r.samples.iter().map(|s| Circle::new((s.duty, s.omega_rad_s), 3, BLACK.filled())),
        )
        .map_err(err)?;
    Ok(())
}
