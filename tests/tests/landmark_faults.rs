//! Faults on the landmark side, with real processes on the realistic plant: what a bad or
//! lying detector puts on `sense/landmarks` (garbage, another schema version, an id not in the
//! map, a known tag seen where it cannot be) is refused and counted (`state/map`'s counts)
//! while the course completes on the truth; and a `--slam` estimator killed with -9 mid-course
//! resumes the map it had built (kept beside the wheels, by the simulator) and finishes the
//! course. Both drive with the plant's calibrated robot model. Each case prints its figures
//! (`LANDMARKS <case>: ...`, shown with `--nocapture`).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use omni_landmarks::{CameraMount, Landmark, LandmarkMap, observe};
use omni_mecanum::RobotConfig;
use omni_mecanum::config::load;
use omni_mecanum::se2::wrap_angle;
use omni_protocol::codec::Message as _;
use omni_protocol::{
    Detection, GoalStatus, Header, LandmarkDetections, LandmarkMapState, Pose2, PoseEstimate,
    Topic, encode,
};
use omni_runtime::{Node, Received, Subscriber};
use omni_tests::{Stack, until, workspace};

const MAP: &str = "configs/maps/closed-loop.toml";
const PLANT: &str = "configs/plants/realistic.toml";
const COURSE: &str = "configs/courses/closed-loop.toml";
/// The plant's calibrated model, as a user drives after `omni calibrate wheels`. With the
/// shipped robot.toml (no dead zones) the drive cannot turn the last degree (a small heading
/// correction asks for duties inside the plant's dead zones, and the estimator believes the
/// wheels turned): the final heading then ends up to 1.6 deg off in the lockstep (30 seeds) and
/// 2.19 deg in a loaded loop run, against 0.6 deg calibrated.
const ROBOT: [&str; 2] = ["--robot-config", "configs/plants/realistic-robot.toml"];

fn dist(a: Pose2, b: Pose2) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// Every `state/map` received, with when.
type Maps = Arc<Mutex<Vec<(Instant, LandmarkMapState)>>>;

/// The closed-loop course on the realistic plant, the simulator's camera seeing the map,
/// watched over Zenoh: every truth and pose (matched by stamp: a pose carries the stamp of
/// the wheel state it was integrated through, the truth the same), every map.
struct Course {
    stack: Stack,
    node: Node,
    truths: Subscriber<PoseEstimate>,
    poses: Subscriber<PoseEstimate>,
    status: omni_runtime::Latest<GoalStatus>,
    maps: Maps,
    _maps_sub: omni_runtime::Subscription,
    /// Truth by stamp, and the newest one.
    truth_at: HashMap<u64, Pose2>,
    newest_truth: Option<PoseEstimate>,
    /// (arrival, pose, its error against the truth of its stamp, m).
    matched: Vec<(Instant, Pose2, f64)>,
    _ready: zenoh::liveliness::LivelinessToken,
}

impl Course {
    async fn start(prefix: &str, estimator: &[&str]) -> Course {
        let mut stack = Stack::new(prefix);
        stack.node("simulator", &[&["--map", MAP, "--plant", PLANT][..], &ROBOT].concat());
        stack.node("estimator", &[estimator, &ROBOT].concat());
        stack.node("controller", &ROBOT);
        stack.node(
            "planner",
            &["--course", COURSE, "--wait-for", "simulator,estimator,controller,test"],
        );
        let node = Node::start("watch", &stack.client_args()).await.expect("a test session");
        let truths = node.subscriber_on(Topic::SimTruth).await.expect("subscribe sim/truth");
        let poses = node.subscriber().await.expect("subscribe state/pose");
        let status = node.latest().await.expect("subscribe plan/status");
        let maps: Maps = Arc::default();
        let _maps_sub = {
            let maps = maps.clone();
            node.subscribe::<LandmarkMapState>(
                move |r| maps.lock().unwrap().push((r.received, r.msg)),
                |_, e| panic!("undecodable state/map: {e}"),
            )
            .await
            .expect("subscribe state/map")
        };
        let _ready = node
            .session()
            .liveliness()
            .declare_token(format!("omni/{}/alive/test", stack.robot))
            .await
            .expect("the test's liveliness token");
        Course {
            stack,
            node,
            truths,
            poses,
            status,
            maps,
            _maps_sub,
            truth_at: HashMap::new(),
            newest_truth: None,
            matched: Vec::new(),
            _ready,
        }
    }

