//! The simulated camera across processes: `omni simulator --map` publishes `sense/landmarks`
//! at the camera's rate, each frame late by the camera's latency after its capture stamp, with
//! the tags in view from where the robot stands (the robot parked: the simulator idles at 5 Hz,
//! but wakes for every image).

use std::f64::consts::PI;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use omni_landmarks::LandmarkMap;
use omni_mecanum::RobotConfig;
use omni_mecanum::config::load;
use omni_protocol::{LandmarkDetections, Pose2};
use omni_runtime::Node;
use omni_simulator::{PlantConfig, SimCamera};
use omni_tests::{Stack, workspace};

const MAP: &str = "configs/maps/closed-loop.toml";
const PLANT: &str = "configs/plants/realistic.toml";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_simulator_publishes_what_its_camera_sees_at_its_rate_and_latency() {
    let mut stack = Stack::new("camera");
    stack.node("simulator", &["--map", MAP, "--plant", PLANT]);
    let frames: Arc<Mutex<Vec<(Instant, LandmarkDetections)>>> = Arc::default();
    let node = Node::start("watch", &stack.client_args()).await.unwrap();
    let _sub = {
        let frames = frames.clone();
        node.subscribe::<LandmarkDetections>(
            move |r| frames.lock().unwrap().push((r.received, r.msg)),
            |_, e| panic!("undecodable sense/landmarks: {e}"),
        )
        .await
        .unwrap()
    };
    // 40 frames: 4 s at 10 Hz once the simulator is up.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while frames.lock().unwrap().len() < 40 {
        let log = stack.proc("simulator").unwrap().log();
        assert!(
            tokio::time::Instant::now() < deadline,
            "{} frames on sense/landmarks in 30 s\n{log}",
            frames.lock().unwrap().len()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let frames = frames.lock().unwrap().clone();
    let log = stack.proc("simulator").unwrap().log();
    assert!(log.contains("camera: 7 landmarks of configs/maps/closed-loop.toml"), "{log}");

    // The rate, by the capture stamps (the simulator's clock) and by arrival (ours). A stall of
    // the simulator on a loaded machine (a tick more than half a period late restarts the
    // camera's schedule) stretches the span of 40 frames, not the period between the frames on
    // schedule: loop runs measured 8.9 Hz over the span at load 3, and 11 of 39 gaps stalled
    // at load 6.5. So the gaps under 1.5 periods are the schedule (their mean telescopes to the
    // period, whatever the 50 Hz ticks' jitter), and ten of them at least make the mean.
    let gaps: Vec<f64> = frames
        .windows(2)
        .map(|w| (w[1].1.capture_stamp_ns - w[0].1.capture_stamp_ns) as f64 * 1e-9)
        .collect();
    let on_schedule: Vec<f64> = gaps.iter().copied().filter(|g| *g < 0.15).collect();
    assert!(on_schedule.len() >= 10, "captures off schedule: {gaps:?}");
    let period_s = on_schedule.iter().sum::<f64>() / on_schedule.len() as f64;
    assert!((0.095..=0.107).contains(&period_s), "{period_s} s between captures: {gaps:?}");
    let mut arrivals: Vec<f64> =
        frames.windows(2).map(|w| (w[1].0 - w[0].0).as_secs_f64()).collect();
    arrivals.sort_by(f64::total_cmp);
    let median_s = arrivals[arrivals.len() / 2];
    assert!((0.05..=0.2).contains(&median_s), "median {median_s} s between arrivals");
    for w in frames.windows(2) {
        let gap_s = (w[1].1.capture_stamp_ns - w[0].1.capture_stamp_ns) as f64 * 1e-9;
        let seq = (w[0].1.header.seq, w[1].1.header.seq);
        assert!(seq.1 == seq.0 + 1, "a frame was lost: seq {seq:?}");
        // Never closer than half a period (a late tick restarts the camera's schedule).
        assert!((0.05 - 1e-3..0.5).contains(&gap_s), "images {gap_s} s apart");
    }
    // Each published the camera's latency (0.1 s, at the simulator's 50 Hz ticks) after its
    // capture, never before.
    let late_s: Vec<f64> = frames
        .iter()
        .map(|(_, f)| (f.header.stamp_ns - f.capture_stamp_ns) as f64 * 1e-9)
        .collect();
    assert!(late_s.iter().all(|l| *l >= 0.1 - 1e-3), "published early: {late_s:?}");
    let mean = late_s.iter().sum::<f64>() / late_s.len() as f64;
    assert!((0.1..0.2).contains(&mean), "published {mean} s after the capture on average");

    // The tags in view from the start (the origin, facing +x), as the plant's camera sees
    // them; each detected at least once, and nothing else, near where it is.
    let robot: RobotConfig = load(&workspace().join("configs/robot.toml")).unwrap();
    let plant: PlantConfig = load(&workspace().join(PLANT)).unwrap();
    let map: LandmarkMap = load(&workspace().join(MAP)).unwrap();
    let camera = SimCamera::for_robot(&robot, &plant, &map);
    let in_view: Vec<_> = camera.visible(Pose2::default()).collect();
    assert!(!in_view.is_empty());
    for (_, f) in &frames {
        for d in &f.detections {
            let (_, exact) = in_view
                .iter()
                .find(|(l, _)| l.id == d.id)
                .unwrap_or_else(|| panic!("tag {} is not in view from the start: {f:?}", d.id));
            assert!((d.range_m - exact.range_m).abs() < 5.0 * d.sigma_range_m, "{d:?} {exact:?}");
            let bearing = (d.bearing_rad - exact.bearing_rad + PI).rem_euclid(2.0 * PI) - PI;
            assert!(bearing.abs() < 5.0 * d.sigma_bearing_rad, "{d:?} {exact:?}");
            assert!(d.sigma_range_m > 0.0 && d.sigma_bearing_rad > 0.0 && d.sigma_yaw_rad > 0.0);
        }
    }
    for (l, _) in &in_view {
        let seen = frames.iter().filter(|(_, f)| f.detections.iter().any(|d| d.id == l.id)).count();
        // 5 % dropouts: missing from more than a fifth of the frames would be another fault.
        assert!(seen as f64 >= 0.8 * frames.len() as f64, "tag {} in {seen} frames", l.id);
    }
    node.close("done").await;
}

/// The loop closed across processes: the simulator (realistic plant, its camera seeing the
/// closed-loop map), the estimator localizing against the same map, the controller and the
/// planner on the closed-loop course, all with the plant's calibrated robot model (its dead
/// zones: the controller widens its heading band to what the drive can stop in, and says so).
/// Dead reckoning ends centimetres (uncalibrated: tens of centimetres) from where it was sent on
/// this plant (BENCHMARKS.md, "Closing the loop"); fused, the truth ends on the goal.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_estimator_fusing_the_camera_brings_the_robot_back_to_its_goal() {
    let mut stack = Stack::new("closed-loop");
    let robot = ["--robot-config", "configs/plants/realistic-robot.toml"];
    stack.node("simulator", &[&["--map", MAP, "--plant", PLANT][..], &robot].concat());
    stack.node("estimator", &[&["--map", MAP][..], &robot].concat());
    stack.node("controller", &robot);
    let course = "configs/courses/closed-loop.toml";
    stack.node("planner", &["--course", course, "--wait-for", "simulator,estimator,controller"]);
    let node = Node::start("watch", &stack.client_args()).await.unwrap();
    let truth = node.latest_on::<omni_protocol::PoseEstimate>(omni_protocol::Topic::SimTruth);
    let truth = truth.await.unwrap();
    let planner = stack.proc("planner").unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
    let status = loop {
        if let Some(status) = planner.wait_exit(Duration::ZERO) {
            break status;
        }
        assert!(tokio::time::Instant::now() < deadline, "the course did not finish");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(status.success(), "planner: {status}\n{}", planner.log());
    // At rest on the last goal, the origin.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    let end = loop {
        let t = truth.peek().expect("the truth").msg;
        if t.twist.is_zero() || tokio::time::Instant::now() > deadline {
            break t.pose;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let (xy_m, th_rad) = (end.x.hypot(end.y), omni_mecanum::wrap_angle(end.theta).abs());
    eprintln!(
        "closed loop across processes: truth {end:?}: {:.2} cm, {:.2} deg",
        xy_m * 100.0,
        th_rad.to_degrees()
    );
    // The final target (2 cm, 1 deg), with room for the scheduling of a loaded machine.
    assert!(xy_m < 0.03 && th_rad < 2f64.to_radians(), "the truth ended at {end:?}");
    // The planner heard the estimator's covariance: a settle ended on a converged estimate
    // (the course's settle_sigma), not on its clock.
    let log = planner.log();
    assert!(log.contains("after its arrival, until the estimate sure to"), "{log}");
    let log = stack.proc("estimator").unwrap().log();
    assert!(log.contains("localizing against 7 landmarks"), "{log}");
    let log = stack.proc("controller").unwrap().log();
    assert!(log.contains("widens the arrival band"), "{log}");
    node.close("test").await;
}
