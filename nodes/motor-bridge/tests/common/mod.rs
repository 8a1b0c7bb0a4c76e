//! The rig the bridge's process tests share: a router, a real `omni motor-bridge` on the
//! MegaPi emulator's pty (in the test process, so its records and the test share one clock),
//! and the test's own Zenoh node to command it.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use omni_megapi::emulator::{Emulator, EmulatorConfig, MotorRecord};
use omni_protocol::codec::Message;
use omni_protocol::{BridgeStatus, Header, Twist2, TwistCmd, WheelState};
use omni_runtime::Node;
use omni_tests::{Proc, Stack, workspace};

/// The seed robot's MegaPi ports, in the order the seed's `setFourMotors` sends to them.
pub const SEED_PORTS: [u8; 4] = [11, 2, 3, 10];
pub const STARTUP: Duration = Duration::from_secs(60);
pub const TIMEOUT: Duration = Duration::from_secs(10);

/// A pty link path no other test uses.
pub fn link_path(name: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let dir = workspace().join("target").join("omni-tests");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(format!("megapi-{}-{}-{name}", std::process::id(), N.fetch_add(1, Ordering::Relaxed)))
}

pub fn emulator(link: &Path) -> Emulator {
    Emulator::start(EmulatorConfig {
        link_path: Some(link.to_path_buf()),
        ..EmulatorConfig::default()
    })
    .unwrap()
}

/// Port -> duty of the last frame of each port from `records[from..]`.
pub fn duties_after(records: &[MotorRecord], from: usize) -> BTreeMap<u8, i16> {
    records.iter().skip(from).map(|r| (r.port, r.duty)).collect()
}

pub fn all_zero(duties: &BTreeMap<u8, i16>) -> bool {
    duties.len() == 4 && duties.values().all(|&d| d == 0)
}

pub fn any_nonzero(records: &[MotorRecord], from: usize) -> bool {
    records.iter().skip(from).any(|r| r.duty != 0)
}

/// The deadman's gap on the board's side of the wire: from the last nonzero frame to the
/// moment all four ports have been told zero after it; `None` until they have.
pub fn deadman_gap(records: &[MotorRecord]) -> Option<Duration> {
    let last = records.iter().rposition(|m| m.duty != 0)?;
    let mut seen = BTreeMap::new();
    records[last + 1..].iter().find_map(|r| {
        seen.insert(r.port, r.duty);
        all_zero(&seen).then(|| r.at.duration_since(records[last].at))
    })
}

/// The bridge's own figures, from its log: how late after each deadline its deadman's zeros
/// went out, seconds (`deadman: ... motors zeroed X ms after the deadline`).
pub fn deadman_lateness_s(log: &str) -> Vec<f64> {
    log.lines()
        .filter_map(|l| l.split("motors zeroed ").nth(1)?.split(" ms after the deadline").next())
        .filter_map(|ms| ms.trim().parse::<f64>().ok().map(|ms| ms / 1e3))
        .collect()
}

/// A router, a bridge on an emulated board, and (in the test) a Zenoh node to command it.
pub struct Rig {
    // Dropped in this order: processes first, then the test's session, then the board.
    pub stack: Stack,
    pub zenoh: Zenoh,
    pub emu: Option<Emulator>,
    pub link: PathBuf,
}

impl Rig {
    pub fn new(name: &str, bridge_args: &[&str]) -> Rig {
        Rig::with_env(name, bridge_args, &[])
    }

    /// A rig whose bridge runs with `env` (fault injection).
    pub fn with_env(name: &str, bridge_args: &[&str], env: &[(&str, &str)]) -> Rig {
        // Build omni first: an emulator left without a bridge for the length of a build would
        // be a board nobody opened.
        omni_tests::omni_bin();
        let link = link_path(name);
        let emu = emulator(&link);
        let mut stack = Stack::new(name);
        let port = link.to_string_lossy().into_owned();
        let mut args = vec!["--port", &port, "--settle-s", "0"];
        args.extend_from_slice(bridge_args);
        stack.node_env("motor-bridge", &args, env);
        // The bridge zeroes all four motors before anything else.
        let (ok, records) = emu.wait_for(STARTUP, |r| r.len() >= 4);
        assert!(ok, "the bridge never wrote: {}", stack.procs[0].log());
        assert_eq!(
            records[..4].iter().map(|r| (r.port, r.duty)).collect::<Vec<_>>(),
            vec![(3, 0), (2, 0), (11, 0), (10, 0)],
            "zeros first"
        );
        let zenoh = Zenoh::new(&stack);
        Rig { stack, zenoh, emu: Some(emu), link }
    }

    /// Starts another bridge on the same robot name, port and state directory (after the
    /// previous one exited), and waits for its zeros on open.
    pub fn restart_bridge(&mut self, bridge_args: &[&str], env: &[(&str, &str)]) {
        *self.zenoh.status.lock().unwrap() = None;
        let before = self.emu().records().len();
        let port = self.link.to_string_lossy().into_owned();
        let mut args = vec!["--port", &port, "--settle-s", "0"];
        args.extend_from_slice(bridge_args);
        self.stack.node_env("motor-bridge", &args, env);
        let (ok, _) = self.emu().wait_for(STARTUP, |r| r.len() >= before + 4);
        assert!(ok, "the restarted bridge never wrote: {}", self.bridge().log());
    }

