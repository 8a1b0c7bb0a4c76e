//! A fleet on one Zenoh network: a router per robot, meshed through a lab router (docs/DEPLOY.md,
//! "A fleet: a router per robot, meshed through a lab router"), on five hosts of one machine
//! (hosts/mod.rs's [`Lab`]: the lab's namespace holds a bridge, every other host one veth to it).
//!
//! * robot1, robot2, robot3 (10.232.0.11-13): configs/launch/mesh-robot.toml's processes,
//!   `--robot robotK`: the robot's router (configs/zenoh/mesh-robot.json5, connecting to the lab
//!   router), the simulator and the estimator, clients of their own router;
//! * lab (10.232.0.1): configs/launch/mesh-lab.toml's: the lab router (mesh-lab.json5) and each
//!   robot's controller and planner, so every pose and every twist crosses that robot's link;
//! * laptop (10.232.0.15): a client of the lab router only (configs/zenoh/laptop.json5).
//!
//! The test's own Zenoh sessions run inside the namespaces: this test executable run again there
//! (its `probe`, as in two_hosts.rs), printing what it sees with CLOCK_MONOTONIC times, the clock
//! every namespace shares. Needs root and `ip`; skips with the reason otherwise, fails under CI
//! (`CI` set, [`omni_tests::skip`]). `cargo test -p omni-tests --test mesh -- --nocapture` prints
//! the figures (`MESH ...`).

mod hosts;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use hosts::{LAB, Lab, NsProc, ProbeLines};
use omni::run::launch::LaunchFile;

const ROBOTS: [&str; 3] = ["robot1", "robot2", "robot3"];
const LAPTOP: &str = "laptop";
/// The robot whose link is cut.
const CUT: &str = "robot2";
/// Every router's port (each on its own host).
const PORT: u16 = 7447;

/// A short course: 0.5 m ahead, then 0.3 m to the left; no dwell, once.
const COURSE: &str = "waypoints = [[0.5, 0.0, 0.0], [0.5, 0.3, 0.0]]
dwell_s = 0.0
loops = 1

[tolerance]
xy_m = 0.05
theta_rad = 0.1
";

fn lab(test: &str) -> Option<Lab> {
    let mut labels = ROBOTS.to_vec();
    labels.push(LAPTOP);
    match Lab::new(&labels) {
        Ok(lab) => Some(lab),
        Err(why) => {
            omni_tests::skip(test, &why);
            None
        }
    }
}

fn shipped_launch(name: &str) -> LaunchFile {
    let path = omni_tests::workspace().join("configs/launch").join(name);
    LaunchFile::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// configs/robot.toml's deadman, seconds (the simulator's built-in robot config is that file).
fn command_timeout_s() -> f64 {
    let path = omni_tests::workspace().join("configs/robot.toml");
    let robot: omni_mecanum::RobotConfig =
        omni_mecanum::config::load(&path).unwrap_or_else(|e| panic!("{e}"));
    robot.safety.command_timeout_s
}

/// The value after `flag` in a command line.
fn arg<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    let i = args.iter().position(|a| a == flag)?;
    args.get(i + 1).map(String::as_str)
}

/// CLOCK_MONOTONIC, nanoseconds: shared by every process and namespace of the machine, so the
/// probes' times and this process's compare directly.
fn mono_ns() -> i128 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec we own.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
}

fn ms(ns: i128) -> f64 {
    ns as f64 / 1e6
}

