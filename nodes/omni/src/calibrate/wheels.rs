//! `omni calibrate wheels`: each wheel's gain and dead zone (seed eq. 1) from measured speeds.
//!
//! Input (header required, columns in any order, extra columns ignored):
//! * `wheel,duty,omega_rad_s`: measured wheel speed, rad/s (positive = forward);
//! * `wheel,duty,revolutions,seconds`: the seed's raw measurement, revolutions counted in
//!   `seconds`; `omega = 2 pi revolutions / seconds`, its sign that of the duty.
//!
//! `wheel` is `fl|fr|rl|rr`, `duty` the MegaPi duty -255..255 in the wheel's own convention
//! (positive = forward, before the wiring signs of `robot.toml`).

use std::f64::consts::TAU;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use omni_mecanum::calibration::MEGAPI_MAX_DUTY;
use omni_mecanum::fit::{DutySample, WheelFit, WheelModel, fit_wheel};
use omni_protocol::Wheel;
use serde::Deserialize;
use serde_json::json;

use super::csv::{self, Table, line_list};
use super::figure;
use super::robot_toml::{WheelUpdate, update_robot_toml, write_atomically};
use crate::BadInput;

/// `omni calibrate wheels FILE.csv [--plot OUT.svg] [--json] [--write ROBOT.toml]`
#[derive(Debug, Clone, clap::Args)]
pub struct WheelsArgs {
    /// Measurements: `wheel,duty,omega_rad_s` or `wheel,duty,revolutions,seconds`.
    #[arg(value_name = "FILE.csv")]
    pub file: PathBuf,
    /// Draw the seed's Figure 1 (per wheel: measured points and the fitted models) as SVG.
    #[arg(long, value_name = "OUT.svg")]
    pub plot: Option<PathBuf>,
    /// Print the fits as JSON (messages go to stderr).
    #[arg(long)]
    pub json: bool,
    /// Update [wheels.*] gain_rad_s_per_duty and dead_zone_duty of this robot.toml in place
    /// (comments and everything else kept).
    #[arg(long, value_name = "ROBOT.toml")]
    pub write: Option<PathBuf>,
}

/// Which of the two input formats a file uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WheelFormat {
    /// `wheel,duty,omega_rad_s`
    Omega,
    /// `wheel,duty,revolutions,seconds`
    Revolutions,
}

/// One measurement and where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelPoint {
    pub wheel: Wheel,
    /// 1-based line in the file.
    pub line: usize,
    pub sample: DutySample,
}

/// A measurement file, parsed.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelData {
    pub origin: String,
    pub format: WheelFormat,
    pub points: Vec<WheelPoint>,
}

/// Parses a wheel measurement CSV; every error names the line (and the column for a cell).
pub fn parse_wheel_csv(origin: &str, text: &str) -> Result<WheelData, BadInput> {
    let table = csv::parse(origin, text)?;
    let columns = (table.require("wheel")?, table.require("duty")?);
    let omega_col = table.column("omega_rad_s");
    let revolutions_col = table.column("revolutions");
    // Where the speed comes from: its own column, or revolutions over seconds.
    let speed = match (omega_col, revolutions_col) {
        (Some(_), Some(_)) => {
            return Err(BadInput(format!(
                "{origin}:{}: both \"omega_rad_s\" and \"revolutions\" columns: use one format",
                table.header_line
            )));
        }
        (Some(_), None) => Speed::Omega,
        (None, Some(revolutions)) => Speed::Revolutions(revolutions, table.require("seconds")?),
        (None, None) => {
            return Err(BadInput(format!(
                "{origin}:{}: missing column \"omega_rad_s\" (or \"revolutions\" and \"seconds\"); \
                 the header has: {}",
                table.header_line,
                table.columns.join(",")
            )));
        }
    };
    let format = match speed {
        Speed::Omega => WheelFormat::Omega,
        Speed::Revolutions(..) => WheelFormat::Revolutions,
    };
    let mut points = Vec::with_capacity(table.rows.len());
    for row in &table.rows {
        let (wheel, sample) = match speed {
            Speed::Omega => {
                let r: OmegaRow = table.get(row)?;
                let (wheel, duty) = wheel_and_duty(&table, row, columns, &r.wheel, r.duty)?;
                (wheel, DutySample { duty, omega_rad_s: r.omega_rad_s })
            }
            Speed::Revolutions(revolutions_col, seconds_col) => {
                let r: RevolutionsRow = table.get(row)?;
                let (wheel, duty) = wheel_and_duty(&table, row, columns, &r.wheel, r.duty)?;
                let omega_rad_s = omega_from_revolutions(
                    &table,
                    row,
                    duty,
                    (revolutions_col, r.revolutions),
                    (seconds_col, r.seconds),
                )?;
                (wheel, DutySample { duty, omega_rad_s })
            }
        };
        points.push(WheelPoint { wheel, line: row.line, sample });
    }
    if points.is_empty() {
        return Err(BadInput(format!("{origin}: no measurements after the header")));
    }
    Ok(WheelData { origin: origin.to_owned(), format, points })
}

