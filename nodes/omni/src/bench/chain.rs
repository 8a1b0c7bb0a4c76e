//! `omni bench loop` and `omni bench fleet`: the control loop across processes, measured on
//! one clock, this process's, subscribed to the loop's keys through the same router as the
//! nodes.
//!
//! The loop: a wheel state leaves the motor bridge (`loop`; the simulator in its place for
//! `fleet`), the estimator integrates it into a pose (its `through.seq` names the wheel state),
//! the controller steps on that pose and puts a twist. Its latency is from the wheel state's
//! arrival here to the arrival here of the first twist the controller stamped after the pose
//! ([`LoopMatcher`]): two router hops and two nodes' work, like the loop on the robot, plus the
//! hop to this process at both ends, which cancel. The twist's last leg, to the bridge and its
//! frames on the pty, is `cargo bench -p omni-motor-bridge --bench link`'s hop.
//!
//! Beside it in the same run, through the same router, a raw Zenoh chain of the same shape and
//! sizes: a source puts a wheel state's worth of bytes at 50 Hz, one relay process re-puts
//! each as a pose's worth, another as a twist's worth ([`run_relay`]). The ratio of the two
//! p50s is Omni's own cost (codec, QoS, the estimator's and the controller's work) over
//! Zenoh's, on a machine whose absolute times are not stable.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result, anyhow};
use omni_protocol::codec::{Message as _, decode, encode};
use omni_protocol::{
    Goal, Header, PoseEstimate, RobotName, Tolerance, TwistCmd, WheelState, keys::PREFIX,
};
use serde_json::json;
use zenoh::Wait as _;

use super::stats::Percentiles;
use crate::run::demo::fleet;
use crate::run::launch::{self, LaunchFile, ProcessSpec};
use crate::run::proc_stats;

/// Wheel states per second while driving (the bridge's and the simulator's default).
const RATE_HZ: f64 = 50.0;
/// Not measured: processes starting, routes forming, the robots accelerating.
const WARMUP: Duration = Duration::from_secs(3);

// ---------------------------------------------------------------------------------------------
// The pure part: matching the loop's samples.

/// One robot's loop, from the samples as they arrive here (seconds on this process's clock).
#[derive(Debug, Default)]
pub struct LoopMatcher {
    /// Arrival of each recent wheel state, by its sequence number.
    wheels: BTreeMap<u64, f64>,
    last_wheel_seq: Option<u64>,
    /// The newest pose not yet answered by a twist: its stamp and its wheel state's arrival.
    pending: Option<(u64, f64)>,
    pub latencies_s: Vec<f64>,
    /// Wheel states missed here (sequence gaps).
    pub lost: u64,
    pub wheel_states: u64,
}

impl LoopMatcher {
    /// Wheel states kept for matching: 2 s at 50 Hz.
    const KEEP: usize = 100;

    pub fn on_wheels(&mut self, seq: u64, at_s: f64) {
        self.wheel_states += 1;
        if let Some(last) = self.last_wheel_seq
            && seq > last + 1
        {
            self.lost += seq - last - 1;
        }
        self.last_wheel_seq = Some(self.last_wheel_seq.map_or(seq, |l| l.max(seq)));
        self.wheels.insert(seq, at_s);
        while self.wheels.len() > Self::KEEP {
            self.wheels.pop_first();
        }
    }

    /// A pose integrated through wheel state `through_seq`, stamped `stamp_ns` by the estimator.
    pub fn on_pose(&mut self, through_seq: Option<u64>, stamp_ns: u64) {
        if let Some(&wheel_s) = through_seq.and_then(|s| self.wheels.get(&s)) {
            self.pending = Some((stamp_ns, wheel_s));
        }
    }

    /// A twist the controller stamped `stamp_ns`, arrived at `at_s`: the loop's latency when it
    /// is the first one after the pending pose.
    pub fn on_twist(&mut self, stamp_ns: u64, at_s: f64) -> Option<f64> {
        let (pose_ns, wheel_s) = self.pending?;
        if stamp_ns < pose_ns {
            return None;
        }
        self.pending = None;
        let latency = at_s - wheel_s;
        self.latencies_s.push(latency);
        Some(latency)
    }

