//! The motor bridge against the MegaPi emulator: link pacing under a flood, and latency from a
//! twist's put to its frames on the pty beside raw Zenoh between the same two processes. One
//! implementation for both ways of running it:
//!
//! ```sh
//! omni bench hop
//! cargo bench -p omni-motor-bridge --bench link
//! ```
//!
//! Two processes, Zenoh peers on loopback: this one (publisher, both emulated boards) and a
//! child (this same binary re-run) holding the real bridge shell on pty A plus a raw Zenoh
//! subscriber that writes a motor update to pty B for each ping it gets. Both paths end in a
//! 36-byte write to a pty read by an emulator in this process, so put and arrival are on one
//! clock, and the ratio of the two latencies is the Omni stack's own cost on that hop (codec,
//! safety gate, core, pacing) over raw Zenoh bytes of the same size.
//!
//! 1. Latency: a twist, 2.5 ms later a ping of the same size, every 5 ms (the link is idle at
//!    each put; the emulators do not emulate the baud rate here, so arrival = written).
//! 2. Flood: twists at 2 kHz for 5 s, emulator A reading at 115200 baud like the real link:
//!    link utilisation, whether each update carries the newest twist, and its age on the wire.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::{BridgeConfig, BridgeSetup};
use omni_mecanum::RobotConfig;
use omni_megapi::emulator::{Emulator, EmulatorConfig, MotorRecord};
use omni_megapi::wire;
use omni_protocol::codec::encode;
use omni_protocol::{Header, RobotName, Twist2, TwistCmd};
use omni_runtime::{CommonArgs, Mode, Node, Publisher, ZenohArgs};

const CHILD: &str = "OMNI_BRIDGE_BENCH_CHILD";
const LATENCY_SAMPLES: usize = 2000;
const FLOOD_HZ: f64 = 2000.0;
const FLOOD_S: f64 = 5.0;
/// The first part of the flood is not measured (queues filling, caches warming).
const FLOOD_WARMUP_S: f64 = 0.5;

/// With `json`, the report's lines go to stderr and stdout gets one JSON object.
static JSON: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// A line of the report: stdout, or stderr when stdout is for the JSON.
macro_rules! say {
    ($($t:tt)*) => {
        if JSON.load(std::sync::atomic::Ordering::Relaxed) {
            eprintln!($($t)*)
        } else {
            println!($($t)*)
        }
    };
}

/// Runs the benchmark, or (re-run by it with [`CHILD`] set) its child. `child_args`: what the
/// current executable needs to come back here (`["bench", "hop"]` for `omni`, none for the
/// cargo bench). `json`: one JSON object of the figures on stdout.
pub fn run(child_args: &[&str], json: bool) -> anyhow::Result<()> {
    if std::env::var_os(CHILD).is_some() {
        return child().map_err(|e| e.context("bench child"));
    }
    JSON.store(json, std::sync::atomic::Ordering::Relaxed);
    let report = parent(child_args)?;
    if json {
        println!("{report}");
    }
    Ok(())
}

fn env(name: &str) -> anyhow::Result<String> {
    std::env::var(name).map_err(|_| anyhow::anyhow!("{name} not set"))
}

fn ping_key(robot: &str) -> String {
    format!("omni/{robot}/bench/ping")
}

/// The seed robot's update for one duty on every wheel (left wheels reversed).
fn update(d: i16) -> [u8; wire::UPDATE_LEN] {
    wire::motor_update(&[(3, -d), (2, d), (11, -d), (10, d)])
}

/// The forward speed whose duty is exactly `d` on the seed robot.
fn twist_for(d: i16) -> Twist2 {
    Twist2::new(f64::from(d) * 0.0305 * 0.141124, 0.0, 0.0)
}