/// The row's wheel, and its duty checked against the MegaPi's range; `columns` are those of
/// the wheel and the duty.
fn wheel_and_duty(
    table: &Table,
    row: &csv::Row,
    (wheel_col, duty_col): (usize, usize),
    name: &str,
    duty: f64,
) -> Result<(Wheel, f64), BadInput> {
    let wheel = Wheel::from_short(name).ok_or_else(|| {
        table.cell_error(
            row,
            wheel_col,
            format!("unknown wheel \"{name}\" (expected fl, fr, rl or rr)"),
        )
    })?;
    let max = f64::from(MEGAPI_MAX_DUTY);
    if duty.abs() > max {
        return Err(table.cell_error(
            row,
            duty_col,
            format!("duty {duty} is outside -{max}..{max}"),
        ));
    }
    Ok((wheel, duty))
}

/// A row of `wheel,duty,omega_rad_s`.
#[derive(Deserialize)]
struct OmegaRow {
    wheel: String,
    duty: f64,
    omega_rad_s: f64,
}

/// A row of `wheel,duty,revolutions,seconds`.
#[derive(Deserialize)]
struct RevolutionsRow {
    wheel: String,
    duty: f64,
    revolutions: f64,
    seconds: f64,
}

/// Where the speed comes from: its own column, or the columns of revolutions and seconds.
#[derive(Clone, Copy)]
enum Speed {
    Omega,
    Revolutions(usize, usize),
}

/// `omega = 2 pi revolutions / seconds`, its sign the duty's; each is `(column, value)`.
fn omega_from_revolutions(
    table: &Table,
    row: &csv::Row,
    duty: f64,
    (revolutions_col, revolutions): (usize, f64),
    (seconds_col, seconds): (usize, f64),
) -> Result<f64, BadInput> {
    if revolutions < 0.0 {
        return Err(table.cell_error(
            row,
            revolutions_col,
            format!(
                "{revolutions} is negative: count revolutions (the duty's sign gives the direction)"
            ),
        ));
    }
    if seconds <= 0.0 {
        return Err(table.cell_error(
            row,
            seconds_col,
            format!("{seconds} is not a positive time"),
        ));
    }
    if duty == 0.0 {
        if revolutions > 0.0 {
            return Err(table.cell_error(
                row,
                revolutions_col,
                "a wheel at duty 0 cannot turn: revolutions must be 0",
            ));
        }
        return Ok(0.0);
    }
    Ok(duty.signum() * TAU * revolutions / seconds)
}

/// One wheel's points and both fits.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelResult {
    pub wheel: Wheel,
    /// The lines the points came from.
    pub lines: Vec<usize>,
    pub samples: Vec<DutySample>,
    pub fit: WheelFit,
}

/// Fits every wheel present in the data (order fl, fr, rl, rr). Errors name the wheel and the
/// lines of its points; every failing wheel is listed.
pub fn fit_wheels(data: &WheelData) -> Result<Vec<WheelResult>, BadInput> {
    let mut results = Vec::new();
    let mut errors = Vec::new();
    for wheel in Wheel::ALL {
        let points: Vec<&WheelPoint> = data.points.iter().filter(|p| p.wheel == wheel).collect();
        if points.is_empty() {
            continue;
        }
        let lines: Vec<usize> = points.iter().map(|p| p.line).collect();
        let samples: Vec<DutySample> = points.iter().map(|p| p.sample).collect();
        match fit_wheel(&samples) {
            Ok(fit) => results.push(WheelResult { wheel, lines, samples, fit }),
            Err(e) => {
                errors.push(format!("{}: wheel {wheel} ({}): {e}", data.origin, line_list(&lines)))
            }
        }
    }
    if errors.is_empty() { Ok(results) } else { Err(BadInput(errors.join("\n"))) }
}

fn r2(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.4}"))
}

