//! The bridge's Zenoh shell: `cmd/**` in, `state/wheels` and `state/bridge` out, the
//! [`SerialBridge`] in between. `state/wheels` is an advanced (cached, recoverable) stream, and
//! the newest `state/pose` and `state/map` are kept here for an estimator that restarts.
//!
//! Commands are taken raw in Zenoh's own callback (no queue) and go straight to the bridge's
//! intake (the one the simulator shares), which decodes them and writes at once when the link
//! can take it: no extra thread hop, so nothing but the newest command is ever written.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use omni_mecanum::params::ParamTable;
use omni_mecanum::{Heard, RobotConfig, SafetyGate};
use omni_protocol::{BridgeStatus, Header, WheelState};
use omni_runtime::{Node, RateLimit};
use tracing::{info, warn};

use crate::core::{BridgeConfig, BridgeCore, BridgeParams, WheelReport};
use crate::fault::{self, Fault};
use crate::latch::LatchStore;
use crate::serial::{self, Report, SerialBridge};

/// Everything the bridge node needs besides its Zenoh node.
#[derive(Debug, Clone)]
pub struct BridgeSetup {
    /// The MegaPi's serial device (e.g. `/dev/ttyUSB0`, or an emulator's pty).
    pub port: PathBuf,
    pub robot: RobotConfig,
    pub config: BridgeConfig,
    /// Accept `cmd/wheel_duty` (calibration sweeps drive one wheel at a raw duty).
    pub allow_calibration: bool,
    /// Where the e-stop latch and the unclean-exit marker live ([`LatchStore`]).
    pub state_dir: PathBuf,
}

/// Refused or undecodable commands are logged at most this often (with a count of the rest).
const WARN_EVERY: Duration = Duration::from_secs(2);

