//! `omni calibrate geometry`: r and lx + ly back from noisy synthetic runs in both formats,
//! warnings when the runs cannot determine one, bad files refused naming the line.

mod calibrate_support;

use std::fmt::Write as _;

use calibrate_support::{Noise, Scratch, omni, repo, stderr, stdout};
use omni::calibrate::geometry::{fit_runs, parse_geometry_csv};
use omni_mecanum::Geometry;
use omni_mecanum::fit::GeometryWarning;
use omni_protocol::Twist2;

const TRUE: Geometry = Geometry { wheel_radius_m: 0.0312, lx_plus_ly_m: 0.1402 };

/// Wheel speeds for a twist with 2 % per-wheel mismatch, and what the robot then really does.
fn drive(twist: Twist2, noise: &mut Noise) -> ([f64; 4], Twist2) {
    let omega = TRUE.inverse(twist).map(|w| w * (1.0 + 0.02 * noise.gaussian()));
    (omega, TRUE.forward(omega))
}

fn cells(omega: [f64; 4]) -> String {
    omega.map(|w| format!("{w:.4}")).join(",")
}

/// Timed runs: distances and angles to +-0.3 % (1.5 m to 5 mm, four turns to 4 degrees),
/// times exact.
fn runs_csv(kinds: &[&str], noise: &mut Noise) -> String {
    let mut out =
        String::from("kind,distance_or_angle,seconds,omega_fl,omega_fr,omega_rl,omega_rr\n");
    for kind in kinds {
        for speed in [0.1, 0.2, 0.3, -0.15, -0.25] {
            let seconds = 6.0;
            let twist = match *kind {
                "straight" => Twist2::new(speed, 0.0, 0.0),
                "sideways" => Twist2::new(0.0, speed, 0.0),
                _ => Twist2::new(0.0, 0.0, 5.0 * speed),
            };
            let (omega, truth) = drive(twist, noise);
            let rate = match *kind {
                "straight" => truth.vx,
                "sideways" => truth.vy,
                _ => truth.wz,
            };
            let measured = rate * seconds * (1.0 + 0.003 * noise.gaussian());
            let _ = writeln!(out, "{kind},{measured:.5},{seconds},{}", cells(omega));
        }
    }
    out
}

/// Measured velocities (motion capture): 1 mm/s and 0.3 % noise; a cell left empty.
fn velocities_csv(noise: &mut Noise) -> String {
    let mut out = String::from("omega_fl,omega_fr,omega_rl,omega_rr,vx,vy,wz\n");
    for k in 0..15 {
        let s = f64::from(k % 5) * 0.05 + 0.1;
        let twist = match k % 3 {
            0 => Twist2::new(s, 0.0, 0.0),
            1 => Twist2::new(0.0, -s, 0.0),
            _ => Twist2::new(0.0, 0.0, 4.0 * s),
        };
        let (omega, truth) = drive(twist, noise);
        let vx = truth.vx + 0.001 * noise.gaussian();
        let vy = truth.vy + 0.001 * noise.gaussian();
        let wz = truth.wz * (1.0 + 0.003 * noise.gaussian());
        let vy = if k == 3 { String::new() } else { format!("{vy:.5}") };
        let _ = writeln!(out, "{},{vx:.5},{vy},{wz:.5}", cells(omega));
    }
    out
}

fn assert_close(what: &str, got: f64, want: f64, trial: usize) {
    assert!((got - want).abs() / want < 0.01, "trial {trial}: {what} {got} vs {want}");
}

#[test]
fn known_geometry_is_recovered_from_both_formats() {
    let mut noise = Noise(0x6e0_0001);
    for trial in 0..20 {
        for text in [
            runs_csv(&["straight", "sideways", "rotation"], &mut noise),
            velocities_csv(&mut noise),
        ] {
            let runs = parse_geometry_csv("g.csv", &text).unwrap();
            let fit = fit_runs("g.csv", &runs, None).unwrap();
            assert_close("r", fit.wheel_radius_m.unwrap().value, TRUE.wheel_radius_m, trial);
            assert_close("lx + ly", fit.lx_plus_ly_m.unwrap().value, TRUE.lx_plus_ly_m, trial);
            assert!(fit.warnings.is_empty(), "trial {trial}: {:?}", fit.warnings);
            assert_eq!(fit.residuals.len(), runs.len());
        }
    }
}