    /// Takes in what arrived: truths by stamp, poses matched against them.
    fn drain(&mut self) {
        while let Some(Received { msg, .. }) = self.truths.try_recv() {
            self.truth_at.insert(msg.header.stamp_ns, msg.pose);
            self.newest_truth = Some(msg);
        }
        while let Some(Received { msg, received }) = self.poses.try_recv() {
            if let Some(truth) = self.truth_at.get(&msg.header.stamp_ns) {
                self.matched.push((received, msg.pose, dist(msg.pose, *truth)));
            }
        }
    }

    fn planner_done(&mut self) -> Option<std::process::ExitStatus> {
        self.stack.proc("planner").expect("the planner").wait_exit(Duration::ZERO)
    }

    fn newest_map(&self) -> Option<LandmarkMapState> {
        self.maps.lock().unwrap().last().map(|(_, m)| m.clone())
    }

    /// Waits for the course to complete and the robot to come to rest; the final truth.
    async fn finish(&mut self, case: &str) -> Pose2 {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(150);
        let status = loop {
            self.drain();
            if let Some(status) = self.planner_done() {
                break status;
            }
            if tokio::time::Instant::now() > deadline {
                let status = self.status.peek().map(|s| s.msg);
                let pose = self.matched.last().map(|(_, p, e)| (*p, *e));
                panic!(
                    "{case}: the course did not finish in 150 s; the newest status {status:?}, \
                     truth {:?}, estimate and its error against the truth (m) {pose:?}",
                    self.newest_truth.as_ref().map(|t| t.pose)
                );
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        };
        let log = self.stack.proc("planner").unwrap().log();
        assert!(status.success(), "{case}: planner {status}\n{log}");
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        loop {
            self.drain();
            let at_rest = self.newest_truth.as_ref().is_some_and(|t| t.twist.is_zero());
            if at_rest || tokio::time::Instant::now() > deadline {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        self.newest_truth.as_ref().expect("the truth").pose
    }
}

/// What the test puts on `sense/landmarks`, in three phases.
#[derive(Debug, Default)]
struct Injected {
    garbage: u32,
    other_version: u32,
    unknown_ids: u64,
    far_off: u64,
}

/// The nearest tag of the map to `at`, for a plausible lie about it.
fn nearest(map: &[Landmark], at: Pose2) -> Landmark {
    *map.iter()
        .min_by(|a, b| {
            let d = |l: &Landmark| (l.x_m - at.x).hypot(l.y_m - at.y);
            d(a).total_cmp(&d(b))
        })
        .expect("a map with tags")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_other_versions_and_impossible_detections_are_refused_and_counted() {
    let case = "bad detections on sense/landmarks";
    let mut course = Course::start("lm-garbage", &["--map", MAP]).await;
    let robot: RobotConfig = load(&workspace().join(ROBOT[1])).unwrap();
    let mount: CameraMount = robot.camera.as_ref().map_or(CameraMount::CENTRE, Into::into);
    let map: LandmarkMap = load(&workspace().join(MAP)).unwrap();
    let tags: Vec<Landmark> = map.landmarks().collect();
    let key = format!("omni/{}/{}", course.stack.robot, Topic::SenseLandmarks);
    let session = course.node.session().clone();
    let put = |payload: Vec<u8>, encoding: &str| {
        let (session, key, encoding) = (session.clone(), key.clone(), encoding.to_owned());
        async move {
            session
                .put(key, payload)
                .encoding(zenoh::bytes::Encoding::from(encoding))
                .await
                .expect("a put on sense/landmarks");
        }
    };

    // The robot under way (the first goal reached, the second one being driven to).
    until("the second goal", Duration::from_secs(60), || {
        course.drain();
        course.status.peek().is_some_and(|s| s.msg.id >= 2)
    })
    .await;
    let started = Instant::now();
    let mut injected = Injected::default();
    let mut rng = 0x2545_f491_4f6c_dd1d_u64;
    let mut seq = 0;
    loop {
        course.drain();
        if course.planner_done().is_some() {
            break;
        }
        let t = started.elapsed().as_secs_f64();
        if t < 1.0 {
            // (a) Garbage with the right encoding: the decoder gets to see it.
            let payload: Vec<u8> = (0..(rng % 90) as usize + 1)
                .map(|_| {
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    rng as u8
                })
                .collect();
            put(payload, LandmarkDetections::ENCODING).await;
            injected.garbage += 1;
        } else if (6.0..7.0).contains(&t) {
            // (b) A well-formed frame of a schema version this build does not speak (after the
            // subscriber's 5 s warning limit, so the log says this one too).
            let mut payload = encode(&LandmarkDetections {
                header: Header::new(seq, 0),
                capture_stamp_ns: 0,
                detections: Vec::new(),
            });
            payload[0] = 9;
            put(payload, "application/x-omni-bincode;omni.LandmarkDetections/9").await;
            injected.other_version += 1;
        } else if let Some(truth) = course.newest_truth {
            // (c) Well-formed lies, captured now: a tag the map does not have, and the
            // nearest tag as the camera would see it from 0.4 m away.
            let elsewhere = Pose2::new(truth.pose.x + 0.4, truth.pose.y, truth.pose.theta);
            let tag = nearest(&tags, truth.pose);
            let lie = observe(elsewhere, mount, &tag);
            let detection = |id, range_m, bearing_rad, yaw_rad| Detection {
                id,
                range_m,
                bearing_rad,
                yaw_rad,
                sigma_range_m: 0.0,
                sigma_bearing_rad: 0.0,
                sigma_yaw_rad: 0.0,
            };
            let frame = LandmarkDetections {
                header: Header::new(seq, truth.header.stamp_ns),
                capture_stamp_ns: truth.header.stamp_ns,
                detections: vec![
                    detection(99, 1.0, 0.1, 3.0),
                    detection(tag.id, lie.range_m, lie.bearing_rad, lie.yaw_rad),
                ],
            };
            put(encode(&frame), LandmarkDetections::ENCODING).await;
            injected.unknown_ids += 1;
            injected.far_off += 1;
        }
        seq += 1;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let end = course.finish(case).await;

    let estimator = course.stack.proc("estimator").expect("the estimator");
    assert!(estimator.is_running(), "the estimator died:\n{}", estimator.log());
    let log = estimator.log();
    assert!(log.contains("dropped undecodable sample"), "{log}");
    // Refused at its encoding, which names the version, before its bytes are looked at.
    assert!(log.contains("got \"application/x-omni-bincode;omni.LandmarkDetections/9\""), "{log}");
    assert!(injected.garbage > 5 && injected.other_version > 5, "{injected:?}");
    assert!(injected.unknown_ids > 20, "too short a course to lie on: {injected:?}");

    // Counted: every id not in the map (the plant's camera makes no wrong ids, so nothing
    // else is), and the lies about a known tag, rejected by the gate (with the ~1 % of real
    // detections a 99 % gate rejects). The newest counts come within the pacer's period.
    let counted = |m: &LandmarkMapState| {
        m.counts.unknown >= injected.unknown_ids * 9 / 10
            && m.counts.rejected >= injected.far_off * 9 / 10
    };
    until("the counts of the lies", Duration::from_secs(10), || {
        course.newest_map().is_some_and(|m| counted(&m))
    })
    .await;
    let counts = course.newest_map().unwrap().counts;
    assert!(counts.unknown <= injected.unknown_ids, "{counts:?} {injected:?}");
    assert!(counts.used > 100, "the real detections are used: {counts:?}");

    // Not pulled: every pose within a few centimetres of the truth at its stamp, all along,
    // and the robot where it was sent. The realistic plant drifts between sightings, the more
    // the later the detections come: 5.1 cm at worst and 3.0 cm p95 in one loaded run, 8.2 cm
    // and 3.6 cm in another (load 6: the estimator 2 frames too late). A lie fused would pull
    // the estimate toward a pose 40 cm away and hold it there while the lies go on: the p95 is
    // the figure that tells, the worst a transient.
    let (worst_at, worst) = course
        .matched
        .iter()
        .map(|m| (m.0, m.2))
        .fold((started, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    let worst_s = if worst_at >= started {
        worst_at.duration_since(started).as_secs_f64()
    } else {
        -started.duration_since(worst_at).as_secs_f64()
    };
    let mut after: Vec<f64> =
        course.matched.iter().filter(|m| m.0 > started).map(|m| m.2).collect();
    after.sort_by(f64::total_cmp);
    let p95 = after.get(after.len() * 95 / 100).copied().unwrap_or(f64::NAN);
    let (xy_m, th_rad) = (end.x.hypot(end.y), wrap_angle(end.theta).abs());
    eprintln!(
        "LANDMARKS {case}: injected {injected:?}; counts {counts:?}; {} poses matched ({} \
         after the first lie), p95 {:.2} cm, worst {:.2} cm off the truth ({worst_s:+.1} s from \
         the first bad sample); final truth {:.2} cm {:.2} deg",
        course.matched.len(),
        after.len(),
        p95 * 100.0,
        worst * 100.0,
        xy_m * 100.0,
        th_rad.to_degrees()
    );
    assert!(after.len() > 200, "poses kept coming: {} after the first lie", after.len());
    assert!(worst < 0.12 && p95 < 0.05, "poses {p95} m (p95), {worst} m (worst) off the truth");
    assert!(xy_m < 0.03 && th_rad < 2f64.to_radians(), "the truth ended at {end:?}");
    course.node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slam_estimator_killed_mid_course_resumes_its_map() {
    let case = "SLAM estimator killed mid-course";
    let mut course = Course::start("lm-slam-resume", &["--slam"]).await;
    // Under way on the long leg, with a few tags mapped.
    until("three tags mapped on the way to the second goal", Duration::from_secs(90), || {
        course.drain();
        let moving = course.newest_truth.as_ref().is_some_and(|t| !t.twist.is_zero());
        let on_leg = course.status.peek().is_some_and(|s| s.msg.id >= 2);
        on_leg && moving && course.newest_map().is_some_and(|m| m.landmarks.len() >= 3)
    })
    .await;
    course.stack.kill9("estimator");
    let killed = Instant::now();
    // What it had: the newest map it published (the simulator keeps the same one).
    tokio::time::sleep(Duration::from_millis(500)).await;
    let had = course.newest_map().expect("a map before the kill");
    assert!(had.slam);
    course.stack.respawn("estimator");
    let respawned = Instant::now();
    let first_after = || {
        let maps = course.maps.lock().unwrap();
        maps.iter().find(|(at, _)| *at > respawned).map(|(_, m)| m.clone())
    };
    until("a map from the new estimator", Duration::from_secs(30), || first_after().is_some())
        .await;
    let resumed = first_after().unwrap();
    // The same landmarks, where they were (its first map is the one it resumed; later ones
    // may have moved by what was fused since), and the counts carried on.
    for old in &had.landmarks {
        let new = resumed.landmarks.iter().find(|l| l.id == old.id);
        let new = new.unwrap_or_else(|| panic!("tag {} not resumed: {resumed:?}", old.id));
        let moved = (new.x_m - old.x_m).hypot(new.y_m - old.y_m);
        assert!(moved < 0.03, "tag {} resumed {moved} m from where it was", old.id);
        assert!(new.detections >= old.detections, "{old:?} -> {new:?}");
    }
    assert!(resumed.counts.used >= had.counts.used, "{:?} -> {:?}", had.counts, resumed.counts);
    let log = course.stack.proc("estimator").unwrap().log();
    let said = format!("resumed the SLAM map: {n} of its {n} landmarks", n = had.landmarks.len());
    assert!(log.contains(&said), "{said:?} not in the log:\n{log}");

    let end = course.finish(case).await;
    let map = course.newest_map().unwrap();
    let truth: LandmarkMap = load(&workspace().join(MAP)).unwrap();
    // (id, error m, the map's own radial sigma m: sqrt(xx + yy) of its covariance)
    let errors: Vec<(u32, f64, f64)> = map
        .landmarks
        .iter()
        .filter_map(|l| {
            let t = truth.landmarks().find(|t| t.id == l.id)?;
            let sigma = (l.covariance[0] + l.covariance[2]).max(0.0).sqrt();
            Some((l.id, (l.x_m - t.x_m).hypot(l.y_m - t.y_m), sigma))
        })
        .collect();
    let (xy_m, th_rad) = (end.x.hypot(end.y), wrap_angle(end.theta).abs());
    eprintln!(
        "LANDMARKS {case}: {} tags before the kill ({:.1} s before the restart), {} at the \
         end, map errors (id, cm, its sigma cm) {:?}; final truth {:.2} cm {:.2} deg",
        had.landmarks.len(),
        (respawned - killed).as_secs_f64(),
        map.landmarks.len(),
        errors
            .iter()
            .map(|(id, e, s)| (*id, (e * 1000.0).round() / 10.0, (s * 1000.0).round() / 10.0))
            .collect::<Vec<_>>(),
        xy_m * 100.0,
        th_rad.to_degrees()
    );
    assert_eq!(errors.len(), map.landmarks.len(), "a tag the map does not have: {map:?}");
    // A tag first seen late, from afar, a few times, is as uncertain as its covariance says (run
    // 5 of a loaded loop: tag 6 at 11.7 cm): each within 10 cm or three of its own sigmas, the
    // mean within 5 cm.
    assert!(errors.iter().all(|(_, e, s)| *e < 0.10f64.max(3.0 * s)), "{errors:?}");
    let mean = errors.iter().map(|(_, e, _)| e).sum::<f64>() / errors.len() as f64;
    assert!(mean < 0.05, "mean map error {mean} m: {errors:?}");
    assert!(xy_m < 0.10 && th_rad < 5f64.to_radians(), "the truth ended at {end:?}");
    course.node.close("test").await;
}