/// Serves until a stop signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT). On every way out (signal,
/// error, panic) the motors get zeros.
pub async fn run(node: &Node, setup: BridgeSetup) -> Result<()> {
    serial::install_panic_hook();
    let fault = fault::from_env();
    if let Some(fault) = fault {
        warn!(?fault, "fault injection armed ({}): tests only", fault::ENV);
    }
    // The latch comes back from disk before anything can move: a restart never clears it.
    let (store, latched) =
        LatchStore::open(&setup.state_dir).context("the e-stop latch cannot be kept")?;
    let clock = *node.clock();
    // Cached, so an estimator across a router restart or a cut link recovers every sample.
    let wheels = node.advanced_publisher::<WheelState>().await?;
    // The newest pose the estimator published, for an estimator that restarts (its own
    // cache dies with it): beside the wheels, the process that outlives it.
    let _last_pose = node.keeper::<omni_protocol::PoseEstimate>().await?;
    // And its map (EKF-SLAM's, or the detection counts against a known one).
    let _last_map = node.keeper::<omni_protocol::LandmarkMapState>().await?;
    let statuses = node.publisher::<BridgeStatus>().await?;
    // Each report is stamped where it is made, right after its duties were written, and
    // published from here: the stamp says when the wheels were told, whenever it is sent.
    let (tx, mut reports) = tokio::sync::mpsc::unbounded_channel::<(Report, u64)>();
    let gate = SafetyGate::new(setup.robot.drive_model(), setup.robot.safety, &setup.robot.sources)
        .allow_calibration(setup.allow_calibration);
    let mut core = BridgeCore::new(gate, setup.config, clock.now_s());
    if let Some(why) = &latched {
        core.engage(why);
        warn!(
            "starting with the E-STOP LATCHED: {why}; motors stay at zero until \
             `omni estop --release`"
        );
    }
    let bridge = Arc::new(
        SerialBridge::start(
            core,
            &setup.port,
            setup.config.baud,
            clock,
            Box::new(move |r| {
                let _ = tx.send((r, clock.stamp_ns()));
            }),
        )
        .context("cannot start the serial bridge")?,
    );
    // Whatever happens from here on, the motors are zeroed before this function returns.
    let _zero = ZeroOnDrop(bridge.clone());
    info!(
        port = %setup.port.display(),
        baud = setup.config.baud,
        command_timeout_s = setup.robot.safety.command_timeout_s,
        sources = ?setup.robot.sources,
        keepalive_s = ?setup.config.keepalive_s,
        settle_s = setup.config.settle_s,
        allow_calibration = setup.allow_calibration,
        state_dir = %store.dir().display(),
        "motor bridge serving"
    );
    let store = Arc::new(store);

    let prefix = format!("omni/{}/", node.robot());
    let _commands = {
        let (bridge, store) = (bridge.clone(), store.clone());
        let floods = RateLimit::new(WARN_EVERY);
        node.subscribe_raw(&format!("{prefix}cmd/**"), move |sample| {
            let topic = sample.key().strip_prefix(&prefix).unwrap_or_default();
            let encoding = sample.encoding().to_string();
            let Some(heard) = bridge.sample(topic, &encoding, &sample.payload(), sample.received)
            else {
                return;
            };
            omni_runtime::log_limited(heard.log_line(), heard.floods(), &floods);
            persist(&store, &heard);
            if fault == Some(Fault::PanicOnCommand) && bridge.moving() {
                panic!("injected fault: panic in the command callback");
            }
        })
        .await?
    };

    let table = ParamTable::new(
        node.name(),
        BridgeParams::new(&setup.config, &setup.robot),
        BridgeParams::read_only(),
    );
    let mut tunables = omni_runtime::params::serve(node, table).await?;

    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    let fail_publish = AtomicBool::new(fault == Some(Fault::PublishFails));
    let why = loop {
        tokio::select! {
            why = &mut shutdown => break why,
            Some(params) = tunables.changed() => bridge.set_params(&params),
            report = reports.recv() => {
                let Some((report, stamp_ns)) = report else { break "bridge stopped" };
                if matches!(&report, Report::Wheels(r) if r.duty != [0; 4])
                    && fail_publish.swap(false, Ordering::Relaxed)
                {
                    // The error path a lost session takes: out through `?`, zeros on drop.
                    bail!("injected fault: publishing state/wheels failed");
                }
                publish(&wheels, &statuses, report, stamp_ns).await?;
            }
        }
    };
    bridge.shutdown(why);
    // The zero state and closed status the shutdown published, and anything before them.
    while let Ok((report, stamp_ns)) = reports.try_recv() {
        let _ = publish(&wheels, &statuses, report, stamp_ns).await;
    }
    // Only here is the exit clean: an error or a panic leaves the marker, and the next start
    // is latched.
    store.clean_exit().context("cannot remove the running marker")?;
    Ok(())
}

/// Keeps the latch on disk in step with the gate's.
fn persist(store: &LatchStore, heard: &Heard) {
    let result = match heard {
        Heard::Engaged { reason, first: true, .. } => store.save(Some(reason)),
        Heard::Released { was_latched: true, .. } => store.save(None),
        _ => return,
    };
    if let Err(e) = result {
        warn!(
            dir = %store.dir().display(),
            "cannot record the e-stop latch on disk ({e}): a restart would not know it"
        );
    }
}

async fn publish(
    wheels: &omni_runtime::Publisher<WheelState>,
    statuses: &omni_runtime::Publisher<BridgeStatus>,
    report: Report,
    stamp_ns: u64,
) -> Result<()> {
    match report {
        Report::Wheels(r) => wheels.put_stamped(wheel_state(r), stamp_ns).await.map(drop),
        Report::Status(s) => statuses.put_stamped(s, stamp_ns).await.map(drop),
    }
}

fn wheel_state(r: WheelReport) -> WheelState {
    // The publisher fills in the header.
    WheelState { header: Header::default(), omega: r.omega, duty: r.duty, angle_rad: r.angle_rad }
}

struct ZeroOnDrop(Arc<SerialBridge>);

impl Drop for ZeroOnDrop {
    fn drop(&mut self) {
        self.0.shutdown("node stopping");
    }
}