    /// Forgets what was measured (after the warm-up), keeping the matching state.
    pub fn reset(&mut self) {
        self.latencies_s.clear();
        self.lost = 0;
        self.wheel_states = 0;
    }
}

/// The raw chain: the source's sequence number in the first 8 bytes of every payload.
#[derive(Debug, Default)]
pub struct RawMatcher {
    sent: BTreeMap<u64, f64>,
    pub latencies_s: Vec<f64>,
}

impl RawMatcher {
    pub fn on_source(&mut self, seq: u64, at_s: f64) {
        self.sent.insert(seq, at_s);
        while self.sent.len() > LoopMatcher::KEEP {
            self.sent.pop_first();
        }
    }

    pub fn on_end(&mut self, seq: u64, at_s: f64) {
        if let Some(t) = self.sent.remove(&seq) {
            self.latencies_s.push(at_s - t);
        }
    }
}

/// The sequence number a raw payload carries.
pub fn raw_seq(payload: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(payload.get(..8)?.try_into().ok()?))
}

/// A raw payload of `size` bytes (at least 8) carrying `seq`.
pub fn raw_payload(seq: u64, size: usize) -> Vec<u8> {
    let mut p = seq.to_le_bytes().to_vec();
    p.resize(size.max(8), 0xa5);
    p
}

// ---------------------------------------------------------------------------------------------
// The shell.

