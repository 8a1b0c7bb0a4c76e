//! Laptop + robot on two network hosts (namespaces joined by a veth pair, hosts/mod.rs), with
//! the shipped deployment configs (configs/zenoh/, configs/launch/robot*.toml and laptop*.toml,
//! installed into a test /etc/omni by deploy/mod.rs): the robot runs the router, the motor
//! bridge on an emulated MegaPi and the estimator beside it, the laptop the planner and the
//! controller as clients of the robot's router.
//!
//! The MegaPi emulator runs in this test process: its pty is reachable from every namespace
//! (the board on the robot's USB), and it timestamps every motor frame it receives.
//!
//! Needs root and `ip`; skips with the reason otherwise (and the TLS tests without openssl),
//! printed in `cargo test`'s output; under CI (`CI` set) a skip is a failure ([`omni_tests::skip`]).
//! `cargo test -p omni-tests --test two_hosts`; the latency figures:
//! `cargo test -p omni-tests --test two_hosts -- --ignored latency --nocapture`.

mod deploy;
mod hosts;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use deploy::{EtcOmni, skip};
use hosts::{Host, NsProc, ProbeLines, ROBOT_IP, TwoHosts};
use omni_megapi::{Emulator, EmulatorConfig, MotorRecord};

/// The router's port on the robot (each test has namespaces of its own: no port is shared).
const PORT: u16 = 7447;

fn two_hosts(test: &str) -> Option<TwoHosts> {
    match TwoHosts::new() {
        Ok(h) => Some(h),
        Err(why) => {
            skip(test, &why);
            None
        }
    }
}

/// A probe job (see [`probe`]) as the JSON it is passed in.
fn job(value: serde_json::Value) -> String {
    value.to_string()
}

/// Whether a laptop-side client opens a session to the robot's router with these settings.
fn laptop_opens(
    hosts: &TwoHosts,
    name: &str,
    zenoh: &std::path::Path,
    endpoint: &str,
    user: Option<&str>,
    credentials: Option<&std::path::Path>,
    give_up_ms: u64,
) -> bool {
    let mut p = hosts.probe(
        Host::Laptop,
        name,
        &job(serde_json::json!({
            "job": "open", "zenoh": zenoh, "connect": endpoint, "user": user,
            "credentials": credentials, "give_up_ms": give_up_ms,
        })),
    );
    let status = p.wait_exit(Duration::from_millis(give_up_ms) + Duration::from_secs(20));
    assert!(status.is_some_and(|s| s.success()), "probe {name} failed:\n{}", p.log());
    let lines = p.probe_lines();
    match lines.iter().find(|l| l.starts_with("open ")).map(String::as_str) {
        Some("open ok") => true,
        Some(l) if l.starts_with("open refused") => false,
        other => panic!("probe {name} said {other:?}:\n{}", p.log()),
    }
}

#[test]
fn namespaces_carry_authenticated_zenoh_between_the_hosts() {
    let test = "namespaces_carry_authenticated_zenoh_between_the_hosts";
    let Some(hosts) = two_hosts(test) else { return };
    let etc = EtcOmni::new("ns");
    let listen = format!("tcp/{ROBOT_IP}:{PORT}");
    let robot_cfg = etc.config("robot.json5");
    let router = hosts.omni(
        Host::Robot,
        "router",
        &["router", "--zenoh", robot_cfg.to_str().unwrap(), "--listen", &listen],
        &[],
    );
    let laptop = etc.config("laptop.json5");
    let users = etc.users();
    // The router may still be starting: the first client keeps trying for a while.
    assert!(
        laptop_opens(&hosts, "operator", &laptop, &listen, Some("operator"), Some(&users), 15_000),
        "the operator could not reach the robot's router across the link"
    );
    let wrong = etc.credentials("wrong", "operator", "not-the-password");
    assert!(!laptop_opens(&hosts, "wrong", &laptop, &listen, None, Some(&wrong), 1500));
    assert!(!laptop_opens(&hosts, "anonymous", &laptop, &listen, None, None, 1500));
    drop(router);
}

// ---------------------------------------------------------------------------------------------
// The deployment: robot.toml on the robot, laptop.toml on the laptop.

/// The MegaPi ports of configs/robot.toml's wiring, and the sign of each on the wire for a
/// forward twist (the left wheels, fl on 3 and rl on 11, are mounted reversed).
const FORWARD: [(u8, i16); 4] = [(3, -1), (2, 1), (11, -1), (10, 1)];

/// configs/robot.toml's deadman, seconds, read as the bridge reads it.
fn command_timeout_s() -> f64 {
    let path = omni_tests::workspace().join("configs/robot.toml");
    let robot: omni_mecanum::RobotConfig =
        omni_mecanum::config::load(&path).unwrap_or_else(|e| panic!("{e}"));
    robot.safety.command_timeout_s
}

/// A short course for the tests: 0.5 m ahead, then 0.3 m to the left; no dwell.
const COURSE: &str = "waypoints = [[0.5, 0.0, 0.0], [0.5, 0.3, 0.0]]
dwell_s = 0.0
loops = 1

[tolerance]
xy_m = 0.05
theta_rad = 0.1
";

/// Both hosts, the emulated board, and whatever runs on them. Fields drop in order: the
/// processes first, then the board, the files, the namespaces.
struct Deployment {
    procs: Vec<NsProc>,
    emulator: Emulator,
    etc: EtcOmni,
    hosts: TwoHosts,
    tls: bool,
    /// robot*.toml without its estimator (a benchmark publishes the poses instead).
    no_estimator: bool,
    /// One deployment at a time: each is a dozen processes, and the deadman bound is measured
    /// to the millisecond, so they must not starve each other of the two cores.
    _serial: std::sync::MutexGuard<'static, ()>,
}