/// Polls `f` every 50 ms (the probes' logs are read whole each time) until it gives a value;
/// panics naming `what` after `timeout`.
fn wait_for<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out after {timeout:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// What the laptop's probe saw: (robot, time) of each `pose` line (the first pose of each robot,
/// then at most one every 200 ms).
fn laptop_poses(p: &NsProc) -> Vec<(String, i128)> {
    p.probe_lines()
        .iter()
        .filter_map(|l| {
            let mut w = l.strip_prefix("pose ")?.split_whitespace();
            Some((w.next()?.to_owned(), w.next()?.parse().ok()?))
        })
        .collect()
}

/// A log line's time of day, seconds (the nodes' log lines start with an RFC 3339 UTC stamp).
fn log_time(line: &str) -> Option<f64> {
    let (_, time) = line.split_whitespace().next()?.split_once('T')?;
    let mut hms = time.trim_end_matches('Z').split(':');
    let (h, m, s): (f64, f64, f64) =
        (hms.next()?.parse().ok()?, hms.next()?.parse().ok()?, hms.next()?.parse().ok()?);
    Some(h * 3600.0 + m * 60.0 + s)
}

/// A planner's course time, seconds: from its first goal to `course done`, by its own log.
fn course_time(planner: &NsProc) -> Option<f64> {
    let log = planner.log();
    let first = log.lines().find(|l| l.contains(" goal 1/")).and_then(log_time)?;
    let done = log.lines().find(|l| l.contains("course done")).and_then(log_time)?;
    Some((done - first).rem_euclid(86_400.0))
}

/// When the laptop's probe saw `key`'s liveliness token `what` (`alive` or `gone`).
fn token_times(p: &NsProc, what: &str, key: &str) -> Vec<i128> {
    p.probe_lines()
        .iter()
        .filter_map(|l| {
            let mut w = l.strip_prefix(what)?.strip_prefix(' ')?.split_whitespace();
            (w.next()? == key).then_some(())?;
            w.next()?.parse().ok()
        })
        .collect()
}

/// One `truth` or `pose` line of the robot watcher: time, pose, twist (zero for poses).
#[derive(Debug, Clone, Copy)]
struct Seen {
    at: i128,
    x: f64,
    y: f64,
    theta: f64,
    speed: f64,
    wz: f64,
}

fn seen(p: &NsProc, what: &str) -> Vec<Seen> {
    p.probe_lines()
        .iter()
        .filter_map(|l| {
            let mut w = l.strip_prefix(what)?.strip_prefix(' ')?.split_whitespace();
            let at = w.next()?.parse().ok()?;
            let v: Vec<f64> = w.map(str::parse).collect::<Result<_, _>>().ok()?;
            let [x, y, theta, vx, vy, wz] = v[..] else { return None };
            Some(Seen { at, x, y, theta, speed: vx.hypot(vy), wz })
        })
        .collect()
}

fn at_rest(s: &Seen) -> bool {
    s.speed < 1e-3 && s.wz.abs() < 1e-3
}

/// The hosts and what runs on them. Fields drop in order: the processes, then the namespaces.
struct Fleet {
    procs: Vec<NsProc>,
    lab: Lab,
    course: PathBuf,
}

impl Fleet {
    fn spawn(&mut self, host: &str, name: &str, args: &[String]) -> usize {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let p = self.lab.omni(host, name, &args, &[]);
        self.procs.push(p);
        self.procs.len() - 1
    }

    fn probe(&mut self, host: &str, name: &str, job: serde_json::Value) -> usize {
        let p = self.lab.probe(host, name, &job.to_string());
        self.procs.push(p);
        self.procs.len() - 1
    }

    fn lab_endpoint(&self) -> String {
        format!("tcp/{}:{PORT}", self.lab.ip(LAB))
    }

    /// mesh-robot.toml on `robot`'s host, as `omni launch mesh-robot.toml --robot R` runs it,
    /// its nodes connecting to the router on the host's address and the router to the lab's.
    fn start_robot(&mut self, robot: &str) {
        let mut file = shipped_launch("mesh-robot.toml");
        file.settings.robot = robot.to_owned();
        file.settings.endpoint = format!("tcp/{}:{PORT}", self.lab.ip(robot));
        file.set_arg("router", "--connect", &self.lab_endpoint()).expect("a router");
        for p in file.processes.clone() {
            let args = file.command_line(&p);
            self.spawn(robot, &format!("{robot}-{}", p.name), &args);
        }
    }

    /// mesh-lab.toml's processes on the lab host, the router's (`router: true`) or the robots'
    /// nodes (with the test course); the index of each robot's planner.
    fn start_lab(&mut self, router: bool) -> BTreeMap<String, usize> {
        let mut file = shipped_launch("mesh-lab.toml");
        let mut planners = BTreeMap::new();
        for p in file.processes.clone() {
            if p.args[0] == "planner" {
                file.set_arg(&p.name, "--course", &self.course.display().to_string()).unwrap();
            }
        }
        for p in file.processes.clone() {
            if (p.args[0] == "router") != router {
                continue;
            }
            let args = file.command_line(&p);
            let i = self.spawn(LAB, &format!("lab-{}", p.name), &args);
            if p.args[0] == "planner" {
                planners.insert(arg(&args, "--robot").expect("--robot").to_owned(), i);
            }
        }
        planners
    }
}

/// Three robots drive the course at once, every twist from the lab across each robot's own
/// link; the laptop, a client of the lab router only, sees every robot's poses. Robot 2's link
/// is cut mid-course: its simulator's deadman stops it (measured in its own namespace), its
/// estimator keeps integrating, the laptop stops hearing it and nothing else; robots 1 and 3
/// finish their courses. Once the link is back (after the links' 4 s lease: robot 2's router
/// has been dropped and reconnects), robot 2 finishes too.
#[test]
fn a_fleet_meshed_through_the_lab_carries_on_when_one_robot_is_cut_off() {
    let test = "a_fleet_meshed_through_the_lab_carries_on_when_one_robot_is_cut_off";
    let Some(lab) = lab(test) else { return };
    let dir = omni_tests::workspace().join("target").join("omni-tests");
    std::fs::create_dir_all(&dir).expect("target/omni-tests");
    let course = dir.join(format!("{}-mesh-course.toml", std::process::id()));
    std::fs::write(&course, COURSE).expect("write the course");
    let mut f = Fleet { procs: Vec::new(), lab, course };
    let timeout_s = command_timeout_s();

    f.start_lab(true);
    let laptop_cfg = omni_tests::workspace().join("configs/zenoh/laptop.json5");
    let job = serde_json::json!({
        "job": "watch_fleet", "zenoh": laptop_cfg, "connect": f.lab_endpoint(),
    });
    let laptop = f.probe(LAPTOP, "laptop-watch", job);
    wait_for("the laptop's session to the lab router", Duration::from_secs(30), || {
        f.procs[laptop].probe_lines().iter().any(|l| l == "watching").then_some(())
    });

    let started = mono_ns();
    for robot in ROBOTS {
        f.start_robot(robot);
    }
    // Robot 2 watched on robot 2, through its own router: what the cut cannot hide.
    let job = serde_json::json!({
        "job": "watch_robot", "robot": CUT, "connect": format!("tcp/{}:{PORT}", f.lab.ip(CUT)),
    });
    let watch = f.probe(CUT, "robot2-watch", job);
    let planners = f.start_lab(false);
    assert_eq!(planners.len(), ROBOTS.len(), "mesh-lab.toml has a planner per robot");

    // Every robot's poses reach the laptop through the mesh.
    let first: BTreeMap<String, i128> =
        wait_for("the laptop to see every robot's poses", Duration::from_secs(60), || {
            let mut first = BTreeMap::new();
            for (robot, at) in laptop_poses(&f.procs[laptop]) {
                first.entry(robot).or_insert(at);
            }
            ROBOTS.iter().all(|r| first.contains_key(*r)).then_some(first)
        });
    let others: Vec<&String> = first.keys().filter(|r| !ROBOTS.contains(&r.as_str())).collect();
    assert!(others.is_empty(), "the laptop saw robots nobody started: {others:?}");
    let all_seen = first.values().max().copied().expect("three robots");
    eprintln!(
        "MESH the laptop saw all 3 robots' poses {:.0} ms after the robots' processes started \
         ({})",
        ms(all_seen - started),
        first
            .iter()
            .map(|(r, at)| format!("{r} {:.0} ms", ms(at - started)))
            .collect::<Vec<_>>()
            .join(", ")
    );

    // Mid-course: robot 2 well into its first leg, moving.
    let moving = wait_for("robot 2 to move", Duration::from_secs(60), || {
        seen(&f.procs[watch], "truth").last().copied().filter(|s| s.x > 0.1 && s.speed > 0.05)
    });
    f.lab.cut_link(CUT);
    // The link is down by now (the `ip` command has returned).
    let cut = mono_ns();
    eprintln!(
        "MESH robot2's link cut at x = {:.3} m, {:.2} m/s ({:.0} ms before the cut)",
        moving.x,
        moving.speed,
        ms(cut - moving.at)
    );
    for robot in ["robot1", "robot3"] {
        let p = &mut f.procs[planners[robot]];
        assert!(p.is_running(), "{robot}'s course was over before the cut: {}", p.log());
    }

    // Robot 2 stops by itself: the first truth at rest after the cut, at rest from then on
    // (watched for a second).
    let stopped = wait_for(
        "robot 2 to stop after its link was cut",
        Duration::from_secs_f64(timeout_s + 5.0),
        || {
            let truth = seen(&f.procs[watch], "truth");
            let after: Vec<&Seen> = truth.iter().filter(|s| s.at > cut).collect();
            let i = after.iter().rposition(|s| !at_rest(s)).map_or(0, |i| i + 1);
            let stop = **after.get(i)?;
            after.last().filter(|l| l.at - stop.at > 1_000_000_000).map(|_| stop)
        },
    );
    let stop_ms = ms(stopped.at - cut);
    let bound_ms = (timeout_s + 0.3) * 1e3;
    eprintln!(
        "MESH robot2 stopped {stop_ms:.0} ms after its link was cut (deadman {:.0} ms), at \
         ({:.3}, {:.3})",
        timeout_s * 1e3,
        stopped.x,
        stopped.y
    );
    assert!(
        stop_ms <= bound_ms,
        "robot 2 at rest {stop_ms:.0} ms after the cut (> {bound_ms:.0} ms): its deadman did not \
         fire at its deadline:\n{}",
        f.procs.iter().find(|p| p.name == "robot2-simulator").map(|p| p.log()).unwrap_or_default()
    );

    // Its estimator keeps integrating beside it: poses still come, and the one at rest is where
    // the robot is.
    let pose = wait_for("robot 2's estimator to publish at rest", Duration::from_secs(10), || {
        seen(&f.procs[watch], "pose").into_iter().find(|p| p.at > stopped.at + 500_000_000)
    });
    let truth = seen(&f.procs[watch], "truth").into_iter().rfind(|t| t.at <= pose.at).unwrap();
    let cm = (pose.x - truth.x).hypot(pose.y - truth.y) * 100.0;
    let deg = (pose.theta - truth.theta).abs().to_degrees();
    eprintln!(
        "MESH robot2's estimate during the cut: ({:.3}, {:.3}) vs truth ({:.3}, {:.3}): {cm:.2} \
         cm {deg:.2} deg",
        pose.x, pose.y, truth.x, truth.y
    );
    assert!(cm <= 1.0 && deg <= 0.5, "robot 2's estimate {pose:?} vs truth {truth:?}");

    // Robots 1 and 3 carry on to the end of their courses.
    for robot in ["robot1", "robot3"] {
        let p = &mut f.procs[planners[robot]];
        let status = p.wait_exit(Duration::from_secs(60));
        assert!(
            status.is_some_and(|s| s.success()),
            "{robot}'s course did not complete ({status:?}):\n{}",
            p.log()
        );
    }
    // The laptop kept hearing them, and not robot 2.
    let cut_poses = laptop_poses(&f.procs[laptop]);
    let heard = |robot: &str, from: i128| {
        cut_poses.iter().filter(|(r, at)| r == robot && *at > from).count()
    };
    for robot in ["robot1", "robot3"] {
        assert!(heard(robot, cut + 500_000_000) > 0, "the laptop stopped hearing {robot}");
    }
    assert_eq!(heard(CUT, cut + 500_000_000), 0, "robot 2's poses crossed a cut link");

    // The link stays down until the lab router has given robot 2's router up (the links' 4 s
    // lease): robot 2's nodes are gone for the laptop, nobody else's.
    let sim_token = format!("omni/{CUT}/alive/simulator");
    let gone = wait_for("the lab router to drop robot 2's router", Duration::from_secs(20), || {
        token_times(&f.procs[laptop], "gone", &sim_token).into_iter().find(|at| *at > cut)
    });
    eprintln!("MESH the lab router dropped robot2's router {:.0} ms after the cut", ms(gone - cut));
    for robot in ["robot1", "robot3"] {
        for node in ["simulator", "estimator", "controller"] {
            let key = format!("omni/{robot}/alive/{node}");
            let gone = token_times(&f.procs[laptop], "gone", &key);
            assert!(gone.is_empty(), "the laptop lost {key} while robot 2 was cut off");
        }
    }
    // The link back: robot 2's router reconnects by itself, and robot 2 finishes its course.
    f.lab.restore_link(CUT);
    let restored = mono_ns();
    let again = wait_for("robot 2's nodes alive again", Duration::from_secs(30), || {
        token_times(&f.procs[laptop], "alive", &sim_token).into_iter().find(|at| *at > restored)
    });
    let back = wait_for("the laptop to hear robot 2 again", Duration::from_secs(30), || {
        laptop_poses(&f.procs[laptop]).into_iter().find(|(r, at)| r == CUT && *at > restored)
    });
    eprintln!(
        "MESH robot2 back on the laptop after its link returned (down {:.1} s): its nodes alive \
         {:.0} ms, its poses {:.0} ms later",
        ms(restored - cut) / 1e3,
        ms(again - restored),
        ms(back.1 - restored)
    );
    let p = &mut f.procs[planners[CUT]];
    let status = p.wait_exit(Duration::from_secs(60));
    assert!(
        status.is_some_and(|s| s.success()),
        "robot 2's course did not complete after its link returned ({status:?}):\n{}",
        p.log()
    );
    let course_s: Vec<String> = ROBOTS
        .iter()
        .map(|r| {
            let s = course_time(&f.procs[planners[*r]]).expect("a planner's log with its course");
            format!("{r} {s:.1} s")
        })
        .collect();
    eprintln!(
        "MESH courses (each planner's first goal to its course done; robot2's with its outage): \
         {}",
        course_s.join(", ")
    );
    for p in &mut f.procs {
        assert!(p.name.contains("planner") || p.is_running(), "{} died:\n{}", p.name, p.log());
    }
    let _ = std::fs::remove_file(&f.course);
}

/// The shipped fleet launch files: valid, every node of robot k under `--robot robotK` (the
/// robot's from its settings, the lab's each naming its own), one controller and one planner
/// per robot on the lab, the Zenoh configs they name present.
#[test]
fn the_fleet_launch_files_name_each_robot() {
    let root = omni_tests::workspace();
    let robot = shipped_launch("mesh-robot.toml");
    let subs: Vec<&str> = robot.processes.iter().map(|p| p.args[0].as_str()).collect();
    assert_eq!(subs, ["router", "simulator", "estimator"]);
    let mut robot2 = robot.clone();
    robot2.settings.robot = "robot2".into();
    for p in robot2.processes.iter().filter(|p| p.args[0] != "router") {
        assert_eq!(arg(&robot2.command_line(p), "--robot"), Some("robot2"), "{}", p.name);
    }
    let lab = shipped_launch("mesh-lab.toml");
    for robot in ROBOTS {
        for sub in ["controller", "planner"] {
            let n = lab
                .processes
                .iter()
                .filter(|p| p.args[0] == sub && arg(&p.args, "--robot") == Some(robot))
                .count();
            assert_eq!(n, 1, "mesh-lab.toml: {n} {sub}s for {robot}");
        }
    }
    for p in lab.processes.iter().filter(|p| p.args[0] != "router") {
        assert!(arg(&p.args, "--robot").is_some(), "mesh-lab.toml: {} names no robot", p.name);
    }
    for file in [&robot, &lab] {
        for p in &file.processes {
            if let Some(zenoh) = arg(&p.args, "--zenoh") {
                assert!(root.join(zenoh).exists(), "{zenoh} does not exist");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------

/// Not a test: the fleet test runs this test executable inside a namespace with `OMNI_PROBE` set
/// to a JSON job, to watch with a Zenoh session of its own there. It prints its findings as
/// `PROBE ...` lines. Without `OMNI_PROBE` it does nothing.
#[test]
#[ignore = "a helper the fleet test runs inside a network namespace"]
fn probe() {
    let Ok(text) = std::env::var("OMNI_PROBE") else { return };
    let job: serde_json::Value = serde_json::from_str(&text).expect("OMNI_PROBE is JSON");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime");
    match job["job"].as_str() {
        Some("watch_fleet") => rt.block_on(probe_watch_fleet(&job)),
        Some("watch_robot") => rt.block_on(probe_watch_robot(&job)),
        other => panic!("unknown probe job {other:?}"),
    }
}

async fn probe_session(job: &serde_json::Value) -> zenoh::Session {
    let s = |k: &str| job[k].as_str().map(str::to_owned);
    let args = omni_runtime::ZenohArgs {
        zenoh: s("zenoh").map(PathBuf::from),
        connect: s("connect").into_iter().collect(),
        ..Default::default()
    };
    let config = omni_runtime::session::config(&args).expect("probe config");
    zenoh::open(config).await.expect("the probe opens a session")
}

fn decode_pose(s: &zenoh::sample::Sample) -> Option<omni_protocol::PoseEstimate> {
    omni_protocol::decode::<omni_protocol::PoseEstimate>(&s.payload().to_bytes()).ok()
}

/// `watch_fleet`: every robot's `state/pose` (`omni/*/state/pose`): `pose ROBOT MONO_NS` for the
/// first of each robot, then at most one every 200 ms per robot; every node's liveliness token
/// (`omni/*/alive/*`): `alive KEY MONO_NS`, `gone KEY MONO_NS`; until killed.
async fn probe_watch_fleet(job: &serde_json::Value) {
    let session = probe_session(job).await;
    let last: Mutex<BTreeMap<String, i128>> = Mutex::new(BTreeMap::new());
    let _subscriber = session
        .declare_subscriber("omni/*/state/pose")
        .callback(move |s| {
            let now = mono_ns();
            let Some(robot) = s.key_expr().as_str().split('/').nth(1) else { return };
            if decode_pose(&s).is_none() {
                return;
            }
            let mut last = last.lock().unwrap();
            if last.get(robot).is_none_or(|t| now - t >= 200_000_000) {
                last.insert(robot.to_owned(), now);
                println!("PROBE pose {robot} {now}");
            }
        })
        .await
        .expect("pose subscriber");
    let _tokens = session
        .liveliness()
        .declare_subscriber("omni/*/alive/*")
        .history(true)
        .callback(|s| {
            let what = match s.kind() {
                zenoh::sample::SampleKind::Put => "alive",
                zenoh::sample::SampleKind::Delete => "gone",
            };
            println!("PROBE {what} {} {}", s.key_expr(), mono_ns());
        })
        .await
        .expect("liveliness subscriber");
    println!("PROBE watching");
    std::future::pending::<()>().await;
}

/// `watch_robot`: one robot's `sim/truth` and `state/pose`, every sample:
/// `truth|pose MONO_NS X Y THETA VX VY WZ`, until killed.
async fn probe_watch_robot(job: &serde_json::Value) {
    let session = probe_session(job).await;
    let robot = job["robot"].as_str().expect("robot");
    let mut subscribers = Vec::new();
    for (what, key) in [("truth", "sim/truth"), ("pose", "state/pose")] {
        let s = session
            .declare_subscriber(format!("omni/{robot}/{key}"))
            .callback(move |s| {
                let now = mono_ns();
                if let Some(p) = decode_pose(&s) {
                    let (q, v) = (p.pose, p.twist);
                    println!(
                        "PROBE {what} {now} {} {} {} {} {} {}",
                        q.x, q.y, q.theta, v.vx, v.vy, v.wz
                    );
                }
            })
            .await
            .expect("subscriber");
        subscribers.push(s);
    }
    println!("PROBE watching");
    std::future::pending::<()>().await;
}
