//! `omni calibrate wheels`: synthetic measurements from known wheels come back as those
//! wheels; bad files are refused naming the line; `--write` touches only the calibration
//! values; the figure has one marker per point.

mod calibrate_support;

use std::f64::consts::TAU;
use std::fmt::Write as _;

use calibrate_support::{Noise, Scratch, omni, repo, stderr, stdout};
use omni::calibrate::figure::wheels_svg;
use omni::calibrate::robot_toml::{WheelUpdate, update_robot_toml};
use omni::calibrate::wheels::{WheelFormat, fit_wheels, parse_wheel_csv};
use omni_mecanum::RobotConfig;
use omni_protocol::Wheel;

const DUTY_STEP: f64 = 20.0;

/// (gain rad/s per duty, dead zone duty) per wheel, order fl, fr, rl, rr.
const TRUTH: [(f64, f64); 4] = [(0.1411, 35.0), (0.1502, 25.0), (0.1320, 45.0), (0.1450, 0.0)];

fn duties() -> Vec<f64> {
    (1..=10).flat_map(|k| [1.0, -1.0].map(|s| s * f64::from(k) * DUTY_STEP)).collect()
}

/// The seed's protocol: each duty held about 5 s on video, revolutions counted to +-0.1 and
/// the clip timed to 0.5 %; a still wheel counts 0.
fn revolutions_csv(noise: &mut Noise) -> String {
    let mut out = String::from("# synthetic\nwheel,duty,revolutions,seconds\n");
    for (wheel, (gain, dead_zone)) in Wheel::ALL.iter().zip(TRUTH) {
        for duty in duties() {
            let seconds = 5.0;
            let revolutions = if duty.abs() > dead_zone {
                ((gain * duty).abs() * seconds / TAU + 0.1 * noise.gaussian()).max(0.0)
            } else {
                0.0
            };
            let timed = seconds * (1.0 + 0.005 * noise.gaussian());
            let _ = writeln!(out, "{wheel},{duty},{revolutions:.2},{timed:.3}");
        }
    }
    out
}

/// A tachometer: 0.5 % gain error and 0.1 rad/s of noise on every reading, still or not.
fn omega_csv(noise: &mut Noise) -> String {
    let mut out = String::from("wheel,duty,omega_rad_s\n");
    for (wheel, (gain, dead_zone)) in Wheel::ALL.iter().zip(TRUTH) {
        for duty in duties() {
            let omega = if duty.abs() > dead_zone { gain * duty } else { 0.0 };
            let measured = omega * (1.0 + 0.005 * noise.gaussian()) + 0.1 * noise.gaussian();
            let _ = writeln!(out, "{wheel},{duty},{measured:.4}");
        }
    }
    out
}

fn assert_recovered(text: &str, format: WheelFormat, trial: usize) {
    let data = parse_wheel_csv("synthetic.csv", text).unwrap();
    assert_eq!(data.format, format);
    let results = fit_wheels(&data).unwrap();
    assert_eq!(results.len(), 4);
    for (r, (gain, dead_zone)) in results.iter().zip(TRUTH) {
        let d = r.fit.dead_zone;
        assert!(
            (d.gain_rad_s_per_duty - gain).abs() / gain < 0.02,
            "{format:?} trial {trial} {}: gain {} vs {gain}",
            r.wheel,
            d.gain_rad_s_per_duty
        );
        assert!(
            (d.dead_zone_duty - dead_zone).abs() <= DUTY_STEP,
            "{format:?} trial {trial} {}: dead zone {} vs {dead_zone}",
            r.wheel,
            d.dead_zone_duty
        );
        assert_eq!(r.samples.len(), 20);
    }
}

#[test]
fn known_wheels_are_recovered_from_both_formats() {
    let mut noise = Noise(0xca1_0001);
    for trial in 0..20 {
        assert_recovered(&revolutions_csv(&mut noise), WheelFormat::Revolutions, trial);
        assert_recovered(&omega_csv(&mut noise), WheelFormat::Omega, trial);
    }
}