static ONE_DEPLOYMENT_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl Deployment {
    /// `None` (after saying why) when this machine cannot run it.
    fn new(test: &str, tls: bool) -> Option<Deployment> {
        // A test that failed while holding the lock must not fail the others as well.
        let serial = ONE_DEPLOYMENT_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let hosts = two_hosts(test)?;
        let etc = EtcOmni::new(if tls { "tls" } else { "plain" });
        if tls && let Err(why) = etc.make_certs(&[ROBOT_IP]) {
            skip(test, &why);
            return None;
        }
        let emulator = Emulator::start(EmulatorConfig::default()).expect("the MegaPi emulator");
        Some(Deployment {
            procs: Vec::new(),
            emulator,
            etc,
            hosts,
            tls,
            no_estimator: false,
            _serial: serial,
        })
    }

    /// Where the laptop reaches the robot's router.
    fn endpoint(&self) -> String {
        format!("{}/{ROBOT_IP}:{PORT}", if self.tls { "tls" } else { "tcp" })
    }

    /// Where the robot's own nodes reach it (robot*.toml's `endpoint`).
    fn robot_local_endpoint(&self) -> String {
        format!("tcp/127.0.0.1:{}", if self.tls { 7448 } else { 7447 })
    }

    fn laptop_config(&self) -> PathBuf {
        self.etc.config(if self.tls { "laptop-tls.json5" } else { "laptop.json5" })
    }

    /// A shipped launch file installed for this test: configs and secrets from the test
    /// /etc/omni, the emulator's pty for /dev/megapi, the test course.
    fn launch_file(&self, name: &str) -> PathBuf {
        let shipped = omni_tests::workspace().join("configs/launch").join(name);
        let text = std::fs::read_to_string(&shipped).expect("a shipped launch file");
        let course = self.etc.dir.join("course.toml");
        std::fs::write(&course, COURSE).expect("write the course");
        let etc = self.etc.dir.display().to_string();
        let text = text
            .replace("configs/zenoh/", &format!("{etc}/zenoh/"))
            .replace("/etc/omni/", &format!("{etc}/"))
            .replace("/dev/megapi", &self.emulator.path().display().to_string())
            .replace("configs/courses/seed-robot.toml", &course.display().to_string());
        let text = if self.no_estimator { without_process(&text, "estimator") } else { text };
        let path = self.etc.dir.join(name);
        std::fs::write(&path, text).expect("write the launch file");
        path
    }

    fn launch(&mut self, host: Host, env: &[(&str, &str)]) -> usize {
        let (name, file) = match (host, self.tls) {
            (Host::Robot, false) => ("robot", "robot.toml"),
            (Host::Robot, true) => ("robot", "robot-tls.toml"),
            (Host::Laptop, false) => ("laptop", "laptop.toml"),
            (Host::Laptop, true) => ("laptop", "laptop-tls.toml"),
        };
        let file = self.launch_file(file);
        let mut args = vec!["launch".to_owned(), file.display().to_string()];
        if host == Host::Laptop {
            args.extend(["--connect".to_owned(), self.endpoint()]);
        }
        let users = self.etc.users().display().to_string();
        // This deployment's own e-stop latch (every two-host test's robot is named "robot").
        let state = self.etc.dir.join("state").display().to_string();
        let mut env: Vec<(&str, &str)> = env.to_vec();
        env.push((omni_runtime::session::CREDENTIALS_ENV, &users));
        env.push(("XDG_STATE_HOME", &state));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let p = self.hosts.omni(host, name, &args, &env);
        self.procs.push(p);
        self.procs.len() - 1
    }

    /// Starts robot.toml and waits until the bridge serves: it opened the port and zeroed the
    /// four motors.
    fn start_robot(&mut self, env: &[(&str, &str)]) -> usize {
        let i = self.launch(Host::Robot, env);
        let (ok, records) = self.emulator.wait_for(Duration::from_secs(30), |r| {
            FORWARD.iter().all(|(port, _)| r.iter().any(|m| m.port == *port))
        });
        assert!(ok, "the bridge never zeroed the motors: {records:?}\n{}", self.procs[i].log());
        i
    }

    /// A probe on `host` watching the robot's liveliness tokens (`alive <key>`, `gone <key>`).
    fn watch_alive(&mut self) -> usize {
        let job = job(serde_json::json!({
            "job": "watch_alive", "zenoh": self.etc.config("local.json5"),
            "connect": self.robot_local_endpoint(), "user": "viewer",
            "credentials": self.etc.users(), "robot": "robot",
        }));
        let p = self.hosts.probe(Host::Robot, "watch-alive", &job);
        self.procs.push(p);
        self.procs.len() - 1
    }

    /// `omni drive ARGS` on the laptop as `user`; its exit status.
    fn drive(&mut self, user: &str, args: &[&str]) -> std::process::ExitStatus {
        let mut all = vec!["drive"];
        all.extend_from_slice(args);
        self.laptop_tool(user, &all).0
    }

    /// `omni ARGS` on the laptop as `user`, to completion: exit status and output.
    fn laptop_tool(&mut self, user: &str, args: &[&str]) -> (std::process::ExitStatus, String) {
        let zenoh = self.laptop_config().display().to_string();
        let users = self.etc.users().display().to_string();
        let endpoint = self.endpoint();
        let mut all = args.to_vec();
        all.extend([
            "--robot",
            "robot",
            "--zenoh",
            &zenoh,
            "--connect",
            &endpoint,
            "--user",
            user,
            "--credentials",
            &users,
        ]);
        let mut p = self.hosts.omni(Host::Laptop, &format!("{}-{user}", args[0]), &all, &[]);
        let status = p.wait_exit(Duration::from_secs(30));
        let log = p.log();
        self.procs.push(p);
        let status =
            status.unwrap_or_else(|| panic!("omni {args:?} as {user} did not finish:\n{log}"));
        (status, log)
    }
}

