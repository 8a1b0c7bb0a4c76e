//! `omni demo --json` says what it counts: per waypoint the controller's status reports while
//! driving (`statuses`), never `omni simulate`'s tick count under the same name, and no
//! refusal count it does not know (issue 18).

use std::time::Duration;

use omni_tests::{free_port, run, unique_robot, workspace};

#[test]
fn the_demo_reports_statuses_and_nothing_it_does_not_know() {
    let robot = unique_robot("demo-json");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let plot = workspace().join("target").join("omni-tests").join(format!("{robot}.svg"));
    std::fs::create_dir_all(plot.parent().unwrap()).unwrap();
    let (code, out, err) = run(
        &[
            "demo",
            "--json",
            "--no-record",
            "--course",
            "tests/data/short-course.toml",
            "--plot",
            plot.to_str().unwrap(),
            "--robot",
            &robot,
            "--connect",
            &endpoint,
        ],
        Duration::from_secs(120),
    );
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
    let _ = std::fs::remove_file(&plot);
}
