//! The fault-injection suite (issue 13): the stack as separate processes on the ideal plant,
//! each case its own router port and robot name, a fault injected mid-course (a router, an
//! estimator, a controller, a simulator or a recorder killed with -9 and started again), and
//! every case ends the same way: the course completes and the estimator's last pose is within
//! 1 cm and 0.5 deg of the simulator's truth (`sim/truth`). Each case prints its measured error
//! (`FAULT <case>: ...`, shown with `--nocapture`); BENCHMARKS.md keeps the table.
//!
//! The two-host cases (the link cut for 2 s and for longer than the links' lease, the robot's
//! estimator restarted through the access policy) are in two_hosts.rs, beside their harness.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use omni_mecanum::se2::wrap_angle;
use omni_protocol::{GoalStatus, Pose2, PoseEstimate, Topic, Twist2, TwistCmd};
use omni_runtime::{Latest, Node};
use omni_tests::Stack;
use omni_tests::mcap_read::stream;

/// Five legs, two of them turning far: tests/data/fault-course.toml.
const COURSE: &str = "tests/data/fault-course.toml";
/// The manual experiment.
const SEED_COURSE: &str = "configs/courses/seed-robot.toml";
/// The bound between the estimator's last pose and the truth.
const BOUND_M: f64 = 0.01;
const BOUND_DEG: f64 = 0.5;