/// A launch file's text without the `[[process]]` named `name`.
fn without_process(text: &str, name: &str) -> String {
    let mut parts = text.split("[[process]]");
    let head = parts.next().unwrap_or_default().to_owned();
    let named = format!("name = \"{name}\"");
    parts.filter(|p| !p.contains(&named)).fold(head, |acc, p| acc + "[[process]]" + p)
}

/// What each port ran at, record by record: (time, duties by FORWARD's port order) after each.
fn duty_states(records: &[MotorRecord]) -> Vec<(Instant, [i16; 4])> {
    let mut now = [0i16; 4];
    records
        .iter()
        .map(|r| {
            if let Some(i) = FORWARD.iter().position(|(p, _)| *p == r.port) {
                now[i] = r.duty;
            }
            (r.at, now)
        })
        .collect()
}

/// The checks every course run shares: real frames on the wiring's ports, zeros first, the
/// robot driven forward on the wire's signs, zeros at the end.
fn check_course_frames(records: &[MotorRecord]) {
    assert!(!records.is_empty(), "no motor frames at all");
    for r in records {
        assert!(FORWARD.iter().any(|(p, _)| *p == r.port), "a frame for port {}: {r:?}", r.port);
        assert!(r.duty.abs() <= 255, "a duty beyond the firmware's range: {r:?}");
        assert_eq!(r.opening, 1, "the bridge reopened the port: {r:?}");
    }
    assert!(
        records.iter().take(4).all(|r| r.duty == 0),
        "the first update is not zeros: {:?}",
        &records[..4]
    );
    let forward = duty_states(records).iter().any(|(_, d)| {
        d.iter().zip(FORWARD).all(|(duty, (_, sign))| *duty != 0 && duty.signum() == sign)
    });
    assert!(forward, "the robot was never driven forward on the wire's signs");
}

/// Waits until all four motors are at zero; the records.
fn wait_all_zero(emulator: &Emulator, timeout: Duration) -> Vec<MotorRecord> {
    let (ok, records) = emulator.wait_for(timeout, |r| {
        duty_states(r).last().is_some_and(|(_, d)| d.iter().all(|x| *x == 0))
    });
    assert!(ok, "the motors did not come to zero");
    records
}

/// A course over the link: the laptop launch ends by itself when the planner is done.
fn run_course(test: &str, tls: bool, robot_env: &[(&str, &str)], laptop_env: &[(&str, &str)]) {
    let Some(mut d) = Deployment::new(test, tls) else { return };
    d.start_robot(robot_env);
    let laptop = d.launch(Host::Laptop, laptop_env);
    let status = d.procs[laptop].wait_exit(Duration::from_secs(90));
    assert!(
        status.is_some_and(|s| s.success()),
        "the course did not complete ({status:?}):\n{}",
        d.procs[laptop].log()
    );
    let records = wait_all_zero(&d.emulator, Duration::from_secs(5));
    check_course_frames(&records);
    let robot = &mut d.procs[0];
    assert!(robot.is_running(), "the robot's launch died:\n{}", robot.log());
}

#[test]
fn short_course_completes_across_the_link() {
    run_course("short_course_completes_across_the_link", false, &[], &[]);
}

#[test]
fn short_course_completes_across_the_link_over_mutual_tls() {
    run_course("short_course_completes_across_the_link_over_mutual_tls", true, &[], &[]);
}

/// The hosts' clocks disagree by two hours (stamps shifted on both sides): every staleness
/// check is on local receive time, so nothing notices.
#[test]
fn clocks_two_hours_apart_change_nothing() {
    let hour_ns = 3_600_000_000_000i64;
    let (ahead, behind) = (hour_ns.to_string(), (-hour_ns).to_string());
    run_course(
        "clocks_two_hours_apart_change_nothing",
        false,
        &[(omni_runtime::clock::STAMP_OFFSET_ENV, &behind)],
        &[(omni_runtime::clock::STAMP_OFFSET_ENV, &ahead)],
    );
}

