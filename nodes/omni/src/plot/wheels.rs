//! `omni plot --wheels`: the four wheels' duties and speeds against time.

use omni_protocol::Wheel;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::WheelPlot;
use super::render::{Drawing, FONT, WHEEL_COLORS, WHEEL_LINE_WIDTHS_PX, decimals_for, text};

pub(super) struct WheelsDrawing<'a>(pub(super) &'a WheelPlot);

fn padded_range(values: impl Iterator<Item = f64>, at_least: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let pad = ((hi - lo) * 0.08).max(at_least);
    (lo - pad, hi + pad)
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
