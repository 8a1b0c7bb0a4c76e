//! `omni calibrate geometry`: the wheel radius r and lx + ly from measured runs (seed eq. 2).
//!
//! Two input formats (header required, columns in any order, extra columns ignored); both
//! carry the four wheel speeds `omega_fl,omega_fr,omega_rl,omega_rr` in rad/s (positive =
//! forward, e.g. from `omni calibrate wheels` gains or from counted revolutions):
//!
//! * measured body velocity: `omega_fl,omega_fr,omega_rl,omega_rr,vx,vy,wz` with `vx` forward
//!   and `vy` leftward in m/s and `wz` counter-clockwise in rad/s, body frame. Any of the three
//!   columns may be left out, and an empty cell means "not measured".
//! * timed runs: `kind,distance_or_angle,seconds,omega_fl,omega_fr,omega_rl,omega_rr` with
//!   `kind` one of `straight` (distance forward, m; backward negative), `sideways` (distance to
//!   the left, m; right negative) or `rotation` (angle turned counter-clockwise, rad;
//!   clockwise negative), covered in `seconds` at those wheel speeds. A straight run measures
//!   only vx, a sideways run only vy, a rotation only wz.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use omni_mecanum::Geometry;
use omni_mecanum::fit::{Estimate, GeometryFit, MotionSample, fit_geometry};
use serde::Deserialize;
use serde_json::json;

use super::csv::{self, Table};
use crate::BadInput;

/// `omni calibrate geometry FILE.csv [--json] [--wheel-radius-m R]`
#[derive(Debug, Clone, clap::Args)]
pub struct GeometryArgs {
    /// Runs: `omega_fl,omega_fr,omega_rl,omega_rr,vx,vy,wz` or
    /// `kind,distance_or_angle,seconds,omega_fl,omega_fr,omega_rl,omega_rr`.
    #[arg(value_name = "FILE.csv")]
    pub file: PathBuf,
    /// Print the fit as JSON (messages go to stderr).
    #[arg(long)]
    pub json: bool,
    /// Use this wheel radius instead of fitting one (e.g. measured with calipers): rotation
    /// runs alone then give lx + ly.
    #[arg(long, value_name = "METRES")]
    pub wheel_radius_m: Option<f64>,
}

/// What a timed run measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunKind {
    Straight,
    Sideways,
    Rotation,
}

impl RunKind {
    pub fn name(self) -> &'static str {
        match self {
            RunKind::Straight => "straight",
            RunKind::Sideways => "sideways",
            RunKind::Rotation => "rotation",
        }
    }
}

/// One run and where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Run {
    /// 1-based line in the file.
    pub line: usize,
    /// `None` for a row of measured velocities.
    pub kind: Option<RunKind>,
    pub sample: MotionSample,
}

const OMEGA_COLUMNS: [&str; 4] = ["omega_fl", "omega_fr", "omega_rl", "omega_rr"];