/// The child: the real bridge shell on pty A, a raw ping responder on pty B.
fn child() -> anyhow::Result<()> {
    omni_runtime::logging::init();
    let robot = env("BENCH_ROBOT")?;
    let endpoint = env("BENCH_ENDPOINT")?;
    let port_a = PathBuf::from(env("BENCH_PORT_A")?);
    let port_b = env("BENCH_PORT_B")?;
    let max_queued_s = wire::link_time_s(wire::UPDATE_LEN, wire::DEFAULT_BAUD)
        * env("BENCH_MAX_QUEUED_UPDATES")?.parse::<f64>()?;
    omni_runtime::block_on(async move {
        let common = CommonArgs {
            robot: RobotName::new(&robot)?,
            zenoh: ZenohArgs {
                mode: Some(Mode::Peer),
                connect: vec![endpoint],
                ..Default::default()
            },
        };
        let node = Node::start("motor-bridge", &common).await?;
        let port = Mutex::new(serialport::new(port_b, wire::DEFAULT_BAUD).open_native()?);
        let _pings = node
            .session()
            .declare_subscriber(ping_key(&robot))
            .callback(move |sample| {
                let d = sample.payload().to_bytes().first().copied().unwrap_or(0);
                if let Ok(mut p) = port.lock() {
                    let _ = p.write_all(&update(i16::from(d)));
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let setup = BridgeSetup {
            port: port_a,
            robot: RobotConfig::seed(),
            config: BridgeConfig { settle_s: 0.0, max_queued_s, ..BridgeConfig::default() },
            allow_calibration: false,
            state_dir: std::env::temp_dir()
                .join(format!("omni-bench-bridge-{}", std::process::id())),
        };
        crate::shell::run(&node, setup).await?;
        node.close("bench").await;
        anyhow::Ok(())
    })?
}

struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}

/// One four-motor update as the board received it.
#[derive(Debug, Clone, Copy)]
struct Received {
    /// Port 2's duty: which command it carries.
    duty: i16,
    /// When its first byte started and its last byte arrived.
    start: Instant,
    end: Instant,
}

fn updates(records: &[MotorRecord], byte_time: Duration) -> Vec<Received> {
    records
        .windows(4)
        .filter(|w| w.iter().map(|r| r.port).eq([3, 2, 11, 10]))
        .map(|w| Received {
            duty: w[1].duty,
            start: w[0].at - byte_time * wire::MOTOR_FRAME_LEN as u32,
            end: w[3].at,
        })
        .collect()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Prints a line for `v` (seconds) and returns p50 and p99 in seconds, and the figures in
/// microseconds as JSON.
fn summary(name: &str, mut v: Vec<f64>) -> (f64, f64, serde_json::Value) {
    v.sort_by(f64::total_cmp);
    let (p50, p99) = (percentile(&v, 0.5), percentile(&v, 0.99));
    let max = v.last().copied().unwrap_or(f64::NAN);
    let figures = serde_json::json!({"n": v.len(), "p50_us": p50 * 1e6, "p99_us": p99 * 1e6, "max_us": max * 1e6});
    say!(
        "{name:<44} n={:<5} p50={:>7.1} us  p99={:>7.1} us  max={:>7.1} us",
        v.len(),
        p50 * 1e6,
        p99 * 1e6,
        max * 1e6
    );
    (p50, p99, figures)
}

/// Longer than this from put to wire counts as lost (a newer command superseded it, or Zenoh
/// dropped it under load); well under the 1 s after which a duty repeats.
const LOST_AFTER: Duration = Duration::from_millis(250);

/// For each put (time, duty), the first update carrying its duty that ended after it, and how
/// many puts never arrived.
fn latencies(puts: &[(Instant, i16)], got: &[Received]) -> (Vec<f64>, usize) {
    let found: Vec<f64> = puts
        .iter()
        .filter_map(|&(t, d)| {
            got.iter()
                .find(|u| u.duty == d && u.end >= t && u.end - t < LOST_AFTER)
                .map(|u| (u.end - t).as_secs_f64())
        })
        .collect();
    let lost = puts.len() - found.len();
    (found, lost)
}

fn spin_until(t: Instant) {
    loop {
        let now = Instant::now();
        if now >= t {
            return;
        }
        if t - now > Duration::from_micros(200) {
            std::thread::sleep(t - now - Duration::from_micros(150));
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Puts at a fixed period; when this process was descheduled and is late by more than a
/// period, it starts again from now rather than catching up with a burst (a burst would
/// measure Zenoh's batching, and the bridge rightly writes only the newest of a burst).
struct Schedule {
    next: Instant,
    period: Duration,
    behind: u32,
}

impl Schedule {
    fn new(period: Duration) -> Self {
        Self { next: Instant::now() + Duration::from_millis(10), period, behind: 0 }
    }

    fn wait(&mut self) {
        spin_until(self.next);
        let now = Instant::now();
        if now > self.next + self.period {
            self.behind += 1;
            self.next = now;
        }
        self.next += self.period;
    }
}

fn parent(child_args: &[&str]) -> anyhow::Result<serde_json::Value> {
    // The bridge's pacing threshold, in updates (its default is 0.5); BENCH_MAX_QUEUED_UPDATES
    // tries another.
    let max_queued_updates: f64 = match std::env::var("BENCH_MAX_QUEUED_UPDATES") {
        Ok(v) => v.parse()?,
        Err(_) => {
            BridgeConfig::default().max_queued_s
                / wire::link_time_s(wire::UPDATE_LEN, wire::DEFAULT_BAUD)
        }
    };
    let robot = format!("bench-{}", std::process::id());
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let emu_a = Emulator::start(EmulatorConfig::default())?;
    let emu_b = Emulator::start(EmulatorConfig::default())?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let common = CommonArgs {
        robot: RobotName::new(&robot)?,
        zenoh: ZenohArgs {
            mode: Some(Mode::Peer),
            listen: vec![endpoint.clone()],
            ..Default::default()
        },
    };
    let node = rt.block_on(Node::start("bench", &common))?;
    let _child = Kill(
        Command::new(std::env::current_exe()?)
            .args(child_args)
            .env(CHILD, "1")
            .env("BENCH_ROBOT", &robot)
            .env("BENCH_ENDPOINT", &endpoint)
            .env("BENCH_PORT_A", emu_a.slave_path())
            .env("BENCH_PORT_B", emu_b.slave_path())
            .env("BENCH_MAX_QUEUED_UPDATES", max_queued_updates.to_string())
            .env("RUST_LOG", std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()))
            .stdin(Stdio::null())
            .spawn()?,
    );
    anyhow::ensure!(emu_a.wait_for(Duration::from_secs(30), |r| r.len() >= 4).0, "no bridge");
    rt.block_on(node.wait_for(&["motor-bridge"], Duration::from_secs(30)))?;
    let twists: Arc<Publisher<TwistCmd>> = Arc::new(rt.block_on(
        node.source_publisher::<TwistCmd>(&omni_protocol::SourceName::new("teleop").unwrap()),
    )?);
    let pings = rt
        .block_on(node.session().declare_publisher(ping_key(&robot)).express(true).into_future())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let size = encode(&TwistCmd {
        header: Header::new(1000, 1_700_000_000_000_000_000),
        twist: twist_for(100),
    })
    .len();
    let put_twist = |d: i16| {
        rt.block_on(twists.put(TwistCmd { header: Header::default(), twist: twist_for(d) }))
    };
    let put_ping = |d: i16| {
        let mut payload = vec![0u8; size];
        payload[0] = d as u8;
        rt.block_on(pings.put(payload).into_future()).map_err(|e| anyhow::anyhow!("{e}"))
    };
    // Both paths answer before measuring.
    let deadline = Instant::now() + Duration::from_secs(30);
    while !(emu_a.records().iter().any(|r| r.duty == 7)
        && emu_b.records().iter().any(|r| r.duty == 7))
    {
        anyhow::ensure!(Instant::now() < deadline, "the child never answered");
        put_twist(7)?;
        put_ping(7)?;
        std::thread::sleep(Duration::from_millis(20));
    }
    say!(
        "payload: {size} bytes (TwistCmd and raw ping); MegaPi update: {} bytes",
        wire::UPDATE_LEN
    );

    // 1. Latency.
    let (from_a, from_b) = (emu_a.records().len(), emu_b.records().len());
    let (mut twist_puts, mut ping_puts) = (Vec::new(), Vec::new());
    let mut clock = Schedule::new(Duration::from_micros(2500));
    for k in 0..LATENCY_SAMPLES {
        let d = 10 + (k % 200) as i16;
        clock.wait();
        twist_puts.push((Instant::now(), d));
        put_twist(d)?;
        clock.wait();
        ping_puts.push((Instant::now(), d));
        put_ping(d)?;
    }
    spin_until(Instant::now() + Duration::from_millis(200));
    say!("(publisher fell behind its schedule {} times on this machine)", clock.behind);
    let got_a = updates(&emu_a.records()[from_a..], Duration::ZERO);
    let got_b = updates(&emu_b.records()[from_b..], Duration::ZERO);
    say!("\nlatency, put -> all four frames on the pty (idle link, {LATENCY_SAMPLES} each):");
    let (lat_a, lost_a) = latencies(&twist_puts, &got_a);
    let (lat_b, lost_b) = latencies(&ping_puts, &got_b);
    let (a50, a99, omni_figures) = summary("omni: TwistCmd -> bridge -> pty", lat_a);
    let (b50, b99, raw_figures) = summary("raw zenoh: same size -> callback -> pty", lat_b);
    say!("not on the wire within {LOST_AFTER:?}: omni {lost_a}, raw {lost_b}");
    say!("ratio omni / raw zenoh: p50 {:.2}x, p99 {:.2}x", a50 / b50, a99 / b99);

    // 2. Flood at 2 kHz, the link emulated at 115200 baud.
    let baud = wire::DEFAULT_BAUD;
    let byte_time = Duration::from_secs_f64(wire::link_time_s(1, baud));
    let period = wire::link_time_s(wire::UPDATE_LEN, baud);
    emu_a.set_link_baud(Some(baud));
    let from = emu_a.records().len();
    let n = (FLOOD_HZ * FLOOD_S) as usize;
    let mut puts: Vec<(Instant, i16)> = Vec::with_capacity(n);
    let mut clock = Schedule::new(Duration::from_secs_f64(1.0 / FLOOD_HZ));
    let t0 = clock.next;
    for i in 0..n {
        let d = 10 + (i % 241) as i16;
        clock.wait();
        puts.push((Instant::now(), d));
        put_twist(d)?;
    }
    say!("(publisher fell behind its schedule {} times on this machine)", clock.behind);
    let flood_end = Instant::now();
    // Let the last updates drain through the emulated line.
    spin_until(flood_end + Duration::from_millis(100));
    let got = updates(&emu_a.records()[from..], byte_time);
    let w0 = t0 + Duration::from_secs_f64(FLOOD_WARMUP_S);
    let in_window: Vec<&Received> =
        got.iter().filter(|u| u.start >= w0 && u.end <= flood_end).collect();
    let window_s = (flood_end - w0).as_secs_f64();
    let capacity = window_s / period;
    say!("\npacing threshold: {max_queued_updates} update(s) queued ahead");
    say!(
        "flood: {FLOOD_HZ} Hz twists for {FLOOD_S} s, emulated {baud}-baud link ({:.1} updates/s max):",
        1.0 / period
    );
    say!(
        "updates on the wire {:>5} in {window_s:.2} s = {:.1}/s, link utilisation {:.1} %",
        in_window.len(),
        in_window.len() as f64 / window_s,
        100.0 * in_window.len() as f64 / capacity
    );
    // Which twist each update carries: the latest put of its duty before it started.
    let mut carried: Vec<(usize, &Received)> = Vec::new();
    for u in &in_window {
        let Some(i) = puts.iter().rposition(|&(t, d)| d == u.duty && t <= u.start) else {
            continue;
        };
        carried.push((i, u));
    }
    // Where the line idled: the bridge was late (this machine's scheduling) or had nothing new.
    let gaps: Vec<f64> = in_window
        .windows(2)
        .map(|w| w[1].start.saturating_duration_since(w[0].end).as_secs_f64())
        .filter(|&g| g > 1e-5)
        .collect();
    say!(
        "line idle between updates: {} gaps, {:.1} ms in all ({:.1} % of the window), longest {:.1} ms",
        gaps.len(),
        gaps.iter().sum::<f64>() * 1e3,
        100.0 * gaps.iter().sum::<f64>() / window_s,
        gaps.iter().cloned().fold(0.0, f64::max) * 1e3
    );
    let backlog = carried.windows(2).filter(|w| w[1].0 <= w[0].0).count();
    // A twist put more than (p99 hop latency) before the update's earliest possible write
    // (its start less the longest the pacing lets an update wait) was available to the bridge.
    let max_wait = max_queued_updates * period;
    let hop = Duration::from_secs_f64(a99);
    let stale = carried
        .iter()
        .filter(|(i, u)| {
            let earliest_write = u.start - Duration::from_secs_f64(max_wait);
            puts[i + 1..].iter().any(|&(t, _)| t + hop < earliest_write)
        })
        .count();
    say!(
        "updates carrying an older twist than a previous update: {backlog}; carrying a twist \
         older than the newest available: {stale} of {}",
        carried.len()
    );
    let age_start: Vec<f64> =
        carried.iter().map(|(i, u)| (u.start - puts[*i].0).as_secs_f64()).collect();
    let age_end: Vec<f64> =
        carried.iter().map(|(i, u)| (u.end - puts[*i].0).as_secs_f64()).collect();
    say!("age of the command on the wire (limit: two update periods = {:.0} us):", 2e6 * period);
    let (_, _, first_byte) = summary("  put -> first byte of its update on the wire", age_start);
    let (_, _, last_byte) = summary("  put -> last byte of its update on the wire", age_end);
    let _ = std::io::stdout().flush();
    drop(pings);
    rt.block_on(node.close("bench"));
    let utilisation = 100.0 * in_window.len() as f64 / capacity;
    Ok(serde_json::json!({
        "payload_bytes": size,
        "latency": {
            "omni": omni_figures, "raw": raw_figures, "lost_omni": lost_a, "lost_raw": lost_b,
            "ratio_p50": a50 / b50, "ratio_p99": a99 / b99,
        },
        "flood": {
            "twists_hz": FLOOD_HZ, "updates_per_s": in_window.len() as f64 / window_s,
            "link_utilisation_percent": utilisation, "older_than_a_previous": backlog,
            "older_than_the_newest": stale, "updates": carried.len(),
            "put_to_first_byte": first_byte, "put_to_last_byte": last_byte,
        },
    }))
}