#[derive(Debug, clap::Args)]
pub struct LoopArgs {
    /// Measure this long after the warm-up, seconds (50 loops a second).
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// One JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
pub struct FleetArgs {
    /// The fleet sizes to measure, one after the other.
    #[arg(long, value_delimiter = ',', default_value = "1,4,16,64")]
    pub robots: Vec<u16>,
    /// Measure each size this long after its warm-up, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// One JSON object per size instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
pub struct RelayArgs {
    /// The key to relay from; none: be the source, putting at --rate-hz.
    #[arg(long)]
    pub from: Option<String>,
    #[arg(long)]
    pub to: String,
    /// Bytes per payload.
    #[arg(long)]
    pub size: usize,
    #[arg(long, default_value_t = RATE_HZ)]
    pub rate_hz: f64,
    /// The router (`--connect`), as for every node; `--robot` is not used.
    #[command(flatten)]
    pub common: omni_runtime::CommonArgs,
}

/// The sizes of the loop's three messages on the wire, for the raw chain.
fn sizes() -> (usize, usize, usize) {
    let wheels = WheelState {
        header: Header::new(1 << 20, 1 << 60),
        omega: [1.0; 4],
        duty: [100; 4],
        angle_rad: [1.0; 4],
    };
    let mut pose = PoseEstimate::new(omni_protocol::Pose2::new(1.0, 1.0, 1.0), Default::default());
    pose.header = Header::new(1 << 20, 1 << 60);
    pose.through =
        Some(omni_protocol::WheelMark { seq: 1 << 20, omega: [1.0; 4], angle_rad: [1.0; 4] });
    let twist = TwistCmd { header: Header::new(1 << 20, 1 << 60), twist: Default::default() };
    (encode(&wheels).len(), encode(&pose).len(), encode(&twist).len())
}

pub(super) fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("no free port on loopback")?;
    Ok(l.local_addr()?.port())
}

fn process(name: &str, args: &[&str]) -> ProcessSpec {
    ProcessSpec {
        name: name.into(),
        args: args.iter().map(|a| (*a).to_owned()).collect(),
        delay_s: 0.0,
        required: true,
        until_exit: false,
    }
}

/// The raw chain's three processes for `robot`'s keys (outside `omni/**`); the launch adds
/// `--connect`.
fn raw_chain(robot: &str) -> Vec<ProcessSpec> {
    let (w, p, t) = sizes();
    let key = |k: &str| format!("omnibench/{robot}/{k}");
    let (a, b, c) = (key("a"), key("b"), key("c"));
    let (w, p, t) = (w.to_string(), p.to_string(), t.to_string());
    vec![
        process("raw-relay-2", &["bench", "relay", "--from", &b, "--to", &c, "--size", &t]),
        process("raw-relay-1", &["bench", "relay", "--from", &a, "--to", &b, "--size", &p]),
        process("raw-source", &["bench", "relay", "--to", &a, "--size", &w]),
    ]
}

/// What this process hears: every robot's loop, and the raw chains.
#[derive(Default)]
struct Probe {
    robots: BTreeMap<String, LoopMatcher>,
    raw: RawMatcher,
    /// Samples on `omni/**`, every key.
    samples: u64,
}

impl Probe {
    fn reset(&mut self) {
        self.robots.values_mut().for_each(LoopMatcher::reset);
        self.raw.latencies_s.clear();
        self.samples = 0;
    }
}

/// Subscribes the probe to `omni/**` and `omnibench/**`.
async fn listen(
    session: &zenoh::Session,
    probe: Arc<Mutex<Probe>>,
    started: Instant,
) -> Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let omni = probe.clone();
    let stack = session
        .declare_subscriber(format!("{PREFIX}/**"))
        .callback(move |s| {
            let at_s = started.elapsed().as_secs_f64();
            let key = s.key_expr().as_str();
            let mut p = omni.lock().unwrap_or_else(|e| e.into_inner());
            p.samples += 1;
            let Some((robot, topic)) = key.strip_prefix("omni/").and_then(|k| k.split_once('/'))
            else {
                return;
            };
            let bytes = s.payload().to_bytes();
            let m = p.robots.entry(robot.to_owned()).or_default();
            match topic {
                "state/wheels" => {
                    if let Ok(w) = decode::<WheelState>(&bytes) {
                        m.on_wheels(w.header.seq, at_s);
                    }
                }
                "state/pose" => {
                    if let Ok(pose) = decode::<PoseEstimate>(&bytes) {
                        m.on_pose(pose.through.map(|t| t.seq), pose.header.stamp_ns);
                    }
                }
                "cmd/twist/controller" => {
                    if let Ok(t) = decode::<TwistCmd>(&bytes) {
                        m.on_twist(t.header.stamp_ns, at_s);
                    }
                }
                _ => {}
            }
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to omni/**: {e}"))?;
    let raw = probe.clone();
    let chains = session
        .declare_subscriber("omnibench/**")
        .callback(move |s| {
            let at_s = started.elapsed().as_secs_f64();
            let key = s.key_expr().as_str();
            let Some(seq) = raw_seq(&s.payload().to_bytes()) else { return };
            let mut p = raw.lock().unwrap_or_else(|e| e.into_inner());
            if key.ends_with("/a") {
                p.raw.on_source(seq, at_s);
            } else if key.ends_with("/c") {
                p.raw.on_end(seq, at_s);
            }
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to omnibench/**: {e}"))?;
    Ok(vec![stack, chains])
}

/// A goal 1 km ahead for each robot, re-sent at 2 Hz (as the planner does), so every
/// controller drives all the time and the loop runs at the wheel-state rate.
pub(super) async fn drive_far(session: &zenoh::Session, robots: &[RobotName]) {
    for robot in robots {
        let goal = Goal {
            header: Header::default(),
            id: 1,
            pose: omni_protocol::Pose2::new(1000.0, 0.0, 0.0),
            tolerance: Tolerance { xy_m: 0.01, theta_rad: 0.01 },
            last: true,
        };
        let key = format!("{PREFIX}/{robot}/plan/goal");
        let _ = session.put(key, encode(&goal)).encoding(Goal::ENCODING).await;
    }
}

/// Starts `file`'s processes (their errors on stderr, nothing else of their logs) and opens a
/// session to its router.
pub(super) async fn start(file: LaunchFile) -> Result<(launch::Launched, zenoh::Session)> {
    let endpoint = file.settings.endpoint.clone();
    let (logs, mut log_rx) = tokio::sync::mpsc::unbounded_channel::<String>();
    tokio::spawn(async move {
        while let Some(line) = log_rx.recv().await {
            if line.contains("ERROR") || line.contains("] error:") {
                eprintln!("{line}");
            }
        }
    });
    let launched = launch::start(file, logs).await.context("starting the processes")?;
    let args = omni_runtime::ZenohArgs { connect: vec![endpoint], ..Default::default() };
    let session = omni_runtime::session::open(&args).await?;
    Ok((launched, session))
}

/// What the processes used over the window: the router's CPU and memory, and every other
/// process's CPU summed (percent of one core; the machine has [`cores`] of them).
#[derive(Debug, Clone)]
struct Usage {
    router: Option<proc_stats::ProcessStats>,
    nodes_cpu_percent: f64,
    /// This process: the probe hears every sample of every robot.
    probe_cpu_percent: f64,
}

/// This process, among the measured ones.
const PROBE: &str = "probe";

/// The machine's cores, for saying when the nodes use them all.
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

/// Runs `file`, waits out the warm-up while driving, measures for `seconds` (with the
/// processes' CPU and memory over the same window), stops everything.
async fn measure(file: LaunchFile, robots: Vec<RobotName>, seconds: f64) -> Result<(Probe, Usage)> {
    let (launched, session) = start(file).await?;
    let mut pids = launched.pids();
    pids.push((PROBE.into(), std::process::id()));
    let probe = Arc::new(Mutex::new(Probe::default()));
    let started = Instant::now();
    let _subs = listen(&session, probe.clone(), started).await?;
    let result: Arc<Mutex<Option<Usage>>> = Arc::default();
    let done = result.clone();
    let measuring = {
        let (session, probe) = (session.clone(), probe.clone());
        async move {
            let mut resend = tokio::time::interval(Duration::from_millis(500));
            let warm_until = tokio::time::Instant::now() + WARMUP;
            while tokio::time::Instant::now() < warm_until {
                resend.tick().await;
                drive_far(&session, &robots).await;
            }
            probe.lock().unwrap_or_else(|e| e.into_inner()).reset();
            let window = async {
                let end = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
                while tokio::time::Instant::now() < end {
                    resend.tick().await;
                    drive_far(&session, &robots).await;
                }
            };
            let ((), stats) = tokio::join!(window, proc_stats::measure(&pids, seconds));
            let cpu =
                |name: &str| stats.iter().filter(|s| s.name == name).find_map(|s| s.cpu_percent);
            let usage = Usage {
                router: stats.iter().find(|s| s.name == "router").cloned(),
                nodes_cpu_percent: stats
                    .iter()
                    .filter(|s| s.name != "router" && s.name != PROBE)
                    .filter_map(|s| s.cpu_percent)
                    .sum(),
                probe_cpu_percent: cpu(PROBE).unwrap_or(f64::NAN),
            };
            *done.lock().unwrap_or_else(|e| e.into_inner()) = Some(usage);
        }
    };
    launched.supervise(measuring).await?;
    let _ = session.close().await;
    let stats = result.lock().unwrap_or_else(|e| e.into_inner()).take();
    let stats =
        stats.ok_or_else(|| anyhow!("the processes stopped before the measurement ended"))?;
    let probe = std::mem::take(&mut *probe.lock().unwrap_or_else(|e| e.into_inner()));
    Ok((probe, stats))
}

/// The demo's launch (`configs/launch/sim.toml`): its settings, and its nodes for `fleet`.
pub(super) fn sim_launch() -> Result<LaunchFile> {
    let origin = "<built-in configs/launch/sim.toml>";
    Ok(omni_mecanum::config::parse(origin, crate::run::demo::SIM_LAUNCH)?)
}

fn state_dir() -> PathBuf {
    std::env::temp_dir().join(format!("omni-bench-{}", std::process::id()))
}

/// `omni bench loop`.
pub fn run_loop(args: LoopArgs) -> Result<()> {
    omni_runtime::logging::init();
    check_seconds(args.seconds)?;
    let emulator = omni_megapi::emulator::Emulator::start(Default::default())
        .map_err(|e| anyhow!("the MegaPi emulator: {e}"))?;
    let port = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let robot = RobotName::new("bench")?;
    let pty = emulator.path().display().to_string();
    let dir = state_dir();
    let dir_s = dir.display().to_string();
    let mut file = sim_launch()?;
    file.settings.robot = robot.to_string();
    file.settings.endpoint = endpoint.clone();
    file.processes = vec![
        process("router", &["router"]),
        process(
            "motor-bridge",
            &["motor-bridge", "--port", &pty, "--settle-s", "0", "--state-dir", &dir_s],
        ),
        process("estimator", &["estimator"]),
        process("controller", &["controller"]),
    ];
    file.processes.extend(raw_chain(robot.as_str()));
    let (probe, usage) = omni_runtime::block_on(measure(file, vec![robot.clone()], args.seconds))??;
    let _ = std::fs::remove_dir_all(&dir);
    let omni = probe.robots.get(robot.as_str()).and_then(|m| Percentiles::of_s(&m.latencies_s));
    let raw = Percentiles::of_s(&probe.raw.latencies_s);
    let (Some(omni), Some(raw)) = (omni, raw) else {
        anyhow::bail!("no loop measured: did the stack drive? ({} samples heard)", probe.samples);
    };
    let lost = probe.robots.get(robot.as_str()).map_or(0, |m| m.lost);
    let ratio = omni.p50_ms / raw.p50_ms;
    if args.json {
        let v = json!({"omni": omni, "raw": raw, "ratio_p50": ratio, "lost_wheel_states": lost,
            "router": usage.router.as_ref().map(stats_json), "others_cpu_percent": usage.nodes_cpu_percent});
        println!("{v}");
    } else {
        println!(
            "the loop: wheel state (motor bridge on the emulator's pty) -> pose (estimator) -> twist (controller), {} s at 50 Hz",
            args.seconds
        );
        println!("{:<34} {:>7}  p50 / p90 / p99 / max ms", "", "loops");
        println!("{:<34} {:>7}  {}", "omni (bridge, estimator, controller)", omni.n, omni.row());
        println!("{:<34} {:>7}  {}", "raw Zenoh (source, relay, relay)", raw.n, raw.row());
        println!("ratio at p50: {ratio:.2}x; wheel states lost: {lost}");
    }
    Ok(())
}

/// `omni bench fleet`.
pub fn run_fleet(args: FleetArgs) -> Result<()> {
    omni_runtime::logging::init();
    check_seconds(args.seconds)?;
    if args.robots.iter().any(|&n| n == 0 || n > 256) {
        return Err(crate::BadInput(format!("--robots {:?}: each 1..=256", args.robots)).into());
    }
    let template = sim_launch()?;
    let mut rows = Vec::new();
    let mut single_p99 = None;
    if !args.json {
        println!(
            "{:>6} {:>9} {:>28} {:>12} {:>10} {:>11} {:>9} {:>10} {:>10} {:>8}",
            "robots",
            "loops",
            "loop p50/p90/p99/max ms",
            "p99 vs 1",
            "msgs/s",
            "router CPU",
            "router MB",
            "nodes CPU",
            "probe CPU",
            "lost"
        );
        println!("(CPU: percent of one core; this machine has {} cores)", cores());
    }
    for &n in &args.robots {
        let prefix = RobotName::new("fleet")?;
        let robots = fleet::names(&prefix, usize::from(n))?;
        let mut one = template.clone();
        one.processes.retain(|p| p.name != "planner");
        let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
        let mut file = fleet::expand(&one, &robots, |_, _| Vec::new());
        file.settings.robot = robots[0].to_string();
        file.settings.endpoint = endpoint;
        // Many processes start at once on a small machine.
        file.settings.alive_timeout_s = 30.0 + f64::from(n);
        let (probe, usage) = omni_runtime::block_on(measure(file, robots.clone(), args.seconds))??;
        let router = usage.router.clone();
        let all: Vec<f64> =
            probe.robots.values().flat_map(|m| m.latencies_s.iter().copied()).collect();
        let lost: u64 = probe.robots.values().map(|m| m.lost).sum();
        let p = Percentiles::of_s(&all).ok_or_else(|| {
            anyhow!("{n} robots: no loop measured ({} samples heard)", probe.samples)
        })?;
        let worst_robot_p99 = probe
            .robots
            .values()
            .filter_map(|m| Percentiles::of_s(&m.latencies_s))
            .map(|p| p.p99_ms)
            .fold(0.0, f64::max);
        let single = *single_p99.get_or_insert(p.p99_ms);
        let msgs_s = probe.samples as f64 / args.seconds;
        let (cpu, mb) = router
            .as_ref()
            .map(|s| {
                (
                    s.cpu_percent.unwrap_or(f64::NAN),
                    s.memory.map_or(f64::NAN, |m| m.rss_kb as f64 / 1024.0),
                )
            })
            .unwrap_or((f64::NAN, f64::NAN));
        let row = json!({"robots": n, "loop": p, "worst_robot_p99_ms": worst_robot_p99,
            "p99_vs_one": p.p99_ms / single, "msgs_per_s": msgs_s, "router_cpu_percent": cpu,
            "router_rss_mb": mb, "nodes_cpu_percent": usage.nodes_cpu_percent, "cores": cores(),
            "lost_wheel_states": lost});
        if args.json {
            println!("{row}");
        } else {
            println!(
                "{n:>6} {:>9} {:>28} {:>11.2}x {msgs_s:>10.0} {cpu:>10.1}% {mb:>9.1} {:>9.0}% {:>9.0}% {lost:>8}",
                p.n,
                p.row(),
                p.p99_ms / single,
                usage.nodes_cpu_percent,
                usage.probe_cpu_percent
            );
        }
        rows.push(row);
    }
    Ok(())
}

fn check_seconds(s: f64) -> Result<(), crate::BadInput> {
    if s.is_finite() && (1.0..=600.0).contains(&s) {
        Ok(())
    } else {
        Err(crate::BadInput(format!("--seconds {s}: must be 1..=600")))
    }
}

fn stats_json(s: &proc_stats::ProcessStats) -> serde_json::Value {
    json!({"cpu_percent": s.cpu_percent, "rss_mb": s.memory.map(|m| m.rss_kb as f64 / 1024.0)})
}

/// `omni bench relay`: the raw chain's processes.
pub fn run_relay(args: RelayArgs) -> Result<()> {
    omni_runtime::block_on(async move {
        let session = omni_runtime::session::open(&args.common.zenoh).await?;
        let publisher = session
            .declare_publisher(args.to.clone())
            .await
            .map_err(|e| anyhow!("cannot publish on {}: {e}", args.to))?;
        let shutdown = omni_runtime::shutdown_signal();
        tokio::pin!(shutdown);
        match &args.from {
            None => {
                let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / args.rate_hz));
                for seq in 0u64.. {
                    tokio::select! {
                        _ = &mut shutdown => break,
                        _ = tick.tick() => publisher.put(raw_payload(seq, args.size)).await
                            .map_err(|e| anyhow!("put: {e}"))?,
                    }
                }
            }
            Some(from) => {
                let subscriber = session
                    .declare_subscriber(from.clone())
                    .await
                    .map_err(|e| anyhow!("cannot subscribe to {from}: {e}"))?;
                loop {
                    tokio::select! {
                        _ = &mut shutdown => break,
                        Ok(s) = subscriber.recv_async() => {
                            if let Some(seq) = raw_seq(&s.payload().to_bytes()) {
                                publisher.put(raw_payload(seq, args.size)).await
                                    .map_err(|e| anyhow!("put: {e}"))?;
                            }
                        }
                    }
                }
            }
        }
        let _ = session.close().wait();
        anyhow::Ok(())
    })?
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loop_is_from_its_wheel_state_to_the_first_twist_after_its_pose() {
        let mut m = LoopMatcher::default();
        m.on_wheels(10, 1.000);
        m.on_pose(Some(10), 5_000);
        // A twist stamped before the pose was computed from an older one.
        assert_eq!(m.on_twist(4_999, 1.0005), None);
        let l = m.on_twist(5_100, 1.0012).unwrap();
        assert!((l - 0.0012).abs() < 1e-12);
        // Answered: a second twist on the same pose is not a second loop.
        assert_eq!(m.on_twist(5_200, 1.003), None);
        // A pose through a wheel state never heard, and a gap in the wheel states.
        m.on_pose(Some(3), 6_000);
        assert_eq!(m.on_twist(6_100, 1.004), None);
        m.on_wheels(13, 1.06);
        assert_eq!((m.lost, m.wheel_states, m.latencies_s.len()), (2, 2, 1));
    }

    #[test]
    fn raw_payloads_carry_their_sequence_number_at_any_size() {
        let p = raw_payload(77, 100);
        assert_eq!((p.len(), raw_seq(&p)), (100, Some(77)));
        assert_eq!(raw_seq(&raw_payload(5, 3)), Some(5));
        assert_eq!(raw_seq(&[1, 2]), None);
        let mut r = RawMatcher::default();
        r.on_source(5, 2.0);
        r.on_end(5, 2.001);
        r.on_end(6, 2.002);
        assert_eq!(r.latencies_s.len(), 1);
        let (w, p, t) = sizes();
        assert!(w > 8 && p > w && t > 8, "{w} {p} {t}");
    }
}