/// Parses a geometry CSV; every error names the line (and the column for a cell).
pub fn parse_geometry_csv(origin: &str, text: &str) -> Result<Vec<Run>, BadInput> {
    let table = csv::parse(origin, text)?;
    for name in OMEGA_COLUMNS {
        table.require(name)?;
    }
    let mut runs = Vec::with_capacity(table.rows.len());
    if let Some(kind_col) = table.column("kind") {
        table.require("distance_or_angle")?;
        let seconds_col = table.require("seconds")?;
        for row in &table.rows {
            let r: TimedRow = table.get(row)?;
            let kind = match r.kind.as_str() {
                "straight" => RunKind::Straight,
                "sideways" => RunKind::Sideways,
                "rotation" => RunKind::Rotation,
                other => {
                    return Err(table.cell_error(
                        row,
                        kind_col,
                        format!(
                            "unknown kind \"{other}\" (expected straight, sideways or rotation)"
                        ),
                    ));
                }
            };
            if r.seconds <= 0.0 {
                return Err(table.cell_error(
                    row,
                    seconds_col,
                    format!("{} is not a positive time", r.seconds),
                ));
            }
            let rate = r.distance_or_angle / r.seconds;
            let omega_rad_s = [r.omega_fl, r.omega_fr, r.omega_rl, r.omega_rr];
            let mut sample = MotionSample { omega_rad_s, ..Default::default() };
            match kind {
                RunKind::Straight => sample.vx_m_s = Some(rate),
                RunKind::Sideways => sample.vy_m_s = Some(rate),
                RunKind::Rotation => sample.wz_rad_s = Some(rate),
            }
            runs.push(Run { line: row.line, kind: Some(kind), sample });
        }
    } else {
        if ["vx", "vy", "wz"].iter().all(|c| table.column(c).is_none()) {
            return Err(BadInput(format!(
                "{origin}:{}: missing column: the measured motion needs at least one of \"vx\", \
                 \"vy\", \"wz\" (or use kind,distance_or_angle,seconds); the header has: {}",
                table.header_line,
                table.columns.join(",")
            )));
        }
        for row in &table.rows {
            let r: MeasuredRow = table.get(row)?;
            let sample = MotionSample {
                omega_rad_s: [r.omega_fl, r.omega_fr, r.omega_rl, r.omega_rr],
                vx_m_s: r.vx,
                vy_m_s: r.vy,
                wz_rad_s: r.wz,
            };
            if sample.vx_m_s.is_none() && sample.vy_m_s.is_none() && sample.wz_rad_s.is_none() {
                return Err(no_motion(&table, row));
            }
            runs.push(Run { line: row.line, kind: None, sample });
        }
    }
    if runs.is_empty() {
        return Err(BadInput(format!("{origin}: no runs after the header")));
    }
    Ok(runs)
}

// The wheel speeds are written out in each row type: the `csv` crate cannot deserialize numbers
// through `#[serde(flatten)]`.

/// A row of `kind,distance_or_angle,seconds,omega_fl,omega_fr,omega_rl,omega_rr`.
#[derive(Deserialize)]
struct TimedRow {
    kind: String,
    distance_or_angle: f64,
    seconds: f64,
    omega_fl: f64,
    omega_fr: f64,
    omega_rl: f64,
    omega_rr: f64,
}

/// A row of `omega_fl,omega_fr,omega_rl,omega_rr,vx,vy,wz`; an empty or missing motion cell was
/// not measured.
#[derive(Deserialize)]
struct MeasuredRow {
    omega_fl: f64,
    omega_fr: f64,
    omega_rl: f64,
    omega_rr: f64,
    vx: Option<f64>,
    vy: Option<f64>,
    wz: Option<f64>,
}

fn no_motion(table: &Table, row: &csv::Row) -> BadInput {
    BadInput(format!("{}:{}: no measured motion (vx, vy and wz all empty)", table.origin, row.line))
}

/// Fits the runs; a fit the data cannot support is an error (bad input), a loose one a warning.
pub fn fit_runs(
    origin: &str,
    runs: &[Run],
    wheel_radius_m: Option<f64>,
) -> Result<GeometryFit, BadInput> {
    let samples: Vec<MotionSample> = runs.iter().map(|r| r.sample).collect();
    fit_geometry(&samples, wheel_radius_m).map_err(|e| BadInput(format!("{origin}: {e}")))
}

fn estimate_text(e: &Estimate, unit: &str, from: &str) -> String {
    match e.std_error {
        Some(se) => {
            format!("{:.6}{unit} (std error {se:.6}{unit}, from {} {from})", e.value, e.equations)
        }
        None => format!("{:.6}{unit} (from {} {from})", e.value, e.equations),
    }
}

fn residual(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("{v:+.5}"))
}

