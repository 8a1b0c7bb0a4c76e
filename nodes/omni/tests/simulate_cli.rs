//! `omni simulate` as a user runs it: the table, the JSON object, the trajectory CSV, the plot,
//! and one clear error line with exit code 2 for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn omni(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_omni"))
        .args(args)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .output()
        .expect("cannot run omni")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh directory for one test's files.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("omni-simulate-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn triple(v: &serde_json::Value) -> [f64; 3] {
    let a = v.as_array().expect("an array");
    assert_eq!(a.len(), 3);
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

#[test]
fn json_is_one_object_of_the_documented_shape() {
    let out = omni(&["simulate", "--course", "configs/courses/seed-sim.toml", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert_eq!(text.trim().lines().count(), 1, "one line: {text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    let mut sorted = keys.clone();
    sorted.sort();
    assert_eq!(sorted, ["final", "sim_time_s", "steps", "wall_time_s", "waypoints"]);
    let waypoints = v["waypoints"].as_array().unwrap();
    assert_eq!(waypoints.len(), 6);
    let mut steps = 0;
    for w in waypoints {
        let mut k: Vec<&str> = w.as_object().unwrap().keys().map(String::as_str).collect();
        k.sort();
        assert_eq!(k, ["estimate", "goal", "reached", "settled", "steps", "truth"]);
        assert_eq!(w["reached"], true);
        let mut k: Vec<&str> =
            w["settled"].as_object().unwrap().keys().map(String::as_str).collect();
        k.sort();
        assert_eq!(k, ["estimate", "truth"], "where the robot stood when the planner moved on");
        triple(&w["settled"]["estimate"]);
        triple(&w["settled"]["truth"]);
        let (goal, truth) = (triple(&w["goal"]), triple(&w["truth"]));
        assert!((goal[0] - truth[0]).hypot(goal[1] - truth[1]) < 0.01);
        triple(&w["estimate"]);
        steps += w["steps"].as_u64().unwrap();
    }
    assert_eq!(triple(&waypoints[1]["goal"]), [-1.0, 1.0, 1.57]);
    let total = v["steps"].as_u64().unwrap();
    assert!(total > steps, "the total counts every tick");
    assert!((v["sim_time_s"].as_f64().unwrap() - total as f64 * 0.05).abs() < 1e-9);
    assert!(v["wall_time_s"].as_f64().unwrap() > 0.0);
    triple(&v["final"]["estimate"]);
    triple(&v["final"]["truth"]);
}

#[test]
fn the_table_has_a_row_per_waypoint_and_defaults_work_anywhere() {
    // No file given at all: the built-in seed course, default controller, seed robot.
    let out = Command::new(env!("CARGO_BIN_EXE_omni"))
        .args(["simulate", "--plant", "configs/plants/realistic.toml"])
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let rows: Vec<&str> =
        text.lines().filter(|l| l.trim_start().starts_with(char::is_numeric)).collect();
    assert!(rows.len() >= 6, "{text}");
    assert!(text.contains("drift cm") && text.contains("final:"), "{text}");
    assert!(!text.contains("drift 0.00 cm"), "the realistic plant drifts: {text}");
    let elsewhere = scratch("anywhere");
    let out = Command::new(env!("CARGO_BIN_EXE_omni"))
        .args(["simulate", "--controller", "/nonexistent/nowhere.toml"])
        .current_dir(&elsewhere)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(env!("CARGO_BIN_EXE_omni"))
        .args(["simulate"])
        .current_dir(&elsewhere)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("<built-in configs/courses/seed-sim.toml>"), "{}", stdout(&out));
    let _ = std::fs::remove_dir_all(&elsewhere);
}

#[test]
fn trajectory_csv_and_plot() {
    let dir = scratch("trajectory");
    let csv = dir.join("run.csv");
    let svg = dir.join("run.svg");
    let out = omni(&[
        "simulate",
        "--course",
        "configs/courses/seed-robot.toml",
        "--controller",
        "configs/controller/seed.toml",
        "--json",
        "--trajectory",
        csv.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(
            "t,x,y,theta,truth_x,truth_y,truth_theta,vx,vy,wz,duty_fl,duty_fr,duty_rl,duty_rr,\
             sigma_xy_m,sigma_theta_rad"
        )
    );
    let rows: Vec<Vec<f64>> =
        lines.map(|l| l.split(',').map(|f| f.parse::<f64>().unwrap()).collect()).collect();
    assert_eq!(rows.len() as u64, v["steps"].as_u64().unwrap(), "one row per step");
    assert!(rows.iter().all(|r| r.len() == 16));
    assert_eq!(rows[0][0], 0.0);
    assert!((rows[1][0] - 0.05).abs() < 1e-9);
    // The first step drives toward (-0.4, 0): backward, duties all negative.
    assert!(rows[0][7] < 0.0 && rows[0][10..14].iter().all(|&d| d < 0.0), "{:?}", rows[0]);
    // Dead reckoning from a start known to 1 cm: the sigma only grows.
    assert_eq!((rows[0][14], rows[0][15]), (0.01, 0.017453));
    assert!(rows.last().unwrap()[14] > 0.01);
    // Plotting is another module's job; the file is there and is an SVG.
    let plot = std::fs::read_to_string(&svg).unwrap();
    assert!(plot.contains("<svg"), "not an SVG");
    let _ = std::fs::remove_dir_all(&dir);
}

fn assert_bad_input(args: &[&str], expect: &[&str]) {
    let out = omni(args);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
    let err = stderr(&out);
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    for e in expect {
        assert!(err.contains(e), "{args:?}: {err:?} lacks {e:?}");
    }
    assert!(stdout(&out).is_empty());
}

#[test]
fn bad_input_is_one_clear_line_and_exit_code_2() {
    let dir = scratch("bad");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let missing = dir.join("missing.toml");
    assert_bad_input(
        &["simulate", "--course", missing.to_str().unwrap()],
        &["missing.toml", "cannot read"],
    );
    let empty = write("empty.toml", "# nothing\nwaypoints = []\n");
    assert_bad_input(
        &["simulate", "--course", &empty],
        &["empty.toml:2: waypoints:", "no waypoints"],
    );
    let nan = write("nan.toml", "waypoints = [\n  [1, 0, 0],\n  [nan, 0, 0],\n]\n");
    assert_bad_input(&["simulate", "--course", &nan], &["nan.toml:3: waypoints.1:", "NaN"]);
    let unknown = write("unknown.toml", "waypoints = [[1, 0, 0]]\ndwell = 1\n");
    assert_bad_input(
        &["simulate", "--course", &unknown],
        &["unknown.toml:2:", "unknown field `dwell`"],
    );
    let malformed = write("malformed.toml", "waypoints = [[1, 0, 0]\n");
    assert_bad_input(&["simulate", "--course", &malformed], &["malformed.toml:"]);
    let controller = write("c.toml", "dt_s = 0.05\n[gains]\nk_rho = 1\nk_alpha = 1\nk_beta = 1\n");
    assert_bad_input(&["simulate", "--controller", &controller], &["c.toml", "missing field"]);
    let plant = write("p.toml", "[noise]\nomega_rel = -1\n");
    assert_bad_input(&["simulate", "--plant", &plant], &["p.toml:2: noise.omega_rel:"]);
    assert_bad_input(&["simulate", "--dt", "0"], &["--dt"]);
    assert_bad_input(&["simulate", "--dt", "NaN"], &["--dt"]);
    assert_bad_input(&["simulate", "--loops", "0"], &["--loops"]);
    let forever = write("forever.toml", "waypoints = [[1, 0, 0]]\nloops = 0\n");
    assert_bad_input(&["simulate", "--course", &forever], &["forever.toml", "loops = 0"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_course_that_cannot_finish_says_so() {
    // 1 s of simulated time is not enough for the seed course: results, then exit code 1.
    let out = omni(&["simulate", "--json", "--max-time", "1"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("did not finish"), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(v["waypoints"][0]["reached"], false);
    assert_eq!(v["steps"], 20);
}

/// With a map the JSON adds the landmarks and what the detections came to; closed, the loop
/// brings the realistic plant's truth back onto the goal, where dead reckoning is far off.
#[test]
fn a_map_closes_the_loop_and_the_json_says_what_the_camera_gave() {
    let base = [
        "simulate",
        "--course",
        "configs/courses/closed-loop.toml",
        "--plant",
        "configs/plants/realistic.toml",
        "--json",
    ];
    let open = omni(&base);
    assert!(open.status.success(), "{}", stderr(&open));
    let open: serde_json::Value = serde_json::from_str(&stdout(&open)).unwrap();
    assert!(open.get("landmarks").is_none(), "no map, no landmarks: {open}");
    let closed = omni(&[&base[..], &["--map", "configs/maps/closed-loop.toml"]].concat());
    assert!(closed.status.success(), "{}", stderr(&closed));
    let closed: serde_json::Value = serde_json::from_str(&stdout(&closed)).unwrap();
    let off = |v: &serde_json::Value| {
        let t = triple(&v["final"]["truth"]);
        t[0].hypot(t[1])
    };
    assert!(
        off(&open) > 0.1 && off(&closed) < 0.02,
        "open {} m, closed {} m",
        off(&open),
        off(&closed)
    );
    let landmarks = closed["landmarks"].as_array().unwrap();
    assert_eq!(landmarks.len(), 7);
    for l in landmarks {
        assert_eq!(l["estimate"], l["truth"], "a known map: {l}");
    }
    assert!(closed["detections_used"].as_u64().unwrap() > 100, "{closed}");
    assert!(closed["detections_rejected"].as_u64().is_some());
}

/// `--slam` starts with no map, builds it, and writes it where `--map` loads it from.
#[test]
fn slam_builds_a_map_that_loads_with_map() {
    let dir = scratch("slam");
    let written = dir.join("built.toml");
    let out = omni(&[
        "simulate",
        "--course",
        "configs/courses/closed-loop.toml",
        "--map",
        "configs/maps/closed-loop.toml",
        "--slam",
        "--write-map",
        written.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let mut mapped = 0;
    for l in v["landmarks"].as_array().unwrap() {
        if let Some(e) = l["estimate"].as_array() {
            let (t, e) = (l["truth"].as_array().unwrap(), e);
            let d = (e[0].as_f64().unwrap() - t[0].as_f64().unwrap())
                .hypot(e[1].as_f64().unwrap() - t[1].as_f64().unwrap());
            assert!(d < 0.05, "landmark {} mapped {d} m off", l["id"]);
            mapped += 1;
        }
    }
    assert!(mapped >= 4, "{v}");
    let again = omni(&[
        "simulate",
        "--course",
        "configs/courses/closed-loop.toml",
        "--map",
        written.to_str().unwrap(),
    ]);
    assert!(again.status.success(), "the written map loads: {}", stderr(&again));
    let text = std::fs::read_to_string(&written).unwrap();
    assert_eq!(text.matches("[[landmark]]").count(), mapped, "{text}");
    // SLAM in simulation needs the landmarks the camera sees: clap's usage error, exit 2.
    let out = omni(&["simulate", "--slam"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--map <FILE>"), "{}", stderr(&out));
}

/// The plot's landmark layers (the tags, the camera's field of view, the covariance ellipses;
/// SLAM's estimates with `--slam`) are drawn with a map, and without one the plot has none.
#[test]
fn the_plot_draws_the_landmark_layers_only_with_a_map() {
    let dir = scratch("layers");
    let plot = |name: &str, extra: &[&str]| {
        let svg = dir.join(name);
        let base = [
            "simulate",
            "--course",
            "configs/courses/closed-loop.toml",
            "--plant",
            "configs/plants/realistic.toml",
            "--plot",
            svg.to_str().unwrap(),
        ];
        let out = omni(&[&base[..], extra].concat());
        assert!(out.status.success(), "{}", stderr(&out));
        std::fs::read_to_string(&svg).unwrap()
    };
    let layers = ["camera field of view", "2-sigma position covariance", "landmarks ("];
    let open = plot("open.svg", &[]);
    for absent in layers.iter().chain(&["tag 1"]) {
        assert!(!open.contains(absent), "{absent:?} without a map");
    }
    let closed = plot("closed.svg", &["--map", "configs/maps/closed-loop.toml"]);
    for present in layers.iter().chain(&["landmarks (map)"]) {
        assert!(closed.contains(present), "no {present:?} with a map");
    }
    for id in 1..=6 {
        assert!(closed.contains(&format!("tag {id}")), "no tag {id} in the plot");
    }
    // The ellipses' colour: one path per second of the run (tens), and the legend's.
    assert!(closed.matches("stroke=\"#9467BD\"").count() > 10);
    assert!(!closed.contains("SLAM"));
    let slam = plot("slam.svg", &["--map", "configs/maps/closed-loop.toml", "--slam"]);
    assert!(slam.contains("landmarks (true)") && slam.contains("landmarks (SLAM estimate)"));
    let _ = std::fs::remove_dir_all(&dir);
}
