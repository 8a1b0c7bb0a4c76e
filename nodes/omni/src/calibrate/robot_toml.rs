//! `omni calibrate wheels --write`: the fitted gains and dead zones into robot.toml, every other
//! byte kept (comments and layout too), written atomically.

use std::path::Path;

use anyhow::{Context, Result};
use omni_mecanum::RobotConfig;
use omni_protocol::Wheel;

use super::wheels::WheelResult;
use crate::BadInput;

/// Rounds to `digits` significant digits: a calibration is not known to 15 of them, and the
/// file should read like one a person wrote.
pub fn round_significant(x: f64, digits: i32) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let scale = 10f64.powi(digits - 1 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

/// What `--write` puts into robot.toml for one wheel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelUpdate {
    pub wheel: Wheel,
    pub gain_rad_s_per_duty: f64,
    pub dead_zone_duty: f64,
}

impl WheelUpdate {
    /// The fit, rounded as written: gain to 6 significant digits, dead zone to 0.1 duty.
    pub fn from_result(r: &WheelResult) -> WheelUpdate {
        WheelUpdate {
            wheel: r.wheel,
            gain_rad_s_per_duty: round_significant(r.fit.dead_zone.gain_rad_s_per_duty, 6),
            dead_zone_duty: (r.fit.dead_zone.dead_zone_duty * 10.0).round() / 10.0,
        }
    }
}

/// Returns `text` (a robot.toml named `origin`) with the wheels' gains and dead zones replaced,
/// every other byte kept (comments after a replaced value too). Both the input and the result
/// must be valid robot configs.
pub fn update_robot_toml(origin: &str, text: &str, updates: &[WheelUpdate]) -> Result<String> {
    omni_mecanum::config::parse::<RobotConfig>(origin, text)?;
    let mut doc: toml_edit::DocumentMut =
        text.parse().map_err(|e| BadInput(format!("{origin}: {e}")))?;
    for u in updates {
        let table = doc
            .get_mut("wheels")
            .and_then(|w| w.get_mut(u.wheel.short()))
            .and_then(toml_edit::Item::as_table_like_mut)
            .ok_or_else(|| {
                BadInput(format!("{origin}: no [wheels.{}] table to update", u.wheel))
            })?;
        set_number(table, "gain_rad_s_per_duty", u.gain_rad_s_per_duty);
        set_number(table, "dead_zone_duty", u.dead_zone_duty);
    }
    let out = doc.to_string();
    omni_mecanum::config::parse::<RobotConfig>(origin, &out)
        .context("the updated robot.toml would not be valid; nothing written")?;
    Ok(out)
}

/// Replaces a value keeping its decoration (the spaces and the comment around it).
fn set_number(table: &mut dyn toml_edit::TableLike, key: &str, v: f64) {
    match table.get_mut(key).and_then(toml_edit::Item::as_value_mut) {
        Some(old) => {
            let decor = old.decor().clone();
            *old = toml_edit::Value::from(v);
            *old.decor_mut() = decor;
        }
        None => {
            table.insert(key, toml_edit::value(v));
        }
    }
}

/// Writes `text` to `path` by renaming a sibling temporary file, so a crash never leaves half a
/// robot.toml.
pub fn write_atomically(path: &Path, text: &str) -> Result<()> {
    let file_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{file_name}.calibrate-{}.tmp", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    if let Ok(meta) = std::fs::metadata(path) {
        let _ = std::fs::set_permissions(&tmp, meta.permissions());
    }
    std::fs::rename(&tmp, path).with_context(|| {
        let _ = std::fs::remove_file(&tmp);
        format!("cannot replace {}", path.display())
    })
}