#[test]
fn the_binary_reports_json() {
    let dir = Scratch::new("json");
    let csv = dir.write("wheels.csv", &revolutions_csv(&mut Noise(0xca1_0002)));
    let out = omni(&["calibrate", "wheels", csv.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let json: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(json["format"], "revolutions_seconds");
    for (wheel, (gain, dead_zone)) in Wheel::ALL.iter().zip(TRUTH) {
        let w = &json["wheels"][wheel.short()];
        assert_eq!(w["points"], 20);
        let fitted = w["dead_zone_model"]["gain_rad_s_per_duty"].as_f64().unwrap();
        assert!((fitted - gain).abs() / gain < 0.02, "{wheel}: {w}");
        let dz = w["dead_zone_model"]["dead_zone_duty"].as_f64().unwrap();
        assert!((dz - dead_zone).abs() <= DUTY_STEP, "{wheel}: {w}");
        assert!(w["dead_zone_model"]["rms_rad_s"].as_f64().unwrap() > 0.0);
        assert!(w["dead_zone_model"]["r_squared"].as_f64().unwrap() > 0.99);
        assert!(w["affine_model"]["rms_rad_s"].as_f64().is_some(), "{w}");
        assert!(w["better"] == "dead_zone" || w["better"] == "affine");
    }

    let text = omni(&["calibrate", "wheels", csv.to_str().unwrap()]);
    assert!(text.status.success());
    let text = stdout(&text);
    assert!(text.contains("fl: 20 points (lines 3-22)"), "{text}");
    assert!(text.contains("seed eq. (1): gain 0.14") && text.contains("affine:"), "{text}");
}

/// (file text, what the error must say)
fn bad_files() -> Vec<(&'static str, String, &'static str)> {
    let good_rows = "fl,50,1.1,5\nfl,100,2.2,5\nfl,150,3.3,5\n";
    vec![
        (
            "missing column",
            "wheel,duty,seconds\nfl,50,5\n".into(),
            "bad.csv:1: missing column \"omega_rad_s\"",
        ),
        (
            "missing seconds",
            "wheel,duty,revolutions\nfl,50,1\n".into(),
            "bad.csv:1: missing column \"seconds\"",
        ),
        (
            "non-numeric cell",
            format!("wheel,duty,revolutions,seconds\n{good_rows}fl,abc,1,5\n"),
            "bad.csv:5: column 2 (duty): \"abc\" is not a number",
        ),
        (
            "non-numeric after a comment",
            "# note\nwheel,duty,omega_rad_s\n\nfl,50,7\nfl,100,14\nfl,150,x\n".into(),
            "bad.csv:6: column 3 (omega_rad_s): \"x\" is not a number",
        ),
        (
            "empty cell",
            format!("wheel,duty,revolutions,seconds\n{good_rows}fl,200,,5\n"),
            "bad.csv:5: column 3 (revolutions): empty cell",
        ),
        (
            "unknown wheel",
            format!("wheel,duty,revolutions,seconds\n{good_rows}fx,50,1,5\n"),
            "bad.csv:5: column 1 (wheel): unknown wheel \"fx\"",
        ),
        (
            "wrong cell count",
            format!("wheel,duty,revolutions,seconds\n{good_rows}fl,50,1\n"),
            "bad.csv:5: 3 cells, but the header (line 1) has 4 columns",
        ),
        (
            "duty out of range",
            "wheel,duty,omega_rad_s\nfl,300,40\n".into(),
            "bad.csv:2: column 2 (duty): duty 300 is outside",
        ),
        (
            "zero seconds",
            format!("wheel,duty,revolutions,seconds\n{good_rows}fl,50,1,0\n"),
            "bad.csv:5: column 4 (seconds): 0 is not a positive time",
        ),
        (
            "too few points",
            format!("wheel,duty,revolutions,seconds\n{good_rows}fr,50,1,5\nfr,100,2,5\n"),
            "bad.csv: wheel fr (lines 5-6): 2 point(s); the fit needs at least 3",
        ),
        (
            "all inside the dead zone",
            format!(
                "wheel,duty,revolutions,seconds\n{good_rows}rl,10,0,5\nrl,20,0,5\n# x\nrl,30,0,5\n"
            ),
            "bad.csv: wheel rl (lines 5-6, 8): the wheel never turned: every point is inside the dead zone",
        ),
        (
            "one turning point",
            "wheel,duty,omega_rad_s\nrr,10,0\nrr,20,0\nrr,30,4\n".into(),
            "bad.csv: wheel rr (lines 2-4): only 1 point(s) turned the wheel",
        ),
        ("no rows", "wheel,duty,omega_rad_s\n".into(), "bad.csv: no measurements"),
    ]
}

#[test]
fn bad_files_are_refused_naming_the_line() {
    for (case, text, expected) in bad_files() {
        let err = parse_wheel_csv("bad.csv", &text)
            .and_then(|data| fit_wheels(&data))
            .expect_err(case)
            .to_string();
        assert!(err.contains(expected), "{case}: got {err:?}, expected {expected:?}");
    }
}

#[test]
fn the_binary_exits_2_on_bad_files() {
    let dir = Scratch::new("bad");
    for (case, text, expected) in bad_files() {
        let path = dir.write("bad.csv", &text);
        let out = omni(&["calibrate", "wheels", path.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{case}: {}", stderr(&out));
        let path_text = path.display().to_string();
        let expected = expected.replacen("bad.csv", &path_text, 1);
        assert!(stderr(&out).contains(&expected), "{case}: {}", stderr(&out));
    }
    let out = omni(&["calibrate", "wheels", "/nonexistent/wheels.csv"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("/nonexistent/wheels.csv: cannot read"), "{}", stderr(&out));
}

/// Every line the same except `gain_rad_s_per_duty = ...` and `dead_zone_duty = ...` inside
/// the four wheel tables, which must keep their indentation and trailing comment.
fn assert_only_values_changed(before: &str, after: &str, expected: &[WheelUpdate]) {
    let (b, a): (Vec<&str>, Vec<&str>) =
        (before.split('\n').collect(), after.split('\n').collect());
    assert_eq!(b.len(), a.len(), "line count changed:\n{after}");
    let mut table = String::new();
    let mut changed = 0;
    for (old, new) in b.iter().zip(&a) {
        if old.trim_start().starts_with('[') {
            table = old.trim().trim_matches(['[', ']']).to_owned();
        }
        let key = old.split('=').next().unwrap_or("").trim();
        let update = expected.iter().find(|u| table == format!("wheels.{}", u.wheel));
        match (update, key) {
            (Some(u), "gain_rad_s_per_duty" | "dead_zone_duty") => {
                let want = if key == "gain_rad_s_per_duty" {
                    u.gain_rad_s_per_duty
                } else {
                    u.dead_zone_duty
                };
                let (old_prefix, old_rest) = old.split_once('=').unwrap();
                let (new_prefix, new_rest) = new.split_once('=').unwrap();
                assert_eq!(old_prefix, new_prefix);
                let old_comment = old_rest.find('#').map(|i| &old_rest[i..]);
                let new_comment = new_rest.find('#').map(|i| &new_rest[i..]);
                assert_eq!(old_comment, new_comment, "comment lost: {new}");
                let value: f64 = new_rest.split('#').next().unwrap().trim().parse().unwrap();
                assert_eq!(value, want, "{new}");
                changed += 1;
            }
            _ => assert_eq!(old, new, "a line that must not change did"),
        }
    }
    assert_eq!(changed, 2 * expected.len());
}

#[test]
fn write_keeps_the_rest_of_robot_toml_byte_identical() {
    let dir = Scratch::new("write");
    let shipped = std::fs::read_to_string(repo().join("configs/robot.toml")).unwrap();
    // The shipped file plus trailing comments on the values, which must survive.
    let commented = shipped
        .replacen("dead_zone_duty = 0.0\n", "dead_zone_duty = 0.0 # not measured yet\n", 1)
        .replacen(
            "gain_rad_s_per_duty = 0.141124\n",
            "gain_rad_s_per_duty   =   0.141124   # seed\n",
            1,
        );
    for (name, before) in [("shipped", shipped.clone()), ("commented", commented)] {
        let robot = dir.write(&format!("{name}.toml"), &before);
        let csv = dir.write("wheels.csv", &revolutions_csv(&mut Noise(0xca1_0003)));
        let out = omni(&[
            "calibrate",
            "wheels",
            csv.to_str().unwrap(),
            "--write",
            robot.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let after = std::fs::read_to_string(&robot).unwrap();

        let data = parse_wheel_csv("wheels.csv", &std::fs::read_to_string(&csv).unwrap()).unwrap();
        let updates: Vec<WheelUpdate> =
            fit_wheels(&data).unwrap().iter().map(WheelUpdate::from_result).collect();
        assert_only_values_changed(&before, &after, &updates);

        let config: RobotConfig = omni_mecanum::config::parse(name, &after).unwrap();
        for (w, u) in config.wheels.all().iter().zip(&updates) {
            assert_eq!(w.gain_rad_s_per_duty, u.gain_rad_s_per_duty);
            assert_eq!(w.dead_zone_duty, u.dead_zone_duty);
        }
        assert_eq!(config.wheels.all().map(|w| w.port), [3, 2, 11, 10], "wiring untouched");
    }
}

#[test]
fn write_updates_only_the_measured_wheels_and_adds_a_missing_dead_zone() {
    let shipped = std::fs::read_to_string(repo().join("configs/robot.toml")).unwrap();
    // dead_zone_duty is optional in robot.toml: drop fr's.
    let fr_start = shipped.find("[wheels.fr]").unwrap();
    let dz = fr_start + shipped[fr_start..].find("dead_zone_duty = 0.0\n").unwrap();
    let without = format!("{}{}", &shipped[..dz], &shipped[dz + "dead_zone_duty = 0.0\n".len()..]);
    let updates =
        [WheelUpdate { wheel: Wheel::FrontRight, gain_rad_s_per_duty: 0.15, dead_zone_duty: 30.0 }];
    let after = update_robot_toml("robot.toml", &without, &updates).unwrap();
    let config: RobotConfig = omni_mecanum::config::parse("robot.toml", &after).unwrap();
    assert_eq!(config.wheels.fr.dead_zone_duty, 30.0);
    assert_eq!(config.wheels.fr.gain_rad_s_per_duty, 0.15);
    assert_eq!(config.wheels.fl.gain_rad_s_per_duty, 0.141124);
    assert!(after.starts_with(&without[..fr_start]), "everything before [wheels.fr] kept");
}

#[test]
fn write_refuses_a_bad_robot_toml_and_leaves_it_alone() {
    let dir = Scratch::new("write-bad");
    let bad = "[geometry]\nwheel_radius_m = -1.0\n";
    let robot = dir.write("robot.toml", bad);
    let csv = dir.write("wheels.csv", &revolutions_csv(&mut Noise(0xca1_0004)));
    let out =
        omni(&["calibrate", "wheels", csv.to_str().unwrap(), "--write", robot.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("robot.toml"), "{}", stderr(&out));
    assert_eq!(std::fs::read_to_string(&robot).unwrap(), bad);

    // A fit the robot.toml cannot hold (dead zone >= max_duty) is refused before writing.
    let shipped = std::fs::read_to_string(repo().join("configs/robot.toml")).unwrap();
    let small = shipped.replacen("max_duty = 255", "max_duty = 40", 1);
    let updates =
        [WheelUpdate { wheel: Wheel::FrontLeft, gain_rad_s_per_duty: 0.14, dead_zone_duty: 50.0 }];
    let err = format!("{:#}", update_robot_toml("robot.toml", &small, &updates).unwrap_err());
    assert!(err.contains("wheels.fl.dead_zone_duty") && err.contains("nothing written"), "{err}");
}

#[test]
fn the_figure_has_one_marker_per_point() {
    let data = parse_wheel_csv("w.csv", &revolutions_csv(&mut Noise(0xca1_0005))).unwrap();
    let results = fit_wheels(&data).unwrap();
    let svg = wheels_svg(&results).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<circle").count(), data.points.len());
    for wheel in Wheel::ALL {
        assert!(svg.contains(&format!("{wheel}: gain")), "panel for {wheel}");
    }
    // Three pieces of eq. (1) and one affine line per wheel.
    assert!(svg.matches("<polyline").count() >= 4 * 2, "model lines drawn");

    // Through the binary, and with a wheel missing: its panel says so.
    let dir = Scratch::new("plot");
    let text: String = revolutions_csv(&mut Noise(0xca1_0006))
        .lines()
        .filter(|l| !l.starts_with("rr,"))
        .map(|l| format!("{l}\n"))
        .collect();
    let csv = dir.write("wheels.csv", &text);
    let svg_path = dir.0.join("fit.svg");
    let out =
        omni(&["calibrate", "wheels", csv.to_str().unwrap(), "--plot", svg_path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    assert_eq!(svg.matches("<circle").count(), 60);
    assert!(svg.contains("rr: no data"));
}

#[test]
fn the_shipped_examples_fit() {
    for name in ["wheels_revolutions.csv", "wheels_omega.csv"] {
        let path = repo().join("configs/calibration").join(name);
        let text = std::fs::read_to_string(&path).unwrap();
        let data = parse_wheel_csv(name, &text).unwrap();
        let results = fit_wheels(&data).unwrap();
        assert_eq!(results.len(), 4, "{name}");
        for r in &results {
            let gain = r.fit.dead_zone.gain_rad_s_per_duty;
            assert!((0.1..0.2).contains(&gain), "{name} {}: {gain}", r.wheel);
        }
    }
}