/// The fit as a human reads it.
pub fn report_text(origin: &str, runs: &[Run], fit: &GeometryFit) -> String {
    let mut out = String::new();
    let count = |k: RunKind| runs.iter().filter(|r| r.kind == Some(k)).count();
    let kinds = if runs.iter().any(|r| r.kind.is_some()) {
        format!(
            " ({} straight, {} sideways, {} rotation)",
            count(RunKind::Straight),
            count(RunKind::Sideways),
            count(RunKind::Rotation)
        )
    } else {
        String::new()
    };
    let _ = writeln!(out, "{origin}: {} runs{kinds}", runs.len());
    match (&fit.wheel_radius_m, fit.radius_given) {
        (Some(r), true) => {
            let _ = writeln!(out, "  r         = {:.6} m (given)", r.value);
        }
        (Some(r), false) => {
            let _ = writeln!(out, "  r         = {}", estimate_text(r, " m", "velocities"));
        }
        (None, _) => {
            let _ = writeln!(out, "  r         = undetermined");
        }
    }
    match &fit.lx_plus_ly_m {
        Some(l) => {
            let _ = writeln!(out, "  lx + ly   = {}", estimate_text(l, " m", "turn rates"));
        }
        None => {
            let _ = writeln!(out, "  lx + ly   = undetermined");
        }
    }
    if let Some(k) = &fit.radius_over_length {
        let _ = writeln!(out, "  r/(lx+ly) = {}", estimate_text(k, "", "turn rates"));
    }
    let rms =
        |v: Option<f64>, unit: &str| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.5} {unit}"));
    let _ = writeln!(
        out,
        "  residual rms: translation {}, rotation {}",
        rms(fit.translation_rms_m_s, "m/s"),
        rms(fit.rotation_rms_rad_s, "rad/s")
    );
    let seed = Geometry::SEED;
    let _ = writeln!(
        out,
        "  (seed robot: r {} m, lx + ly {} m; robot.toml [geometry] wheel_radius_m, lx_plus_ly_m)",
        seed.wheel_radius_m, seed.lx_plus_ly_m
    );
    for w in &fit.warnings {
        let _ = writeln!(out, "warning: {w}");
    }
    let _ = writeln!(out, "\n  line  kind      vx res m/s  vy res m/s  wz res rad/s");
    for (run, res) in runs.iter().zip(&fit.residuals) {
        let _ = writeln!(
            out,
            "  {:>4}  {:<8}  {:>10}  {:>10}  {:>12}",
            run.line,
            run.kind.map_or("measured", RunKind::name),
            residual(res.vx_m_s),
            residual(res.vy_m_s),
            residual(res.wz_rad_s)
        );
    }
    out
}

fn estimate_json(e: &Option<Estimate>) -> serde_json::Value {
    match e {
        Some(e) => json!({"value": e.value, "std_error": e.std_error, "equations": e.equations}),
        None => serde_json::Value::Null,
    }
}

/// The fit as JSON.
pub fn report_json(origin: &str, runs: &[Run], fit: &GeometryFit) -> serde_json::Value {
    let residuals: Vec<serde_json::Value> = runs
        .iter()
        .zip(&fit.residuals)
        .map(|(run, res)| {
            json!({
                "line": run.line,
                "kind": run.kind.map(RunKind::name),
                "vx_m_s": res.vx_m_s,
                "vy_m_s": res.vy_m_s,
                "wz_rad_s": res.wz_rad_s,
            })
        })
        .collect();
    let mut radius = estimate_json(&fit.wheel_radius_m);
    if let Some(obj) = radius.as_object_mut() {
        obj.insert("given".into(), fit.radius_given.into());
    }
    json!({
        "source": origin,
        "runs": runs.len(),
        "wheel_radius_m": radius,
        "lx_plus_ly_m": estimate_json(&fit.lx_plus_ly_m),
        "radius_over_length": estimate_json(&fit.radius_over_length),
        "translation_rms_m_s": fit.translation_rms_m_s,
        "rotation_rms_rad_s": fit.rotation_rms_rad_s,
        "residuals": residuals,
        "warnings": fit.warnings.iter().map(ToString::to_string).collect::<Vec<_>>(),
    })
}

pub fn run(args: GeometryArgs) -> Result<()> {
    let origin = args.file.display().to_string();
    let text = std::fs::read_to_string(&args.file)
        .map_err(|e| BadInput(format!("{origin}: cannot read: {e}")))?;
    let runs = parse_geometry_csv(&origin, &text)?;
    let fit = fit_runs(&origin, &runs, args.wheel_radius_m)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report_json(&origin, &runs, &fit))?);
        for w in &fit.warnings {
            eprintln!("warning: {w}");
        }
    } else {
        print!("{}", report_text(&origin, &runs, &fit));
    }
    Ok(())
}