/// The fits as a human reads them.
pub fn report_text(data: &WheelData, results: &[WheelResult]) -> String {
    let mut out = String::new();
    let format = match data.format {
        WheelFormat::Omega => "wheel,duty,omega_rad_s",
        WheelFormat::Revolutions => "wheel,duty,revolutions,seconds",
    };
    let _ = writeln!(
        out,
        "{}: {} points for {} wheel(s) ({format})",
        data.origin,
        data.points.len(),
        results.len()
    );
    for r in results {
        let d = r.fit.dead_zone;
        let (still, turning) = d.dead_zone_bracket_duty;
        let _ = writeln!(out, "\n{}: {} points ({})", r.wheel, r.fit.points, line_list(&r.lines));
        let bracket = if still == 0.0 {
            format!("every duty measured turned the wheel, the smallest {turning}")
        } else {
            format!("still at {still}, turning at {turning}")
        };
        let _ = writeln!(
            out,
            "  seed eq. (1): gain {:.6} rad/s per duty, dead zone {} duty ({bracket}); rms {:.4} rad/s, R^2 {}",
            d.gain_rad_s_per_duty,
            d.dead_zone_duty,
            d.rms_rad_s,
            r2(d.r_squared)
        );
        match r.fit.affine {
            Some(a) => {
                let _ = writeln!(
                    out,
                    "  affine:       gain {:.6} rad/s per duty, offset {:.1} duty; rms {:.4} rad/s, R^2 {}",
                    a.gain_rad_s_per_duty,
                    a.offset_duty,
                    a.rms_rad_s,
                    r2(a.r_squared)
                );
            }
            None => {
                let _ = writeln!(
                    out,
                    "  affine:       not fitted (the turning points share one |duty|)"
                );
            }
        }
        let better = match r.fit.better() {
            WheelModel::DeadZone => "seed eq. (1)",
            WheelModel::Affine => "affine (robot.toml holds eq. (1): gain and dead zone)",
        };
        let _ = writeln!(out, "  better fit:   {better}");
    }
    out
}

/// The fits as JSON: `{source, format, wheels: {fl: {...}, ...}}`.
pub fn report_json(data: &WheelData, results: &[WheelResult]) -> serde_json::Value {
    let mut wheels = serde_json::Map::new();
    for r in results {
        let d = r.fit.dead_zone;
        let affine = r.fit.affine.map(|a| {
            json!({
                "gain_rad_s_per_duty": a.gain_rad_s_per_duty,
                "offset_duty": a.offset_duty,
                "rms_rad_s": a.rms_rad_s,
                "r_squared": a.r_squared,
            })
        });
        wheels.insert(
            r.wheel.short().to_owned(),
            json!({
                "points": r.fit.points,
                "lines": r.lines,
                "dead_zone_model": {
                    "gain_rad_s_per_duty": d.gain_rad_s_per_duty,
                    "dead_zone_duty": d.dead_zone_duty,
                    "dead_zone_bracket_duty": [d.dead_zone_bracket_duty.0, d.dead_zone_bracket_duty.1],
                    "rms_rad_s": d.rms_rad_s,
                    "r_squared": d.r_squared,
                },
                "affine_model": affine,
                "better": match r.fit.better() {
                    WheelModel::DeadZone => "dead_zone",
                    WheelModel::Affine => "affine",
                },
            }),
        );
    }
    json!({
        "source": data.origin,
        "format": match data.format {
            WheelFormat::Omega => "omega_rad_s",
            WheelFormat::Revolutions => "revolutions_seconds",
        },
        "wheels": wheels,
    })
}

pub fn run(args: WheelsArgs) -> Result<()> {
    let origin = args.file.display().to_string();
    let text = std::fs::read_to_string(&args.file)
        .map_err(|e| BadInput(format!("{origin}: cannot read: {e}")))?;
    let data = parse_wheel_csv(&origin, &text)?;
    let results = fit_wheels(&data)?;

    if args.json {
        println!("{}", serde_json::to_string_pretty(&report_json(&data, &results))?);
    } else {
        print!("{}", report_text(&data, &results));
    }

    if let Some(plot) = &args.plot {
        let svg = figure::wheels_svg(&results)?;
        std::fs::write(plot, svg).with_context(|| format!("cannot write {}", plot.display()))?;
        eprintln!("wrote {}", plot.display());
    }

    match &args.write {
        Some(robot) => {
            let robot_origin = robot.display().to_string();
            let before = std::fs::read_to_string(robot)
                .map_err(|e| BadInput(format!("{robot_origin}: cannot read: {e}")))?;
            let updates: Vec<WheelUpdate> = results.iter().map(WheelUpdate::from_result).collect();
            let after = update_robot_toml(&robot_origin, &before, &updates)?;
            write_atomically(robot, &after)?;
            for u in &updates {
                eprintln!(
                    "{robot_origin}: [wheels.{}] gain_rad_s_per_duty = {}, dead_zone_duty = {}",
                    u.wheel, u.gain_rad_s_per_duty, u.dead_zone_duty
                );
            }
        }
        None if !args.json => {
            println!("\nto store these: omni calibrate wheels {origin} --write configs/robot.toml");
        }
        None => {}
    }
    Ok(())
}