/// Polls `f` every 20 ms (without blocking the runtime) until it holds.
async fn until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + timeout;
    while !f() {
        assert!(tokio::time::Instant::now() < deadline, "timed out after {timeout:?}: {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// `b` expressed in `a`'s frame composed onto `a` (SE(2)): where a robot at `a` ends up after
/// moving by `b` in its own frame.
fn compose(a: Pose2, b: Pose2) -> Pose2 {
    let (s, c) = a.theta.sin_cos();
    Pose2 { x: a.x + c * b.x - s * b.y, y: a.y + s * b.x + c * b.y, theta: a.theta + b.theta }
}

/// What a fault case waits for before it strikes.
#[derive(Debug, Clone, Copy)]
enum Moment {
    /// Goal `n` (1-based) under way and the robot translating.
    Driving(u32),
    /// Goal `n` under way and the robot turning.
    Turning(u32),
}

/// One course on the stack, watched over Zenoh: the truth, the estimate, the goal statuses.
struct Course {
    stack: Stack,
    node: Node,
    truth: Latest<PoseEstimate>,
    pose: Latest<PoseEstimate>,
    status: Latest<GoalStatus>,
    /// The planner waits for it, so nothing moves before the watchers are in place.
    _ready: zenoh::liveliness::LivelinessToken,
}

impl Course {
    /// Router, simulator (ideal plant), estimator, controller and a planner driving `course`.
    async fn start(prefix: &str, course: &str) -> Course {
        let mut stack = Stack::new(prefix);
        for sub in ["simulator", "estimator", "controller"] {
            stack.node(sub, &[]);
        }
        stack.node(
            "planner",
            &["--course", course, "--wait-for", "simulator,estimator,controller,test"],
        );
        let node = Node::start("watch", &stack.client_args()).await.expect("a test session");
        let truth = node.latest_on(Topic::SimTruth).await.expect("subscribe sim/truth");
        let pose = node.latest().await.expect("subscribe state/pose");
        let status = node.latest().await.expect("subscribe state/goal");
        let _ready = node
            .session()
            .liveliness()
            .declare_token(format!("omni/{}/alive/test", stack.robot))
            .await
            .expect("the test's liveliness token");
        Course { stack, node, truth, pose, status, _ready }
    }

    /// Waits for `moment` (the course runs for at most a minute).
    async fn wait(&self, moment: Moment) {
        let (goal, turning) = match moment {
            Moment::Driving(n) => (n, false),
            Moment::Turning(n) => (n, true),
        };
        until(&format!("{moment:?}"), Duration::from_secs(60), || {
            let on_goal = self.status.peek().is_some_and(|s| s.msg.id == goal);
            let twist = self.truth.peek().map_or(Twist2::ZERO, |t| t.msg.twist);
            let moving =
                if turning { twist.wz.abs() > 0.15 } else { twist.vx.hypot(twist.vy) > 0.05 };
            on_goal && moving
        })
        .await;
    }

    /// The newest truth sample.
    fn truth_now(&self) -> PoseEstimate {
        self.truth.peek().expect("the simulator publishes its truth").msg
    }

    /// Waits for the planner to finish the course (exit 0) and the robot to come to rest, then
    /// prints the estimate's error against `expected(truth)` and checks it against the bound.
    async fn finish(mut self, case: &str, expected: impl Fn(Pose2) -> Pose2) {
        let mut exited = None;
        until("the course to finish", Duration::from_secs(120), || {
            let planner = self.stack.proc("planner").expect("the planner");
            exited = planner.wait_exit(Duration::ZERO);
            exited.is_some()
        })
        .await;
        let planner = self.stack.proc("planner").expect("the planner");
        assert!(exited.is_some_and(|s| s.success()), "the course failed:\n{}", planner.log());
        // At rest: the last wheel sample integrated, nothing moving any more.
        until("the robot at rest", Duration::from_secs(10), || {
            let still = |l: &Latest<PoseEstimate>| l.peek().is_some_and(|p| p.msg.twist.is_zero());
            still(&self.truth) && still(&self.pose)
        })
        .await;
        let truth = expected(self.truth_now().pose);
        let est = self.pose.peek().expect("the estimator publishes").msg.pose;
        let cm = (est.x - truth.x).hypot(est.y - truth.y) * 100.0;
        let deg = wrap_angle(est.theta - truth.theta).abs().to_degrees();
        eprintln!(
            "FAULT {case}: truth ({:.3}, {:.3}, {:.1} deg) estimate ({:.3}, {:.3}, {:.1} deg): \
             error {cm:.2} cm {deg:.2} deg",
            truth.x,
            truth.y,
            truth.theta.to_degrees(),
            est.x,
            est.y,
            est.theta.to_degrees()
        );
        let estimator = self.stack.proc("estimator").map(|p| p.log()).unwrap_or_default();
        assert!(
            cm <= BOUND_M * 100.0 && deg <= BOUND_DEG,
            "{case}: estimate {est:?} vs truth {truth:?}: {cm:.2} cm, {deg:.2} deg\n\
             estimator log:\n{estimator}"
        );
        self.node.close("test").await;
    }
}

/// Kills the router at each moment, restarting it `outage` later; the course resumes.
async fn router_outages(case: &str, outage: Duration, moments: &[Moment]) {
    let mut course = Course::start("fault-router", COURSE).await;
    for &moment in moments {
        course.wait(moment).await;
        course.stack.kill_router();
        // The fault itself: the router is down for this long.
        tokio::time::sleep(outage).await;
        course.stack.start_router();
    }
    course.finish(case, |t| t).await;
}

/// The fault course's five kill points: two of them mid-rotation.
const FIVE_POINTS: [Moment; 5] = [
    Moment::Driving(1),
    Moment::Turning(2),
    Moment::Driving(3),
    Moment::Turning(4),
    Moment::Driving(5),
];

/// The manual experiment: the router killed 5 s into the seed's course, a new one on
/// the same port 2 s later.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn router_killed_5s_into_the_seed_course_and_restarted_2s_later() {
    let mut course = Course::start("fault-seed", SEED_COURSE).await;
    until("the first goal", Duration::from_secs(30), || course.status.peek().is_some()).await;
    let started = Instant::now();
    tokio::time::sleep_until((started + Duration::from_secs(5)).into()).await;
    course.stack.kill_router();
    tokio::time::sleep(Duration::from_secs(2)).await;
    course.stack.start_router();
    course.finish("router 5 s into the seed course, down 2 s", |t| t).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn router_killed_at_five_points_back_after_half_a_second() {
    router_outages("router x5, down 0.5 s", Duration::from_millis(500), &FIVE_POINTS).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn router_killed_at_five_points_back_after_3s() {
    router_outages("router x5, down 3 s", Duration::from_secs(3), &FIVE_POINTS).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estimator_killed_mid_rotation_and_restarted() {
    let mut course = Course::start("fault-estimator", COURSE).await;
    course.wait(Moment::Turning(2)).await;
    course.stack.kill9("estimator");
    tokio::time::sleep(Duration::from_millis(500)).await;
    course.stack.respawn("estimator");
    course.finish("estimator restarted mid-rotation", |t| t).await;
}

/// The new controller picks the goal up again and starts from rest: its first twist is within
/// two periods of its acceleration limits (configs/controller/default.toml), as in `stack.rs`'s
/// override test. Two, not one (a loop run saw 0.052 m/s, 0.155 rad/s first): a first step woken
/// just after another ramps by less than the deadband and is sent as zero, so the next carries
/// both steps' worth; and the twists travel with congestion control Drop, so on a loaded machine
/// the first may not reach this subscriber at all. Both are far below what the law asks mid-leg
/// (up to 0.3 m/s and 40 deg/s), which a restart without the ramp would send at once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn controller_killed_mid_course_and_restarted_resumes_without_a_jump() {
    let mut course = Course::start("fault-controller", COURSE).await;
    let twists = Arc::new(Mutex::new(Vec::<(Instant, Twist2)>::new()));
    let _sub = {
        let log = twists.clone();
        let key = format!("omni/{}/cmd/twist/controller", course.stack.robot);
        course
            .node
            .subscribe_raw(&key, move |s| {
                if let Ok(t) = omni_protocol::decode::<TwistCmd>(&s.payload()) {
                    log.lock().expect("twist log").push((Instant::now(), t.twist));
                }
            })
            .await
            .expect("subscribe the controller's twists")
    };
    course.wait(Moment::Driving(2)).await;
    course.stack.kill9("controller");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let at = Instant::now();
    course.stack.respawn("controller");
    course.finish("controller restarted mid-course", |t| t).await;
    let twists = twists.lock().expect("twist log").clone();
    let first = twists
        .iter()
        .filter(|(t, _)| *t > at)
        .map(|(_, tw)| tw)
        .find(|tw| !tw.is_zero())
        .expect("the new controller drove on");
    // Two periods (2 x 0.05 s) of the accelerations: 1.0 m/s2 and 3.0 rad/s2.
    assert!(first.vx.hypot(first.vy) <= 0.10 + 1e-9, "resumed with a jump: {first:?}");
    assert!(first.wz.abs() <= 0.30 + 1e-9, "resumed with a jump: {first:?}");
}

/// A new simulator starts its plant (and its wheel angles) afresh at the origin. The estimator
/// must not integrate the jump in the angles: its estimate ends where the old plant was at the
/// last wheel state the estimator had from it, composed with what the new plant did. What the
/// old plant did after that sample (at most one 20 ms period, up to 0.8 deg mid-turn, on a
/// loaded machine the samples a SIGKILL caught in the process's send queue) went with it:
/// nobody can know it, so it is printed, not held against the estimator.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulator_restarted_mid_course_is_a_new_source_not_a_jump() {
    let mut course = Course::start("fault-simulator", COURSE).await;
    // Every truth with its stamp: the old plant's pose at the estimator's last sample from it.
    let truths = Arc::new(Mutex::new(Vec::<PoseEstimate>::new()));
    let _all_truths = {
        let truths = truths.clone();
        let key = format!("omni/{}/{}", course.stack.robot, Topic::SimTruth.as_str());
        course
            .node
            .subscribe_raw(&key, move |s| {
                if let Ok(t) = omni_protocol::decode::<PoseEstimate>(&s.payload()) {
                    truths.lock().expect("truths").push(t);
                }
            })
            .await
            .expect("subscribe sim/truth")
    };
    course.wait(Moment::Driving(2)).await;
    course.stack.kill9("simulator");
    // Its last samples still in flight arrive meanwhile.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let last_pose = course.pose.peek().expect("the estimator publishes").msg;
    let old = {
        // A pose is stamped with the wheel state it integrated through; the truth of the same
        // step is published right after it.
        let truths = truths.lock().expect("truths");
        let at = last_pose.header.stamp_ns.saturating_sub(1_000_000);
        truths.iter().find(|t| t.header.stamp_ns >= at).or(truths.last()).cloned()
    }
    .expect("the old simulator's truth");
    let final_old = course.truth_now();
    let lost = (final_old.pose.x - old.pose.x).hypot(final_old.pose.y - old.pose.y) * 100.0;
    eprintln!(
        "FAULT simulator kill -9: its plant moved {lost:.2} cm {:.2} deg after the last wheel \
         state the estimator had from it",
        wrap_angle(final_old.pose.theta - old.pose.theta).abs().to_degrees()
    );
    let old = PoseEstimate { pose: old.pose, ..final_old };
    course.stack.respawn("simulator");
    until("the new simulator's truth", Duration::from_secs(10), || {
        course.truth.peek().is_some_and(|t| t.msg.header.seq < old.header.seq)
    })
    .await;
    // It says so: a new source, taken as a new start rather than a jump.
    until("the estimator to notice the new source", Duration::from_secs(10), || {
        course.stack.proc("estimator").is_some_and(|p| p.log().contains("sender restarted"))
    })
    .await;
    course.finish("simulator restarted mid-course", |t| compose(old.pose, t)).await;
}

/// A recorder killed with -9 mid-run leaves a file readable up to its last chunk; one started
/// again records on; the odometry is untouched.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recorder_killed_mid_run_leaves_a_readable_file_and_a_new_one_records_on() {
    let mut course = Course::start("fault-recorder", COURSE).await;
    let dir = omni_tests::workspace().join("target").join("omni-tests").join(&course.stack.robot);
    std::fs::create_dir_all(&dir).expect("a test directory");
    let (first, second) = (dir.join("first.mcap"), dir.join("second.mcap"));
    let pose_key = format!("omni/{}/state/pose", course.stack.robot);
    course.stack.node("record", &["-o", first.to_str().expect("utf-8"), "pose", "wheels"]);
    course.wait(Moment::Driving(1)).await;
    until("poses on disk", Duration::from_secs(20), || {
        stream(&first).0.iter().any(|m| m.channel.topic == pose_key)
    })
    .await;
    course.wait(Moment::Turning(2)).await;
    course.stack.kill9("record");
    let (messages, _cut) = stream(&first);
    assert!(messages.iter().any(|m| m.channel.topic == pose_key), "nothing readable");
    for m in &messages {
        if m.channel.topic == pose_key {
            let p: PoseEstimate = serde_json::from_slice(&m.data).expect("whole messages only");
            assert!(p.pose.x.is_finite());
        }
    }
    course.stack.node("record", &["-o", second.to_str().expect("utf-8"), "pose", "wheels"]);
    until("the new recorder to record", Duration::from_secs(20), || {
        stream(&second).0.iter().any(|m| m.channel.topic == pose_key)
    })
    .await;
    course.finish("recorder killed mid-run", |t| t).await;
    let _ = std::fs::remove_dir_all(&dir);
}