#[test]
fn cut_link_stops_the_motors_and_the_course_resumes_when_it_returns() {
    let test = "cut_link_stops_the_motors_and_the_course_resumes_when_it_returns";
    let Some(mut d) = Deployment::new(test, false) else { return };
    let robot = d.start_robot(&[]);
    let watch = d.watch_alive();
    let laptop = d.launch(Host::Laptop, &[]);
    let is_moving =
        |r: &[MotorRecord]| duty_states(r).last().is_some_and(|(_, d)| d.iter().any(|x| *x != 0));
    let (moving, _) = d.emulator.wait_for(Duration::from_secs(60), is_moving);
    assert!(moving, "the robot never moved:\n{}", d.procs[laptop].log());

    d.hosts.cut_link();
    let cut = Instant::now();
    // Nothing crosses any more: the bridge's deadman must stop the motors by itself.
    let records = wait_all_zero(&d.emulator, Duration::from_secs(3));
    let zero_at = duty_states(&records)
        .iter()
        .rev()
        .take_while(|(at, d)| *at >= cut && d.iter().all(|x| *x == 0))
        .last()
        .map(|(at, _)| *at)
        .unwrap_or(cut);
    let stopped_after = zero_at.saturating_duration_since(cut);
    eprintln!("link cut: all motors at zero {:.1} ms later", stopped_after.as_secs_f64() * 1e3);
    // The figure is the benchmark's (BENCHMARKS.md); a test on a shared machine only catches a
    // deadman that waits for something other than its deadline (see the bridge's own tests).
    let bound = Duration::from_secs_f64(command_timeout_s() + 0.25);
    let said = d.procs[robot].log();
    let said = said.lines().filter(|l| l.contains("deadman: ")).collect::<Vec<_>>();
    eprintln!("link cut: the bridge says {said:?}");
    assert!(
        stopped_after <= bound,
        "motors at zero {stopped_after:?} after the cut (> {bound:?}): the deadman did not fire \
         at its deadline; the bridge says {said:?}"
    );

    // The bridge stays up: it keeps writing (keepalive zeros) and never reopens the port.
    let (alive, _) = d.emulator.wait_for(Duration::from_secs(5), |r| {
        r.iter().any(|m| m.at > zero_at + Duration::from_millis(300))
    });
    assert!(alive && d.procs[robot].is_running(), "the bridge stopped:\n{}", d.procs[robot].log());
    // The router normally gives the laptop up once the link's lease expires; keep the link
    // down until it has (or 20 s have passed: whether the session survived or was dropped, the
    // laptop must carry on by itself once the link is back, which is what is asserted next).
    let dropped = {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if d.procs[watch].probe_lines().iter().any(|l| l == "gone omni/robot/alive/controller")
            {
                break true;
            }
            if Instant::now() >= deadline {
                break false;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    eprintln!(
        "link down: the router {} the laptop's session",
        if dropped { "dropped" } else { "kept" }
    );
    let restored = Instant::now();
    d.hosts.restore_link();
    // ...and the laptop comes back by itself, and the course goes on to its end.
    if dropped {
        omni_tests::eventually(
            "the laptop's controller to reconnect",
            Duration::from_secs(20),
            || {
                let lines = d.procs[watch].probe_lines();
                lines.iter().filter(|l| *l == "alive omni/robot/alive/controller").count() >= 2
            },
        );
    }
    let (resumed, _) = d.emulator.wait_for(Duration::from_secs(30), |r| {
        duty_states(r).iter().any(|(at, d)| *at > restored && d.iter().any(|x| *x != 0))
    });
    assert!(resumed, "the robot did not move again after the link came back");
    let status = d.procs[laptop].wait_exit(Duration::from_secs(90));
    assert!(
        status.is_some_and(|s| s.success()),
        "the course did not complete after the link came back ({status:?}):\n{}",
        d.procs[laptop].log()
    );
    let records = wait_all_zero(&d.emulator, Duration::from_secs(5));
    check_course_frames(&records);
    assert!(d.procs[robot].is_running(), "the robot's launch died:\n{}", d.procs[robot].log());
}

/// The emulated board's truth: the ideal plant (the simulator's, as `omni megapi-emulator
/// --plant` drives it) run on every motor frame the board received, at its time.
fn truth_of(records: &[MotorRecord]) -> omni_protocol::Pose2 {
    let path = omni_tests::workspace().join("configs/robot.toml");
    let robot: omni_mecanum::RobotConfig =
        omni_mecanum::config::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let wiring = robot.drive_model().wiring;
    let plant_config = omni_simulator::PlantConfig::default();
    let mut plant = omni_simulator::Plant::new(&robot, &plant_config, Default::default());
    let mut duty = [0i16; 4];
    let Some(mut at) = records.first().map(|r| r.at) else { return plant.pose() };
    for r in records {
        plant.step(duty, (r.at - at).as_secs_f64());
        at = r.at;
        if let Some(i) = wiring.iter().position(|w| w.port == r.port) {
            duty[i] = r.duty * i16::from(wiring[i].sign);
        }
    }
    plant.pose()
}

/// The fault-injection suite's two-host case (issue 13, tests/tests/faults.rs has the others):
/// the link cut for 2 s mid-course. The laptop's sessions outlive that (the links' lease is 4 s),
/// so what was published meanwhile crosses once the link is back.
#[test]
fn link_cut_for_2s_mid_course_costs_the_odometry_nothing() {
    link_cut_mid_course("link_cut_for_2s_mid_course_costs_the_odometry_nothing", 2);
}

/// A cut longer than the links' lease: the router drops the laptop's sessions, and whatever
/// the robot published meanwhile never reaches the laptop. The estimator runs beside the bridge
/// (configs/launch/robot.toml), so its input never crossed the link: nothing is lost.
#[test]
fn link_cut_longer_than_the_lease_costs_the_odometry_nothing() {
    link_cut_mid_course("link_cut_longer_than_the_lease_costs_the_odometry_nothing", 6);
}

fn link_cut_mid_course(test: &str, cut_s: u64) {
    let Some(d) = Deployment::new(test, false) else { return };
    course_with_fault(d, &format!("link cut {cut_s} s (two hosts)"), |d| {
        d.hosts.cut_link();
        // The fault itself: the link is down for this long.
        std::thread::sleep(Duration::from_secs(cut_s));
        d.hosts.restore_link();
    });
}

/// The estimator on the robot killed with -9 mid-course and started again, through the shipped
/// router's access policy: it resumes from the newest pose (kept by the bridge) and recovers the
/// wheel states it missed from the bridge's cache.
#[test]
fn estimator_restarted_on_the_robot_resumes_through_the_policy() {
    let test = "estimator_restarted_on_the_robot_resumes_through_the_policy";
    let Some(mut d) = Deployment::new(test, false) else { return };
    // This test's own estimator on the robot, as robot.toml runs it.
    d.no_estimator = true;
    let users = d.etc.users().display().to_string();
    let zenoh = d.etc.config("local.json5").display().to_string();
    let connect = d.robot_local_endpoint();
    let args = [
        "estimator",
        "--robot-config",
        "configs/robot.toml",
        "--robot",
        "robot",
        "--zenoh",
        &zenoh,
        "--connect",
        &connect,
        "--user",
        "estimator",
        "--credentials",
        &users,
    ];
    let first = d.hosts.omni(Host::Robot, "estimator", &args, &[]);
    d.procs.push(first);
    let first = d.procs.len() - 1;
    course_with_fault(d, "estimator restarted on the robot (two hosts)", |d| {
        // Well into the first leg: the pose it resumes from is far from the origin.
        let (far, _) = d.emulator.wait_for(Duration::from_secs(30), |r| truth_of(r).x > 0.2);
        assert!(far, "the robot never got 0.2 m ahead");
        d.procs[first].kill9();
        // The fault itself: no estimator for half a second.
        std::thread::sleep(Duration::from_millis(500));
        let again = d.hosts.omni(Host::Robot, "estimator", &args, &[]);
        d.procs.push(again);
    });
}

/// Runs the test course across the link with `fault` injected once the robot moves; the course
/// completes and the estimator's last pose is within 3 cm and 0.5 deg of the board's truth.
fn course_with_fault(mut d: Deployment, case: &str, fault: impl FnOnce(&mut Deployment)) {
    d.start_robot(&[]);
    // Every pose, watched on the robot from the start (wherever the estimator runs).
    let (zenoh, users) = (d.etc.config("local.json5"), d.etc.users());
    let (zenoh, users, connect) =
        (zenoh.to_str().expect("utf-8"), users.to_str().expect("utf-8"), d.robot_local_endpoint());
    let what = ["echo", "pose", "--json", "--robot", "robot"];
    let auth =
        ["--zenoh", zenoh, "--connect", &connect, "--user", "viewer", "--credentials", users];
    let echo = d.hosts.omni(Host::Robot, "echo-pose", &[&what[..], &auth[..]].concat(), &[]);
    d.procs.push(echo);
    let echo = d.procs.len() - 1;
    let laptop = d.launch(Host::Laptop, &[]);
    let is_moving =
        |r: &[MotorRecord]| duty_states(r).last().is_some_and(|(_, d)| d.iter().any(|x| *x != 0));
    let (moving, _) = d.emulator.wait_for(Duration::from_secs(60), is_moving);
    assert!(moving, "the robot never moved:\n{}", d.procs[laptop].log());
    fault(&mut d);
    let status = d.procs[laptop].wait_exit(Duration::from_secs(90));
    assert!(
        status.is_some_and(|s| s.success()),
        "the course did not complete after the link came back ({status:?}):\n{}",
        d.procs[laptop].log()
    );
    let records = wait_all_zero(&d.emulator, Duration::from_secs(5));
    let truth = truth_of(&records);
    // The estimator's newest pose at rest, as the robot's echo saw it.
    let last_pose = |echo: &NsProc| -> Option<serde_json::Value> {
        let log = echo.log();
        let line = log.lines().rev().find(|l| l.starts_with('{'))?;
        serde_json::from_str(line).ok()
    };
    let at_rest = |v: &serde_json::Value| {
        ["vx", "vy", "wz"].iter().all(|k| v["twist"][k].as_f64() == Some(0.0))
    };
    // (An estimator that stopped with the laptop's launch never publishes one: its last pose.)
    let deadline = Instant::now() + Duration::from_secs(10);
    while !last_pose(&d.procs[echo]).is_some_and(|v| at_rest(&v)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let v = last_pose(&d.procs[echo]).expect("no pose at all");
    let est = |k: &str| v["pose"][k].as_f64().unwrap_or(f64::NAN);
    let cm = (est("x") - truth.x).hypot(est("y") - truth.y) * 100.0;
    let deg = omni_mecanum::se2::wrap_angle(est("theta") - truth.theta).abs().to_degrees();
    eprintln!(
        "FAULT {case}: truth ({:.3}, {:.3}, {:.1} deg) estimate ({:.3}, {:.3}, \
         {:.1} deg): error {cm:.2} cm {deg:.2} deg",
        truth.x,
        truth.y,
        truth.theta.to_degrees(),
        est("x"),
        est("y"),
        est("theta").to_degrees()
    );
    // The truth is the board's: the duties integrated from when each frame reached its end of
    // the pty, and the pty's hop and the emulator's thread make a frame 70-90 ms late on a
    // loaded machine (BENCHMARKS.md, "The deadman"): a change of speed of 0.3 m/s that late
    // moves the truth 2-3 cm from the wheels' own account, with nothing lost (loop runs at load
    // 3-4 measured 1.19 cm, all in x, and 2.64 cm, all in y, the axis being driven). Motion lost
    // across the cut would be the course's speed times the cut: tens of centimetres.
    assert!(cm <= 3.0 && deg <= 0.5, "estimate {v} vs truth {truth:?}: {cm:.2} cm {deg:.2} deg");
}

/// Nobody without a password gets a session; an authenticated user who is not a commander
/// (`planner`) publishes twists that never reach a motor; the `operator` drives.
fn strangers_and_planners_cannot_move_the_robot(test: &str, tls: bool) {
    let Some(mut d) = Deployment::new(test, tls) else { return };
    d.start_robot(&[]);
    let laptop = d.laptop_config();
    let endpoint = d.endpoint();
    let wrong = d.etc.credentials("wrong", "operator", "not-the-password");
    let users = d.etc.users();
    // A control: with the right password the same client gets in.
    let ok =
        laptop_opens(&d.hosts, "viewer", &laptop, &endpoint, Some("viewer"), Some(&users), 15_000);
    assert!(ok, "the viewer could not reach the robot's router");
    assert!(!laptop_opens(&d.hosts, "wrong", &laptop, &endpoint, None, Some(&wrong), 1500));
    assert!(!laptop_opens(&d.hosts, "anonymous", &laptop, &endpoint, None, None, 1500));

    // Watching from the laptop: a viewer receives the bridge's wheel states.
    let echo = d.laptop_tool("viewer", &["echo", "wheels", "-n", "3"]);
    assert!(echo.0.success(), "omni echo as viewer: {}\n{}", echo.0, echo.1);
    assert_eq!(
        echo.1.lines().filter(|l| l.contains("omni/robot/state/wheels")).count(),
        3,
        "{}",
        echo.1
    );

    robot_users_hold_only_on_the_robot(&mut d);

    let status = d.drive("planner", &["--vx", "0.2", "--duration", "1", "--wait", "10"]);
    assert!(status.success(), "omni drive as planner: {status}");
    let records = d.emulator.records();
    let moved: Vec<&MotorRecord> = records.iter().filter(|r| r.duty != 0).collect();
    assert!(
        moved.is_empty(),
        "the planner's twists moved a motor: {} nonzero frames, first {:?}",
        moved.len(),
        moved.first()
    );
    assert!(records.len() >= 8, "the bridge wrote too little to tell: {records:?}");

    let status = d.drive("operator", &["--vx", "0.2", "--duration", "1", "--wait", "10"]);
    assert!(status.success(), "omni drive as operator: {status}");
    let records = wait_all_zero(&d.emulator, Duration::from_secs(5));
    let forward = duty_states(&records).iter().any(|(_, d)| {
        d.iter().zip(FORWARD).all(|(duty, (_, sign))| *duty != 0 && duty.signum() == sign)
    });
    assert!(forward, "the operator's drive did not move the robot forward: {records:?}");
}

/// The estimator and the bridge run on the robot: their users' rights hold on its loopback only
/// (configs/zenoh/robot*.json5). A pose put as `estimator` from the laptop never arrives; the
/// same put on the robot does.
fn robot_users_hold_only_on_the_robot(d: &mut Deployment) {
    let users = d.etc.users();
    let watch = d.hosts.probe(
        Host::Robot,
        "watch-poses",
        &job(serde_json::json!({
            "job": "watch_poses", "zenoh": d.etc.config("local.json5"),
            "connect": d.robot_local_endpoint(), "user": "viewer", "credentials": users,
        })),
    );
    d.procs.push(watch);
    let watch = d.procs.len() - 1;
    omni_tests::eventually("the pose watcher", Duration::from_secs(20), || {
        d.procs[watch].probe_lines().iter().any(|l| l == "watching")
    });
    let put = |host: Host, zenoh: PathBuf, connect: String, x: f64| {
        let job = job(serde_json::json!({
            "job": "put_poses", "zenoh": zenoh, "connect": connect, "user": "estimator",
            "credentials": users, "x": x,
        }));
        let mut p = d.hosts.probe(host, &format!("put-poses-{x}"), &job);
        let status = p.wait_exit(Duration::from_secs(30));
        assert!(status.is_some_and(|s| s.success()), "put_poses failed:\n{}", p.log());
    };
    put(Host::Laptop, d.laptop_config(), d.endpoint(), 42.0);
    put(Host::Robot, d.etc.config("local.json5"), d.robot_local_endpoint(), 43.0);
    omni_tests::eventually("the robot's own put to arrive", Duration::from_secs(10), || {
        d.procs[watch].probe_lines().iter().any(|l| l == "pose 43")
    });
    let lines = d.procs[watch].probe_lines();
    assert!(!lines.iter().any(|l| l == "pose 42"), "a pose from the laptop as estimator arrived");
}

#[test]
fn strangers_and_planners_cannot_move_the_robot_across_the_link() {
    strangers_and_planners_cannot_move_the_robot(
        "strangers_and_planners_cannot_move_the_robot_across_the_link",
        false,
    );
}

#[test]
fn strangers_and_planners_cannot_move_the_robot_over_mutual_tls() {
    strangers_and_planners_cannot_move_the_robot(
        "strangers_and_planners_cannot_move_the_robot_over_mutual_tls",
        true,
    );
}

// ---------------------------------------------------------------------------------------------
// Latency: pose -> twist -> serial write, across the link.

/// CLOCK_MONOTONIC, nanoseconds: the clock `Instant` reads on Linux, shared by every process
/// and namespace of the machine, so times taken in the laptop's probe and at the emulator in
/// this process compare directly.
fn mono_ns() -> i128 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec we own.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
}

/// For each pose (its publish time), the time until the first motor frame that differs from
/// what the motors ran when it was published, if one came before the next pose.
fn pose_to_frame_latencies(poses: &[i128], records: &[MotorRecord]) -> (Vec<f64>, usize) {
    let (now_i, now_m) = (Instant::now(), mono_ns());
    let at_ns = |at: Instant| now_m - now_i.saturating_duration_since(at).as_nanos() as i128;
    let frames: Vec<(i128, u8, i16)> =
        records.iter().map(|r| (at_ns(r.at), r.port, r.duty)).collect();
    let mut latencies = Vec::new();
    let mut unmatched = 0;
    for (i, &t) in poses.iter().enumerate() {
        let next = poses.get(i + 1).copied().unwrap_or(i128::MAX);
        let mut running = std::collections::BTreeMap::new();
        for &(_, port, duty) in frames.iter().take_while(|(at, _, _)| *at <= t) {
            running.insert(port, duty);
        }
        let changed = frames
            .iter()
            .skip_while(|(at, _, _)| *at <= t)
            .take_while(|(at, _, _)| *at < next)
            .find(|(_, port, duty)| running.get(port) != Some(duty));
        match changed {
            Some((at, _, _)) => latencies.push((at - t) as f64 / 1e6),
            None => unmatched += 1,
        }
    }
    (latencies, unmatched)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// The robot publishes poses (in place of its estimator) at 50 Hz to the laptop's controller,
/// whose twists come back across the link; the robot's bridge writes the resulting wheel duties
/// to the emulated MegaPi (no baud-rate emulation: the
/// time is that of the bridge's write reaching the pty). Plain TCP, then mutual TLS.
#[test]
#[ignore = "a benchmark: cargo test -p omni-tests --test two_hosts -- --ignored latency --nocapture"]
fn latency_pose_to_serial_write_across_the_link() {
    let test = "latency_pose_to_serial_write_across_the_link";
    for tls in [false, true] {
        let Some(mut d) = Deployment::new(test, tls) else { return };
        // The probe's poses stand in for the estimator's.
        d.no_estimator = true;
        d.start_robot(&[]);
        let zenoh = d.laptop_config().display().to_string();
        let users = d.etc.users().display().to_string();
        let endpoint = d.endpoint();
        let controller = d.hosts.omni(
            Host::Laptop,
            "controller",
            &[
                "controller",
                "--robot",
                "robot",
                "--zenoh",
                &zenoh,
                "--connect",
                &endpoint,
                "--user",
                "controller",
                "--credentials",
                &users,
            ],
            &[],
        );
        d.procs.push(controller);
        let count = 1000;
        // On the robot, where the estimator runs (the estimator's rights hold on loopback only).
        let job = job(serde_json::json!({
            "job": "latency", "zenoh": d.etc.config("local.json5"),
            "connect": d.robot_local_endpoint(), "user": "estimator",
            "goal_user": "planner", "credentials": users, "count": count, "warmup": 50,
            "period_ms": 20,
        }));
        let mut probe = d.hosts.probe(Host::Robot, "latency", &job);
        let status = probe.wait_exit(Duration::from_secs(120));
        assert!(status.is_some_and(|s| s.success()), "the latency probe failed:\n{}", probe.log());
        let poses: Vec<i128> = probe
            .probe_lines()
            .iter()
            .filter_map(|l| l.strip_prefix("pose "))
            .filter_map(|l| l.split_whitespace().nth(1)?.parse().ok())
            .collect();
        assert_eq!(poses.len(), count, "the probe did not report every pose");
        let (mut ms, unmatched) = pose_to_frame_latencies(&poses, &d.emulator.records());
        assert!(!ms.is_empty(), "no pose changed a motor frame");
        ms.sort_by(f64::total_cmp);
        eprintln!(
            "LATENCY {} pose -> twist -> serial write across the link: n={} (unmatched {unmatched}) \
             p50={:.3} ms p90={:.3} ms p99={:.3} ms max={:.3} ms",
            if tls { "mutual TLS" } else { "plain TCP " },
            ms.len(),
            percentile(&ms, 0.5),
            percentile(&ms, 0.9),
            percentile(&ms, 0.99),
            ms[ms.len() - 1],
        );
    }
}

/// Not a test: the two-host tests run this test executable inside a namespace with
/// `OMNI_PROBE` set to a JSON job, to do what `omni` has no command for. It prints its
/// findings as `PROBE ...` lines. Without `OMNI_PROBE` it does nothing.
#[test]
#[ignore = "a helper the two-host tests run inside a network namespace"]
fn probe() {
    let Ok(text) = std::env::var("OMNI_PROBE") else { return };
    let job: serde_json::Value = serde_json::from_str(&text).expect("OMNI_PROBE is JSON");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime");
    match job["job"].as_str() {
        Some("open") => rt.block_on(probe_open(&job)),
        Some("watch_alive") => rt.block_on(probe_watch_alive(&job)),
        Some("latency") => rt.block_on(probe_latency(&job)),
        Some("watch_poses") => rt.block_on(probe_watch_poses(&job)),
        Some("put_poses") => rt.block_on(probe_put_poses(&job)),
        other => panic!("unknown probe job {other:?}"),
    }
}

fn zenoh_args(job: &serde_json::Value) -> omni_runtime::ZenohArgs {
    let s = |k: &str| job[k].as_str().map(str::to_owned);
    omni_runtime::ZenohArgs {
        zenoh: s("zenoh").map(Into::into),
        connect: s("connect").into_iter().collect(),
        user: s("user"),
        credentials: s("credentials").map(Into::into),
        ..Default::default()
    }
}

/// `open`: opens a session (giving up after `give_up_ms`), says `open ok` or `open refused`.
async fn probe_open(job: &serde_json::Value) {
    let mut config = omni_runtime::session::config(&zenoh_args(job)).expect("probe config");
    let give_up_ms = job["give_up_ms"].as_u64().unwrap_or(1500);
    config.insert_json5("connect/timeout_ms", &give_up_ms.to_string()).expect("timeout");
    config.insert_json5("connect/exit_on_failure", "true").expect("exit_on_failure");
    match zenoh::open(config).await {
        Ok(session) => {
            println!("PROBE open ok");
            let _ = session.close().await;
        }
        Err(e) => println!("PROBE open refused: {e}"),
    }
}

/// `watch_alive`: prints `alive KEY` / `gone KEY` for the robot's liveliness tokens until killed.
async fn probe_watch_alive(job: &serde_json::Value) {
    let config = omni_runtime::session::config(&zenoh_args(job)).expect("probe config");
    let session = zenoh::open(config).await.expect("the watcher opens a session");
    let robot = job["robot"].as_str().unwrap_or("robot");
    let _subscriber = session
        .liveliness()
        .declare_subscriber(format!("omni/{robot}/alive/*"))
        .history(true)
        .callback(|s| {
            let what = match s.kind() {
                zenoh::sample::SampleKind::Put => "alive",
                zenoh::sample::SampleKind::Delete => "gone",
            };
            println!("PROBE {what} {}", s.key_expr());
        })
        .await
        .expect("liveliness subscriber");
    println!("PROBE watching");
    std::future::pending::<()>().await;
}

/// `watch_poses`: prints `pose X` for every `state/pose` whose x is a whole number (the test's
/// marks; the estimator's own poses are not) until killed.
async fn probe_watch_poses(job: &serde_json::Value) {
    let config = omni_runtime::session::config(&zenoh_args(job)).expect("probe config");
    let session = zenoh::open(config).await.expect("the watcher opens a session");
    let _subscriber = session
        .declare_subscriber("omni/robot/state/pose")
        .callback(|s| {
            let bytes = s.payload().to_bytes();
            if let Ok(p) = omni_protocol::decode::<omni_protocol::PoseEstimate>(&bytes)
                && p.pose.x.fract() == 0.0
                && p.pose.x != 0.0
            {
                println!("PROBE pose {}", p.pose.x);
            }
        })
        .await
        .expect("pose subscriber");
    println!("PROBE watching");
    std::future::pending::<()>().await;
}

/// `put_poses`: puts 20 poses at x = `x` on `state/pose`, 20 ms apart, then closes.
async fn probe_put_poses(job: &serde_json::Value) {
    use omni_protocol::{Header, Message as _, Pose2, PoseEstimate, Twist2};
    let config = omni_runtime::session::config(&zenoh_args(job)).expect("probe config");
    let session = zenoh::open(config).await.expect("the probe opens a session");
    let x = job["x"].as_f64().expect("x");
    for i in 0..20 {
        let pose = PoseEstimate {
            header: Header::new(i, 0),
            pose: Pose2::new(x, 0.0, 0.0),
            twist: Twist2::ZERO,
            gaps: 0,
            last_gap_s: 0.0,
            covariance: [0.0; 6],
            through: None,
        };
        let bytes = omni_protocol::encode(&pose);
        // A refused put is dropped at the router: the sender is not told.
        let _ = session.put("omni/robot/state/pose", bytes).encoding(PoseEstimate::ENCODING).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let _ = session.close().await;
}

/// `latency`: waits for the controller, gives it a far goal (as `goal_user`: only the planner
/// and the operator may put goals), then publishes `count` poses (as `user`, after `warmup`
/// unreported ones) every `period_ms`, heading alternately +-0.3 rad so that each one changes
/// the twist; prints `pose I MONO_NS` just before each put.
async fn probe_latency(job: &serde_json::Value) {
    use omni_protocol::{Goal, Header, Pose2, PoseEstimate, Tolerance, Twist2};
    let args = omni_runtime::CommonArgs {
        robot: omni_protocol::RobotName::new("robot").expect("robot name"),
        zenoh: zenoh_args(job),
    };
    let node = omni_runtime::Node::start("latency-probe", &args).await.expect("probe node");
    node.wait_for(&["controller", "motor-bridge"], Duration::from_secs(60))
        .await
        .expect("the controller and the bridge come alive");
    let mut goal_args = args.clone();
    goal_args.zenoh.user = job["goal_user"].as_str().map(str::to_owned);
    let goal_node =
        omni_runtime::Node::start("latency-goals", &goal_args).await.expect("goal probe node");
    let goals = goal_node.publisher::<Goal>().await.expect("goal publisher");
    let poses = node.publisher::<PoseEstimate>().await.expect("pose publisher");
    let count = job["count"].as_u64().unwrap_or(500);
    let warmup = job["warmup"].as_u64().unwrap_or(50);
    let period = Duration::from_millis(job["period_ms"].as_u64().unwrap_or(20));
    let goal = Goal {
        header: Header::default(),
        id: 1,
        pose: Pose2::new(10.0, 0.0, 0.0),
        tolerance: Tolerance { xy_m: 0.01, theta_rad: 0.01 },
        last: true,
    };
    let mut tick = tokio::time::interval(period);
    for i in 0..warmup + count {
        if i % 25 == 0 {
            goals.put(goal).await.expect("put goal");
        }
        tick.tick().await;
        let theta = if i % 2 == 0 { 0.3 } else { -0.3 };
        let pose = PoseEstimate {
            header: Header::default(),
            pose: Pose2::new(0.0, 0.0, theta),
            twist: Twist2::ZERO,
            gaps: 0,
            last_gap_s: 0.0,
            covariance: [0.0; 6],
            through: None,
        };
        let t = mono_ns();
        poses.put(pose).await.expect("put pose");
        if i >= warmup {
            println!("PROBE pose {} {t}", i - warmup);
        }
    }
    println!("PROBE done");
    goal_node.close("done").await;
    node.close("done").await;
}
