//! The whole stack as separate `omni` processes over Zenoh on loopback (issue: every node its
//! own process). Each test has its own router port and robot name, and kills its children on
//! every path.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use omni_protocol::{
    GoalState, GoalStatus, Header, Message, Pose2, PoseEstimate, Topic, Twist2, TwistCmd,
};
use omni_runtime::Node;
use omni_tests::{Stack, run};

const COURSE: &str = "tests/data/short-course.toml";

/// Polls `f` every 20 ms (without blocking the runtime) until it holds.
async fn until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + timeout;
    while !f() {
        assert!(tokio::time::Instant::now() < deadline, "timed out after {timeout:?}: {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The estimate at each Reached, by goal id, watched over Zenoh.
struct Watcher {
    statuses: omni_runtime::Subscriber<GoalStatus>,
    poses: omni_runtime::Latest<PoseEstimate>,
    reached: BTreeMap<u32, Pose2>,
    last: Option<GoalStatus>,
}

impl Watcher {
    async fn new(node: &Node) -> Watcher {
        Watcher {
            statuses: node.subscriber().await.unwrap(),
            poses: node.latest().await.unwrap(),
            reached: BTreeMap::new(),
            last: None,
        }
    }

    fn poll(&mut self) {
        while let Some(s) = self.statuses.try_recv() {
            if s.msg.state == GoalState::Reached
                && let Some(p) = self.poses.peek()
            {
                self.reached.entry(s.msg.id).or_insert(p.msg.pose);
            }
            self.last = Some(s.msg);
        }
    }
}

fn simulate_json() -> serde_json::Value {
    let (code, out, err) =
        run(&["simulate", "--course", COURSE, "--json"], Duration::from_secs(60));
    assert_eq!(code, Some(0), "omni simulate failed: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("bad JSON ({e}): {out}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn separate_processes_reach_every_goal_like_the_lockstep_simulation() {
    let mut stack = Stack::new("full");
    for sub in ["simulator", "estimator", "controller"] {
        stack.node(sub, &[]);
    }
    stack.node(
        "planner",
        &["--course", COURSE, "--wait-for", "simulator,estimator,controller,test"],
    );
    let pids: Vec<u32> = stack.procs.iter().map(|p| p.pid()).chain([stack.router.pid()]).collect();
    let mut unique = pids.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), 5, "five processes: {pids:?}");

    let node = Node::start("watch", &stack.client_args()).await.unwrap();
    let mut watch = Watcher::new(&node).await;
    let _ready = node
        .session()
        .liveliness()
        .declare_token(format!("omni/{}/alive/test", stack.robot))
        .await
        .unwrap();

    let planner = stack.proc("planner").unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let status = loop {
        watch.poll();
        if let Some(status) = planner.wait_exit(Duration::from_millis(0)) {
            break status;
        }
        assert!(tokio::time::Instant::now() < deadline, "the course did not finish");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(status.success(), "planner: {status}\n{}", planner.log());
    tokio::time::sleep(Duration::from_millis(100)).await;
    watch.poll();

    let lockstep = simulate_json();
    let expected = lockstep["waypoints"].as_array().unwrap();
    assert_eq!(watch.reached.len(), expected.len(), "reached: {:?}", watch.reached);
    for (got, want) in watch.reached.values().zip(expected) {
        let goal: Vec<f64> = serde_json::from_value(want["goal"].clone()).unwrap();
        let est: Vec<f64> = serde_json::from_value(want["estimate"].clone()).unwrap();
        // Within the default controller's arrival box (5 mm, 0.5 deg) of the goal, so within
        // about a centimetre of where the lockstep simulation stopped.
        assert!(
            (got.x - goal[0]).abs() < 0.01 && (got.y - goal[1]).abs() < 0.01,
            "{got:?} vs goal {goal:?}"
        );
        assert!((got.theta - goal[2]).abs() < 0.0175, "{got:?} vs goal {goal:?}");
        assert!((got.x - est[0]).hypot(got.y - est[1]) < 0.015, "{got:?} vs lockstep {est:?}");
    }
    node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killing_the_simulator_holds_the_controller_and_a_new_one_resumes_the_course() {
    let mut stack = Stack::new("swap");
    for sub in ["simulator", "estimator", "controller"] {
        stack.node(sub, &[]);
    }
    stack.node("planner", &["--course", COURSE, "--wait-for", "simulator,estimator,controller"]);
    let node = Node::start("watch", &stack.client_args()).await.unwrap();
    let mut watch = Watcher::new(&node).await;
    let mut twists = node.latest::<TwistCmd>().await.unwrap();

    // Mid-course: the first goal reached.
    until("the first goal reached", Duration::from_secs(30), || {
        watch.poll();
        !watch.reached.is_empty()
    })
    .await;
    stack.proc("simulator").unwrap().kill9();
    // The pose goes stale: zero twists and a StalePose hold.
    until("a stale-pose hold", Duration::from_secs(5), || {
        watch.poll();
        watch.last.is_some_and(|s| s.hold == Some(omni_protocol::Hold::StalePose))
    })
    .await;
    until("zero twists while holding", Duration::from_secs(2), || {
        twists.take_new().is_some_and(|t| t.msg.twist.is_zero())
    })
    .await;

    stack.node("simulator", &[]);
    let planner = stack.proc("planner").unwrap();
    let status =
        planner.wait_exit(Duration::from_secs(60)).expect("the course resumes and finishes");
    assert!(status.success());
    node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_controller_started_late_still_gets_the_goal() {
    let mut stack = Stack::new("late");
    stack.node("simulator", &[]);
    stack.node("estimator", &[]);
    stack.node("planner", &["--course", COURSE]);
    let node = Node::start("watch", &stack.client_args()).await.unwrap();
    let goals = node.latest::<omni_protocol::Goal>().await.unwrap();
    until("the planner's first goal", Duration::from_secs(10), || goals.peek().is_some()).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    stack.node("controller", &[]);
    let mut statuses = node.latest::<GoalStatus>().await.unwrap();
    until("the late controller driving to goal 1", Duration::from_secs(10), || {
        statuses.take_new().is_some_and(|s| s.msg.id == 1 && s.msg.hold.is_none())
    })
    .await;
    node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_robots_on_one_router_do_not_hear_each_other() {
    let mut stack = Stack::new("one");
    stack.node("simulator", &[]);
    let other = omni_tests::unique_robot("two");
    let endpoint = stack.endpoint();
    let mut sim2 = omni_tests::spawn(
        "simulator2",
        &["simulator", "--robot", &other, "--connect", &endpoint],
        &[],
    );
    let one = Node::start("watch", &stack.client_args()).await.unwrap();
    let mut args2 = stack.client_args();
    args2.robot = omni_protocol::RobotName::new(&other).unwrap();
    let two = Node::start("watch", &args2).await.unwrap();
    let truth1 = one.latest_on::<PoseEstimate>(Topic::SimTruth).await.unwrap();
    let mut truth2 = two.latest_on::<PoseEstimate>(Topic::SimTruth).await.unwrap();
    until("both simulators running", Duration::from_secs(10), || {
        truth1.peek().is_some() && truth2.peek().is_some()
    })
    .await;

    // Drive robot one only.
    let cmd = one
        .source_publisher::<TwistCmd>(&omni_protocol::SourceName::new("teleop").unwrap())
        .await
        .unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while truth1.peek().map_or(0.0, |p| p.msg.pose.x) < 0.05 {
        cmd.put(TwistCmd { header: Header::default(), twist: Twist2::new(0.3, 0.0, 0.0) })
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert!(tokio::time::Instant::now() < deadline, "robot one never moved");
    }
    let p2 = truth2.take_new().unwrap().msg.pose;
    assert_eq!((p2.x, p2.y, p2.theta), (0.0, 0.0, 0.0), "robot two moved: {p2:?}");
    assert!(sim2.is_running());
    one.close("test").await;
    two.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_undecodable_twist_is_refused_as_on_the_bridge_and_nothing_moves() {
    let mut stack = Stack::new("garbage");
    stack.node("simulator", &[]);
    let node = Node::start("watch", &stack.client_args()).await.unwrap();
    let mut truth = node.latest_on::<PoseEstimate>(Topic::SimTruth).await.unwrap();
    until("the simulator running", Duration::from_secs(10), || truth.peek().is_some()).await;
    let key = format!("omni/{}/cmd/twist/teleop", stack.robot);
    // Garbage with the right encoding, a valid twist with a NaN, and a pose on the twist key.
    let mut nan = omni_protocol::encode(&TwistCmd {
        header: Header::default(),
        twist: Twist2::new(0.3, 0.0, 0.0),
    });
    let n = nan.len();
    nan[n - 8..].copy_from_slice(&f64::NAN.to_le_bytes());
    let pose = omni_protocol::encode(&PoseEstimate {
        header: Header::default(),
        pose: Pose2::default(),
        twist: Twist2::ZERO,
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: None,
    });
    // Blocking, not the twist key's Drop: the test counts all 60 refusals, so none may be
    // dropped on the way on a loaded machine.
    let block = zenoh::qos::CongestionControl::Block;
    for _ in 0..20 {
        for (bytes, encoding) in [
            (vec![0xff; 7], TwistCmd::ENCODING),
            (nan.clone(), TwistCmd::ENCODING),
            (pose.clone(), PoseEstimate::ENCODING),
        ] {
            let put = node.session().put(&key, bytes).encoding(encoding);
            put.congestion_control(block).await.unwrap();
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let sim = stack.proc("simulator").unwrap();
    until("the simulator to log the refused samples", Duration::from_secs(5), || {
        sim.log().contains("command refused")
    })
    .await;
    // Counted in state/bridge, as the bridge counts them: the same intake.
    let mut status = node.latest::<omni_protocol::BridgeStatus>().await.unwrap();
    until("state/bridge to count the 60 refusals", Duration::from_secs(5), || {
        status.peek().is_some_and(|s| s.msg.refused >= 60)
    })
    .await;
    let status = status.take_new().unwrap().msg;
    assert_eq!(
        (status.node.as_str(), status.link),
        ("simulator", omni_protocol::LinkStatus::Simulated)
    );
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(sim.is_running());
    let p = truth.take_new().expect("the simulator keeps publishing").msg.pose;
    assert_eq!((p.x, p.y, p.theta), (0.0, 0.0, 0.0), "garbage moved the robot: {p:?}");
    node.close("test").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn teleop_takes_over_mid_course_and_the_controller_resumes_without_a_jump() {
    let mut stack = Stack::new("override");
    for sub in ["simulator", "estimator", "controller"] {
        stack.node(sub, &[]);
    }
    stack.node("planner", &["--course", COURSE, "--wait-for", "simulator,estimator,controller"]);
    let node = Node::start("watch", &stack.client_args()).await.unwrap();
    let mut watch = Watcher::new(&node).await;
    let bridge = node.latest::<omni_protocol::BridgeStatus>().await.unwrap();
    // Every controller twist, with whether teleop was in control when it came.
    let teleop_on = Arc::new(AtomicBool::new(false));
    let controller_twists = Arc::new(Mutex::new(Vec::<(bool, Twist2)>::new()));
    let _sub = {
        let (on, log) = (teleop_on.clone(), controller_twists.clone());
        node.subscribe_raw(&format!("omni/{}/cmd/twist/controller", stack.robot), move |s| {
            if let Ok(t) = omni_protocol::decode::<TwistCmd>(&s.payload()) {
                log.lock().unwrap().push((on.load(Ordering::SeqCst), t.twist));
            }
        })
        .await
        .unwrap()
    };
    until("the first goal reached", Duration::from_secs(30), || {
        watch.poll();
        !watch.reached.is_empty()
    })
    .await;
    // A person takes over for a second: `omni drive` speaks as teleop, above the controller.
    let mut drive = omni_tests::spawn(
        "drive",
        &[
            &["drive", "--vy", "0.05", "--duration", "1.0"][..],
            &stack.common_args().iter().map(String::as_str).collect::<Vec<_>>(),
        ]
        .concat(),
        &[],
    );
    until("state/bridge to obey teleop", Duration::from_secs(10), || {
        bridge.peek().is_some_and(|s| s.msg.source.as_deref() == Some("teleop"))
    })
    .await;
    until("the controller to hold as overridden", Duration::from_secs(5), || {
        watch.poll();
        watch.last.is_some_and(|s| s.hold == Some(omni_protocol::Hold::Overridden))
    })
    .await;
    // From here until teleop falls silent (its last zeros, then its 0.3 s timeout) the
    // controller must send nothing but zeros.
    teleop_on.store(true, Ordering::SeqCst);
    assert!(
        drive.wait_exit(Duration::from_secs(10)).is_some_and(|s| s.success()),
        "{}",
        drive.log()
    );
    teleop_on.store(false, Ordering::SeqCst);
    until("control back with the controller", Duration::from_secs(5), || {
        bridge.peek().is_some_and(|s| s.msg.source.as_deref() == Some("controller"))
    })
    .await;
    let planner = stack.proc("planner").unwrap();
    let status = planner.wait_exit(Duration::from_secs(60)).expect("the course finished");
    assert!(status.success(), "planner: {status}\n{}", planner.log());
    watch.poll();
    assert_eq!(
        watch.reached.len(),
        3,
        "every goal reached after the override: {:?}",
        watch.reached
    );
    // While overridden the controller sent zeros; after, it started again from rest.
    let twists = controller_twists.lock().unwrap().clone();
    let held: Vec<&Twist2> = twists.iter().filter(|(on, _)| *on).map(|(_, t)| t).collect();
    assert!(!held.is_empty() && held.iter().all(|t| t.is_zero()), "{held:?}");
    let end_of_hold = twists.iter().rposition(|(on, _)| *on).unwrap();
    let first = twists[end_of_hold + 1..].iter().map(|(_, t)| t).find(|t| !t.is_zero()).unwrap();
    // The default controller's acceleration limit over two periods: 1.0 m/s2 x 2 x 0.05 s. Two,
    // not one: a step woken by an event just after a periodic one ramps by less than the
    // deadband, sends zero, and the next step's twist carries both steps' worth. A controller
    // without the limit resumes at the law's demand (v_max, 0.3 m/s: the next goal is far).
    assert!(first.vx.hypot(first.vy) <= 0.10 + 1e-9, "resumed with a jump: {first:?}");
    assert!(first.wz.abs() <= 0.30 + 1e-9, "resumed with a jump: {first:?}");
    node.close("test").await;
}
