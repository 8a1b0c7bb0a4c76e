//! Odometry across faults, with real processes (router, simulator, estimator, controller,
//! planner, recorder): a restarted estimator resumes from the last published pose (or starts
//! where `--reset` says), and a router restart loses nothing the simulator published (the
//! estimator and `omni record` recover it from the advanced publisher's cache). Each test its
//! own port and robot name.

use std::time::Duration;

use omni_mecanum::wrap_angle;
use omni_protocol::{Pose2, PoseEstimate, Topic, WheelState};
use omni_runtime::Node;
use omni_tests::{Stack, spawn};

const COURSE: &str = "tests/data/short-course.toml";

/// The bound between the estimate and the simulator's truth.
const XY_M: f64 = 0.01;
const THETA_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// Polls `f` every 20 ms (without blocking the runtime) until it holds.
async fn until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + timeout;
    while !f() {
        assert!(tokio::time::Instant::now() < deadline, "timed out after {timeout:?}: {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn off(a: Pose2, b: Pose2) -> (f64, f64) {
    ((a.x - b.x).hypot(a.y - b.y), wrap_angle(a.theta - b.theta).abs())
}

fn within(a: Pose2, b: Pose2) -> bool {
    let (xy, th) = off(a, b);
    xy < XY_M && th < THETA_RAD
}

/// The newest estimate and truth, watched over Zenoh.
struct Watch {
    node: Node,
    poses: omni_runtime::Latest<PoseEstimate>,
    truth: omni_runtime::Latest<PoseEstimate>,
}

impl Watch {
    async fn new(stack: &Stack) -> Watch {
        let node = Node::start("watch", &stack.client_args()).await.unwrap();
        let poses = node.latest::<PoseEstimate>().await.unwrap();
        let truth = node.latest_on::<PoseEstimate>(Topic::SimTruth).await.unwrap();
        Watch { node, poses, truth }
    }

    fn pose(&self) -> Option<PoseEstimate> {
        self.poses.peek().map(|r| r.msg)
    }

    fn truth(&self) -> Option<Pose2> {
        self.truth.peek().map(|r| r.msg.pose)
    }

    /// Estimate and truth once both say the robot is at rest and they agree (or the
    /// deadline), for the final comparison.
    async fn settled(&self) -> (PoseEstimate, Pose2) {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
        loop {
            if let (Some(p), Some(t)) = (self.poses.peek(), self.truth.peek()) {
                let rest = p.msg.twist.is_zero() && t.msg.twist.is_zero();
                if (rest && within(p.msg.pose, t.msg.pose))
                    || tokio::time::Instant::now() > deadline
                {
                    return (p.msg, t.msg.pose);
                }
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

/// Router, simulator, estimator (with `estimator_args`), controller, and a planner on the
/// short course waiting for all three.
fn course(prefix: &str, estimator_args: &[&str]) -> Stack {
    let mut stack = Stack::new(prefix);
    stack.node("simulator", &[]);
    stack.node("estimator", estimator_args);
    stack.node("controller", &[]);
    stack.node("planner", &["--course", COURSE, "--wait-for", "simulator,estimator,controller"]);
    stack
}

async fn course_completes(stack: &mut Stack) {
    let planner = stack.proc("planner").unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(status) = planner.wait_exit(Duration::from_millis(0)) {
            break status;
        }
        assert!(tokio::time::Instant::now() < deadline, "the course did not finish");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(status.success(), "planner: {status}\n{}", planner.log());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_estimator_resumes_from_the_last_pose_and_the_course_ends_on_truth() {
    let mut stack = course("resume", &[]);
    let watch = Watch::new(&stack).await;
    let mut all = watch.node.subscriber::<PoseEstimate>().await.unwrap();
    until("driving the first leg", Duration::from_secs(30), || {
        watch.pose().is_some_and(|p| p.pose.x > 0.12)
    })
    .await;
    let first = stack.proc("estimator").unwrap();
    assert!(first.log().contains("no pose published before: starting at (0.0000, 0.0000"));
    first.kill9();
    // The last pose the dead estimator published: the robot is nowhere near the origin.
    until("the robot parked (stale pose, deadman)", Duration::from_secs(5), || {
        watch.truth.peek().is_some_and(|t| t.msg.twist.is_zero())
    })
    .await;
    let mut last = None;
    while let Some(p) = all.try_recv() {
        last = Some(p.msg);
    }
    let last = last.expect("poses before the kill");

    let restarted = stack.node("estimator", &[]);
    until("the resume line", Duration::from_secs(10), || {
        restarted.log().contains("resuming from (")
    })
    .await;
    let resumed = tokio::time::timeout(Duration::from_secs(10), all.recv())
        .await
        .expect("a pose from the restarted estimator")
        .expect("the session is open")
        .msg;
    // Continuous: on from the last pose (what the robot did after it comes from the wheels'
    // cache), not from the origin.
    let (xy, th) = off(resumed.pose, last.pose);
    eprintln!(
        "estimator restart: first resumed pose {xy:.4} m, {:.3} deg from the last",
        th.to_degrees()
    );
    assert!(xy < 0.05 && th < 0.05, "resumed at {resumed:?}, the last pose was {last:?}");
    until("the resumed estimate on the truth", Duration::from_secs(10), || {
        watch.pose().zip(watch.truth()).is_some_and(|(p, t)| within(p.pose, t))
    })
    .await;

    course_completes(&mut stack).await;
    let (p, truth) = watch.settled().await;
    let (xy, th) = off(p.pose, truth);
    eprintln!(
        "estimator restart: estimate {p:?}, truth {truth:?}: {xy:.4} m, {:.3} deg",
        th.to_degrees()
    );
    assert!(within(p.pose, truth), "estimate {p:?} vs truth {truth:?}");
    watch.node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reset_starts_at_the_origin_or_at_the_pose_given() {
    let mut stack = course("reset", &[]);
    let watch = Watch::new(&stack).await;
    let mut all = watch.node.subscriber::<PoseEstimate>().await.unwrap();
    until("driving the first leg", Duration::from_secs(30), || {
        watch.pose().is_some_and(|p| p.pose.x > 0.12)
    })
    .await;
    for (args, at, line) in [
        (&["--reset"][..], Pose2::default(), "--reset: starting at (0.0000, 0.0000, 0.00 deg)"),
        (&["--reset=0.5,-0.25,1"][..], Pose2::new(0.5, -0.25, 1.0), "(0.5000, -0.2500, 57.30 deg)"),
    ] {
        stack.proc("estimator").unwrap().kill9();
        // Every earlier estimator's poses, its first (number 0) among them, out of the way.
        while all.try_recv().is_some() {}
        let restarted = stack.node("estimator", args);
        // The new estimator's first pose is its publisher's number 0: poses the killed one
        // published before it died may still be on their way on a loaded machine.
        let first = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                let p = all.recv().await.expect("the session is open").msg;
                if p.header.seq == 0 {
                    return p;
                }
            }
        })
        .await
        .expect("a pose from the restarted estimator");
        until("the start line", Duration::from_secs(5), || restarted.log().contains(line)).await;
        assert!(!restarted.log().contains("resuming from"));
        // At most one wheel sample of motion from where it was told to start.
        let (xy, th) = off(first.pose, at);
        assert!(xy < 0.01 && th < 0.02, "{args:?}: first pose {first:?}");
    }
    watch.node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_router_restart_mid_course_loses_no_odometry() {
    let mut stack = course("blip", &[]);
    let watch = Watch::new(&stack).await;
    until("driving the first leg", Duration::from_secs(30), || {
        watch.pose().is_some_and(|p| p.pose.x > 0.08)
    })
    .await;
    stack.router.kill9();
    // The outage itself (not a wait for something): the simulator keeps publishing into the
    // void until the deadman stops the wheels.
    tokio::time::sleep(Duration::from_secs(2)).await;
    stack.router = spawn("router", &["router", "--listen", &stack.endpoint()], &[]);

    course_completes(&mut stack).await;
    let (p, truth) = watch.settled().await;
    let (xy, th) = off(p.pose, truth);
    eprintln!(
        "router restart: estimate {p:?}, truth {truth:?}: {xy:.4} m, {:.3} deg, {} gaps",
        th.to_degrees(),
        p.gaps
    );
    assert!(within(p.pose, truth), "estimate {p:?} vs truth {truth:?}");
    assert_eq!(p.gaps, 0, "every wheel state recovered: {p:?}");
    let log = stack.proc("estimator").unwrap().log();
    assert!(!log.contains("re-baselined"), "{log}");
    watch.node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_router_restart_loses_no_wheel_state_in_the_recording() {
    let mut stack = Stack::new("rec-blip");
    let dir = omni_tests::workspace().join("target").join("omni-tests").join(&stack.robot);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("blip.mcap");
    stack.node("simulator", &[]);
    stack.node("record", &["-o", out.to_str().unwrap(), "wheels"]);
    let watch = Node::start("watch", &stack.client_args()).await.unwrap();
    watch.wait_for(&["simulator", "record"], Duration::from_secs(20)).await.unwrap();
    let mut wheels = watch.latest::<WheelState>().await.unwrap();
    let seq = |w: &omni_runtime::Latest<WheelState>| w.peek().map_or(0, |r| r.msg.header.seq);
    until("a few wheel states", Duration::from_secs(20), || seq(&wheels) >= 5).await;
    stack.router.kill9();
    let at_kill = seq(&wheels);
    // The outage (not a wait for something): the simulator publishes into the void (5 Hz
    // parked, so about ten samples).
    tokio::time::sleep(Duration::from_secs(2)).await;
    stack.router = spawn("router", &["router", "--listen", &stack.endpoint()], &[]);
    // The recorder reconnects and catches up on its own, not in step with this watcher (run 6
    // of a loaded loop stopped it one sample short of what the watcher had seen): 10 samples
    // (2 s) more than the recording must hold.
    until("wheel states after the outage", Duration::from_secs(30), || {
        wheels.take_new().is_some_and(|r| r.msg.header.seq > at_kill + 25)
    })
    .await;
    let rec = stack.proc("record").unwrap();
    rec.signal(libc::SIGTERM);
    let status = rec.wait_exit(Duration::from_secs(20)).expect("the recorder exits on SIGTERM");
    assert!(status.success(), "{}", rec.log());

    let bytes = std::fs::read(&out).unwrap();
    let seqs: Vec<u64> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| serde_json::from_slice::<WheelState>(&m.unwrap().data).unwrap().header.seq)
        .collect();
    assert!(seqs.last().is_some_and(|&s| s > at_kill + 15), "{seqs:?}");
    assert!(seqs.first().is_some_and(|&s| s < at_kill), "{seqs:?}");
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "a gap in the recording: {seqs:?}");
    watch.close("test").await;
}
