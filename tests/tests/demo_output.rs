//! `omni demo --json` says what it counts: per waypoint the controller's status reports while
//! driving (`statuses`), never `omni simulate`'s tick count under the same name, and no
//! refusal count it does not know (issue 18). Its plot draws the map's layers (the tags, the
//! camera's field of view, covariance ellipses) with `--map`, and none without (issue 14).

use std::time::Duration;

use omni_tests::{free_port, run, unique_robot, workspace};

/// `omni demo` on the short course with `extra` flags: its exit code, stdout and stderr, and
/// the plot it wrote (SVG; empty when none).
fn demo(prefix: &str, extra: &[&str]) -> (Option<i32>, String, String, String) {
    demo_as(&unique_robot(prefix), extra)
}

/// [`demo`] as robot `robot` (with `--robots`, the robots' names' prefix).
fn demo_as(robot: &str, extra: &[&str]) -> (Option<i32>, String, String, String) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let plot = workspace().join("target").join("omni-tests").join(format!("{robot}.svg"));
    std::fs::create_dir_all(plot.parent().unwrap()).unwrap();
    let base = [
        "demo",
        "--no-record",
        "--course",
        "tests/data/short-course.toml",
        "--plot",
        plot.to_str().unwrap(),
        "--robot",
        robot,
        "--connect",
        &endpoint,
    ];
    let (code, out, err) = run(&[&base[..], extra].concat(), Duration::from_secs(180));
    let svg = std::fs::read_to_string(&plot).unwrap_or_default();
    let _ = std::fs::remove_file(&plot);
    (code, out, err, svg)
}

#[test]
fn the_demo_reports_statuses_and_nothing_it_does_not_know() {
    let (code, out, err, svg) = demo("demo-json", &["--json"]);
    assert_eq!(code, Some(0), "omni demo failed:\n{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    assert!(v.get("refused").is_none(), "the demo cannot know refusals yet: {v}");
    assert!(v.get("steps").is_none(), "`steps` means control ticks (omni simulate): {v}");
    let waypoints = v["waypoints"].as_array().expect("waypoints");
    assert_eq!(waypoints.len(), 3);
    let mut sum = 0;
    for w in waypoints {
        assert!(w.get("steps").is_none(), "{w}");
        let statuses = w["statuses"].as_u64().expect("statuses per waypoint");
        assert_eq!(w["reached"], true, "{w}");
        assert!(statuses > 0, "a reached waypoint was driven to: {w}");
        sum += statuses;
    }
    // The total counts every status report, holds and dwell included.
    assert!(v["statuses"].as_u64().expect("total statuses") >= sum, "{v}");
    assert!(svg.contains("<svg"), "the demo wrote its plot");
    for layer in ["tag ", "camera field of view", "2-sigma position covariance", "landmarks ("] {
        assert!(!svg.contains(layer), "{layer:?} in the plot of a run without a map");
    }
}

#[test]
fn with_a_map_the_demo_plot_draws_the_tags_the_camera_and_the_covariance() {
    let (code, _out, err, svg) = demo("demo-map", &["--map", "configs/maps/closed-loop.toml"]);
    assert_eq!(code, Some(0), "omni demo failed:\n{err}");
    assert!(svg.contains("<svg"), "the demo wrote its plot");
    for id in 1..=6 {
        assert!(svg.contains(&format!("tag {id}")), "no tag {id} in the plot");
    }
    for layer in ["camera field of view", "2-sigma position covariance", "landmarks (map)"] {
        assert!(svg.contains(layer), "no {layer:?} in the plot");
    }
    // The ellipses' colour: the legend's and one a second of the estimator's `state/pose`.
    assert!(svg.matches("stroke=\"#9467BD\"").count() > 3, "too few covariance ellipses");
}

/// `omni demo --robots 3`: three robots on one router, each its own four node processes and
/// its own shifted course; each finishes, and the JSON says so robot by robot.
#[test]
fn three_robots_share_one_router_and_each_finishes_its_own_course() {
    let prefix = unique_robot("fleet").replace('-', "_");
    let (code, out, err, svg) = demo_as(&prefix, &["--robots", "3", "--json"]);
    assert_eq!(code, Some(0), "omni demo --robots 3 failed:\n{out}\n{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    let robots = v["robots"].as_array().expect("one entry per robot");
    let names: Vec<&str> = robots.iter().map(|r| r["robot"].as_str().unwrap()).collect();
    assert_eq!(names, [format!("{prefix}1"), format!("{prefix}2"), format!("{prefix}3")]);
    let mut first_goals = Vec::new();
    for r in robots {
        let waypoints = r["waypoints"].as_array().unwrap();
        assert!(waypoints.iter().all(|w| w["reached"] == true), "{r}");
        first_goals.push(waypoints[0]["goal"].clone());
    }
    // Shifted apart: no two robots were sent to the same place (exit 0: every one finished).
    assert_ne!(first_goals[0], first_goals[1]);
    assert_ne!(first_goals[1], first_goals[2]);
    assert!(svg.contains("3 robots"), "the plot's title names the fleet");
}