    /// Runs `omni ARGS... --robot R --connect E` to completion; it must succeed.
    pub fn omni(&self, args: &[&str]) -> String {
        let common = self.stack.common_args();
        let mut all = args.to_vec();
        all.extend(common.iter().map(String::as_str));
        let (code, out, err) = omni_tests::run(&all, Duration::from_secs(30));
        assert_eq!(code, Some(0), "omni {args:?}: {err}");
        out
    }

    pub fn emu(&self) -> &Emulator {
        self.emu.as_ref().expect("the board is plugged in")
    }

    pub fn bridge(&mut self) -> &mut Proc {
        self.stack.proc("motor-bridge").expect("the bridge was started")
    }

    /// Waits until a nonzero duty arrives after record `from`.
    pub fn wait_moving(&self, from: usize) -> Vec<MotorRecord> {
        let (ok, records) = self.emu().wait_for(TIMEOUT, |r| any_nonzero(r, from));
        assert!(ok, "the motors never moved");
        records
    }
}

/// The test's own Zenoh node: twists at 50 Hz while `drive` is set, e-stops, raw samples.
pub struct Zenoh {
    rt: tokio::runtime::Runtime,
    node: Option<Node>,
    twist: tokio::sync::watch::Sender<Option<Twist2>>,
    pub twists_sent: Arc<AtomicU64>,
    pub wheel_states: Arc<AtomicU64>,
    /// The newest `state/bridge`.
    status: Arc<std::sync::Mutex<Option<BridgeStatus>>>,
}

impl Zenoh {
    pub fn new(stack: &Stack) -> Zenoh {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let node = rt.block_on(Node::start("test", &stack.client_args())).unwrap();
        let publisher = rt
            .block_on(
                node.source_publisher::<TwistCmd>(
                    &omni_protocol::SourceName::new("teleop").unwrap(),
                ),
            )
            .unwrap();
        let (twist, mut rx) = tokio::sync::watch::channel(None::<Twist2>);
        let twists_sent = Arc::new(AtomicU64::new(0));
        let sent = twists_sent.clone();
        rt.spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(20));
            loop {
                tokio::select! {
                    _ = tick.tick() => {}
                    r = rx.changed() => if r.is_err() { return },
                }
                let current = *rx.borrow_and_update();
                if let Some(t) = current {
                    let _ = publisher.put(TwistCmd { header: Header::default(), twist: t }).await;
                    sent.fetch_add(1, Ordering::Relaxed);
                }
            }
        });
        let wheel_states = Arc::new(AtomicU64::new(0));
        let count = wheel_states.clone();
        let mut states = rt.block_on(node.subscriber::<WheelState>()).unwrap();
        rt.spawn(async move {
            while states.recv().await.is_some() {
                count.fetch_add(1, Ordering::Relaxed);
            }
        });
        let status = Arc::new(std::sync::Mutex::new(None));
        let newest = status.clone();
        let mut statuses = rt.block_on(node.subscriber::<BridgeStatus>()).unwrap();
        rt.spawn(async move {
            while let Some(s) = statuses.recv().await {
                *newest.lock().unwrap() = Some(s.msg);
            }
        });
        Zenoh { rt, node: Some(node), twist, twists_sent, wheel_states, status }
    }

    pub fn node(&self) -> &Node {
        self.node.as_ref().expect("open until drop")
    }

    /// Publish `twist` every 20 ms from now on (`None`: stop publishing).
    pub fn drive(&self, twist: Option<Twist2>) {
        self.twist.send_replace(twist);
    }

    /// The newest `state/bridge` status.
    pub fn status(&self) -> Option<BridgeStatus> {
        self.status.lock().unwrap().clone()
    }

    /// Waits until a `state/bridge` status satisfies `f`; returns it.
    pub fn wait_status(&self, what: &str, f: impl Fn(&BridgeStatus) -> bool) -> BridgeStatus {
        let mut last = None;
        omni_tests::eventually(what, TIMEOUT, || {
            last = self.status();
            last.as_ref().is_some_and(&f)
        });
        last.expect("checked")
    }

    /// Puts raw bytes with an encoding on `omni/<robot>/<topic>`, blocking rather than
    /// dropping: the test's one sample must arrive (a plain `put` is congestion control Drop,
    /// which on a loaded machine dropped the garbage e-stop this sends before the bridge saw it).
    pub fn put_raw(&self, topic: &str, bytes: Vec<u8>, encoding: &str) {
        let key = format!("omni/{}/{topic}", self.node().robot());
        self.put_blocking(key, bytes, encoding);
    }

    /// Puts raw bytes with an encoding on the robot's `cmd/twist/teleop` (blocking, as
    /// [`Zenoh::put_raw`]: what is under test is the bridge's answer, not the path's drops).
    pub fn put_raw_twist(&self, bytes: Vec<u8>, encoding: &'static str) {
        let teleop = omni_protocol::SourceName::new("teleop").unwrap();
        let key = self.node().robot().source_key(TwistCmd::TOPIC, &teleop).to_string();
        self.put_blocking(key, bytes, encoding);
    }

    fn put_blocking(&self, key: String, bytes: Vec<u8>, encoding: &str) {
        self.rt.block_on(async {
            let put = self.node().session().put(key, bytes).encoding(encoding);
            put.congestion_control(zenoh::qos::CongestionControl::Block).await.unwrap();
        });
    }
}

impl Drop for Zenoh {
    fn drop(&mut self) {
        self.drive(None);
        if let Some(node) = self.node.take() {
            self.rt.block_on(node.close("test"));
        }
    }
}
