//! `configs/launch/emulated.toml`: the whole stack on the real motor bridge, the MegaPi
//! emulator's plant standing in for the robot, completes a short course.

use std::time::Duration;

use omni_protocol::{PoseEstimate, Topic};
use omni_runtime::Node;
use omni_tests::{free_port, spawn, unique_robot, workspace};

const COURSE: &str = "tests/data/short-course.toml";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_emulated_launch_completes_a_short_course() {
    let shipped =
        std::fs::read_to_string(workspace().join("configs/launch/emulated.toml")).unwrap();
    let dir = workspace().join("target").join("omni-tests");
    std::fs::create_dir_all(&dir).unwrap();
    let robot = unique_robot("emulated");
    let link = dir.join(format!("{robot}-megapi"));
    // The shipped file with this test's own pty link and the short course.
    let file = shipped.replace("/tmp/omni-megapi", &link.to_string_lossy()).replace(
        "\"planner\", \"--wait-for\"",
        &format!("\"planner\", \"--course\", \"{COURSE}\", \"--wait-for\""),
    );
    assert_ne!(file, shipped);
    assert!(file.contains(COURSE), "the planner line of emulated.toml changed: update this test");
    let path = dir.join(format!("{robot}.toml"));
    std::fs::write(&path, &file).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut launch = spawn(
        "launch",
        &["launch", &path.to_string_lossy(), "--robot", &robot, "--connect", &endpoint],
        &[],
    );

    let args = omni_runtime::CommonArgs {
        robot: omni_tests::RobotName::new(&robot).unwrap(),
        zenoh: omni_runtime::ZenohArgs { connect: vec![endpoint.clone()], ..Default::default() },
    };
    let node = Node::start("watch", &args).await.unwrap();
    let truth = node.latest_on::<PoseEstimate>(Topic::SimTruth).await.unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
    let status = loop {
        if let Some(status) = launch.wait_exit(Duration::ZERO) {
            break status;
        }
        assert!(tokio::time::Instant::now() < deadline, "the course did not finish");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let log = launch.log();
    assert!(status.success(), "omni launch: {status}\n{log}");
    assert!(log.contains("course done"), "{log}");
    assert!(
        log.contains("[motor-bridge]") && log.contains("port open; zeroing the motors"),
        "{log}"
    );
    assert!(log.contains("motors zeroed, port closed"), "the bridge zeroed on the way out: {log}");
    // The plant behind the emulated board (the truth, not the estimate) ended at the last
    // waypoint: the duties on the wire really drove the course.
    let end = truth.peek().expect("the emulator published the true pose").msg.pose;
    assert!((end.x - 0.0).hypot(end.y - 0.1) < 0.05 && end.theta.abs() < 0.05, "ended at {end:?}");
    node.close("test").await;
    let _ = std::fs::remove_file(&path);
}