#[test]
fn the_binary_reports_text_and_json() {
    let dir = Scratch::new("geometry");
    let csv = dir.write("g.csv", &runs_csv(&["straight", "rotation"], &mut Noise(0x6e0_0002)));
    let out = omni(&["calibrate", "geometry", csv.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let json: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let r = json["wheel_radius_m"]["value"].as_f64().unwrap();
    assert!((r - TRUE.wheel_radius_m).abs() / TRUE.wheel_radius_m < 0.01, "{json}");
    assert_eq!(json["wheel_radius_m"]["given"], false);
    assert!(json["lx_plus_ly_m"]["std_error"].as_f64().unwrap() > 0.0);
    assert_eq!(json["residuals"].as_array().unwrap().len(), 10);
    assert_eq!(json["residuals"][0]["line"], 2);
    assert_eq!(json["residuals"][0]["kind"], "straight");
    assert!(json["residuals"][0]["vy_m_s"].is_null());
    assert!(json["translation_rms_m_s"].as_f64().unwrap() < 0.01);
    assert_eq!(json["warnings"].as_array().unwrap().len(), 0);

    let out = omni(&["calibrate", "geometry", csv.to_str().unwrap()]);
    assert!(out.status.success());
    let text = stdout(&out);
    assert!(text.contains("10 runs (5 straight, 0 sideways, 5 rotation)"), "{text}");
    assert!(text.contains("r         = 0.03") && text.contains("lx + ly   = 0.1"), "{text}");
    assert!(!text.contains("warning"), "{text}");
}

#[test]
fn missing_kinds_of_run_draw_warnings() {
    let dir = Scratch::new("geometry-warn");
    let mut noise = Noise(0x6e0_0003);

    let translation = dir.write("t.csv", &runs_csv(&["straight", "sideways"], &mut noise));
    let out = omni(&["calibrate", "geometry", translation.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("lx + ly   = undetermined"), "{text}");
    assert!(text.contains("warning: no rotation in the data: lx + ly is undetermined"), "{text}");

    let rotation = dir.write("r.csv", &runs_csv(&["rotation"], &mut noise));
    let out = omni(&["calibrate", "geometry", rotation.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let json: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert!(json["wheel_radius_m"].is_null() && json["lx_plus_ly_m"].is_null(), "{json}");
    let ratio = json["radius_over_length"]["value"].as_f64().unwrap();
    assert!((ratio - TRUE.wheel_radius_m / TRUE.lx_plus_ly_m).abs() / ratio < 0.01);
    assert!(json["warnings"][0].as_str().unwrap().contains("r is undetermined"), "{json}");
    assert!(stderr(&out).contains("warning: no straight or sideways motion"), "{}", stderr(&out));

    // With the radius given, rotations alone give lx + ly.
    let out = omni(&[
        "calibrate",
        "geometry",
        rotation.to_str().unwrap(),
        "--wheel-radius-m",
        &TRUE.wheel_radius_m.to_string(),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let json: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let l = json["lx_plus_ly_m"]["value"].as_f64().unwrap();
    assert!((l - TRUE.lx_plus_ly_m).abs() / TRUE.lx_plus_ly_m < 0.01, "{json}");
    assert_eq!(json["wheel_radius_m"]["given"], true);

    // Library view of the same.
    let runs = parse_geometry_csv("t.csv", &runs_csv(&["straight"], &mut noise)).unwrap();
    let fit = fit_runs("t.csv", &runs, None).unwrap();
    assert_eq!(fit.warnings, vec![GeometryWarning::LengthUndetermined]);
}

#[test]
fn bad_files_are_refused_naming_the_line() {
    let omega = "omega_fl,omega_fr,omega_rl,omega_rr";
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "missing omega column",
            "omega_fl,omega_fr,omega_rl,vx\n1,1,1,0.03\n".into(),
            "g.csv:1: missing column \"omega_rr\"",
        ),
        (
            "no motion columns",
            format!("{omega}\n1,1,1,1\n"),
            "g.csv:1: missing column: the measured motion needs at least one of",
        ),
        (
            "missing seconds",
            format!("kind,distance_or_angle,{omega}\nstraight,1,1,1,1,1\n"),
            "g.csv:1: missing column \"seconds\"",
        ),
        (
            "non-numeric omega",
            format!("{omega},vx\n1,1,1,1,0.03\n1,one,1,1,0.03\n"),
            "g.csv:3: column 2 (omega_fr): \"one\" is not a number",
        ),
        (
            "non-numeric distance",
            format!("# runs\nkind,distance_or_angle,seconds,{omega}\nstraight,far,5,1,1,1,1\n"),
            "g.csv:3: column 2 (distance_or_angle): \"far\" is not a number",
        ),
        (
            "unknown kind",
            format!(
                "kind,distance_or_angle,seconds,{omega}\nstraight,1,5,1,1,1,1\ndiagonal,1,5,1,1,1,1\n"
            ),
            "g.csv:3: column 1 (kind): unknown kind \"diagonal\"",
        ),
        (
            "zero seconds",
            format!("kind,distance_or_angle,seconds,{omega}\nrotation,1,0,1,1,1,1\n"),
            "g.csv:2: column 3 (seconds): 0 is not a positive time",
        ),
        (
            "nothing measured",
            format!("{omega},vx,wz\n1,1,1,1,0.03,\n1,1,1,1,,\n"),
            "g.csv:3: no measured motion",
        ),
        (
            "wheels not turning",
            format!("{omega},vx,wz\n0,0,0,0,0,0\n"),
            "g.csv: the data determines neither r nor lx + ly",
        ),
        (
            "backwards signs",
            format!(
                "kind,distance_or_angle,seconds,{omega}\nstraight,-1,5,6,6,6,6\nstraight,-2,5,12,12,12,12\n"
            ),
            "g.csv: r came out",
        ),
        ("no runs", format!("{omega},vx\n"), "g.csv: no runs"),
    ];
    let dir = Scratch::new("geometry-bad");
    for (case, text, expected) in cases {
        let err = parse_geometry_csv("g.csv", &text)
            .and_then(|runs| fit_runs("g.csv", &runs, None))
            .expect_err(case)
            .to_string();
        assert!(err.contains(expected), "{case}: got {err:?}, expected {expected:?}");

        let path = dir.write("g.csv", &text);
        let out = omni(&["calibrate", "geometry", path.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{case}: {}", stderr(&out));
        let expected = expected.replacen("g.csv", &path.display().to_string(), 1);
        assert!(stderr(&out).contains(&expected), "{case}: {}", stderr(&out));
    }
}

#[test]
fn the_shipped_examples_fit_the_seed_robot() {
    for name in ["geometry_runs.csv", "geometry_velocities.csv"] {
        let text = std::fs::read_to_string(repo().join("configs/calibration").join(name)).unwrap();
        let runs = parse_geometry_csv(name, &text).unwrap();
        let fit = fit_runs(name, &runs, None).unwrap();
        let seed = Geometry::SEED;
        let r = fit.wheel_radius_m.unwrap().value;
        let l = fit.lx_plus_ly_m.unwrap().value;
        assert!((r - seed.wheel_radius_m).abs() / seed.wheel_radius_m < 0.02, "{name}: {r}");
        assert!((l - seed.lx_plus_ly_m).abs() / seed.lx_plus_ly_m < 0.02, "{name}: {l}");
        assert!(fit.warnings.is_empty(), "{name}: {:?}", fit.warnings);
    }
}
