//! The bridge's Zenoh shell: `cmd/twist`, `cmd/estop` and `cmd/wheel_duty` in, `state/wheels`
//! out, the [`SerialBridge`] in between.
//!
//! Commands are taken in Zenoh's own callbacks and go straight to the bridge, which writes at
//! once when the link can take it: no queue, no extra thread hop, so nothing but the newest
//! command can ever be written. A `cmd/twist` sample that does not decode stops the wheels
//! (whoever sent it meant to command them); the typed subscribers of `omni-runtime` would drop
//! it silently, which is why these three are declared here.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use omni_mecanum::{RobotConfig, SafetyGate};
use omni_protocol::codec::{Message, check_encoding, decode};
use omni_protocol::{EStop, Header, TwistCmd, WheelDutyCmd, WheelState};
use omni_runtime::Node;
use tracing::{info, warn};
use zenoh::sample::Sample;

use crate::core::{BridgeConfig, BridgeCore, WheelReport};
use crate::serial::{self, SerialBridge};

/// Everything the bridge node needs besides its Zenoh node.
#[derive(Debug, Clone)]
pub struct BridgeSetup {
    /// The MegaPi's serial device (e.g. `/dev/ttyUSB0`, or an emulator's pty).
    pub port: PathBuf,
    pub robot: RobotConfig,
    pub config: BridgeConfig,
    /// Accept `cmd/wheel_duty` (calibration sweeps drive one wheel at a raw duty).
    pub allow_calibration: bool,
}

/// Warnings about one kind of refused input, at most one per period with a count of the rest:
/// a flood of bad commands must not flood the log.
struct Limiter {
    every: Duration,
    last: Mutex<Option<Instant>>,
    suppressed: AtomicU64,
}

impl Limiter {
    fn new(every: Duration) -> Self {
        Self { every, last: Mutex::new(None), suppressed: AtomicU64::new(0) }
    }

    /// `Some(n)`: log now, `n` similar messages were suppressed since the last one.
    fn check(&self) -> Option<u64> {
        let now = Instant::now();
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        if last.is_none_or(|t| now.duration_since(t) >= self.every) {
            *last = Some(now);
            Some(self.suppressed.swap(0, Ordering::Relaxed))
        } else {
            self.suppressed.fetch_add(1, Ordering::Relaxed);
            None
        }
    }
}

const WARN_EVERY: Duration = Duration::from_secs(2);

fn decode_sample<T: Message>(sample: &Sample) -> Result<T, omni_protocol::codec::DecodeError> {
    check_encoding::<T>(&sample.encoding().to_string())?;
    decode::<T>(&sample.payload().to_bytes())
}

/// Serves until SIGINT/SIGTERM. On every way out (signal, error, panic) the motors get zeros.
pub async fn run(node: &Node, setup: BridgeSetup) -> Result<()> {
    serial::install_panic_hook();
    let clock = *node.clock();
    let wheels = node.publisher::<WheelState>().await?;
    let (tx, mut reports) = tokio::sync::mpsc::unbounded_channel::<WheelReport>();
    let gate = SafetyGate::new(setup.robot.drive_model(), setup.robot.safety)
        .allow_calibration(setup.allow_calibration);
    let core = BridgeCore::new(gate, setup.config, clock.now_s());
    let bridge = Arc::new(
        SerialBridge::start(
            core,
            &setup.port,
            setup.config.baud,
            clock,
            Box::new(move |r| {
                let _ = tx.send(r);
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
        keepalive_s = ?setup.config.keepalive_s,
        settle_s = setup.config.settle_s,
        allow_calibration = setup.allow_calibration,
        "motor bridge serving"
    );

    let session = node.session();
    let robot = node.robot();
    let _twists = {
        let bridge = bridge.clone();
        let (bad, refused) = (Limiter::new(WARN_EVERY), Limiter::new(WARN_EVERY));
        let key = robot.key(TwistCmd::TOPIC).to_string();
        session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let received = Instant::now();
                match decode_sample::<TwistCmd>(&sample) {
                    Ok(cmd) => {
                        if let Err(e) = bridge.twist(cmd.twist, received)
                            && let Some(n) = refused.check()
                        {
                            warn!(suppressed = n, "twist refused, motors zeroed: {e}");
                        }
                    }
                    Err(e) => {
                        bridge.bad_command(received);
                        if let Some(n) = bad.check() {
                            warn!(
                                suppressed = n,
                                "undecodable sample on {key}, motors zeroed: {e}"
                            );
                        }
                    }
                }
            })
            .await
            .map_err(|e| anyhow!("cannot subscribe to cmd/twist: {e}"))?
    };
    let _estops = {
        let bridge = bridge.clone();
        let bad = Limiter::new(WARN_EVERY);
        session
            .declare_subscriber(robot.key(EStop::TOPIC).to_string())
            .callback(move |sample| {
                let received = Instant::now();
                match decode_sample::<EStop>(&sample) {
                    Ok(e) => {
                        if !bridge.estop(e.engaged, &e.reason, received) {
                            // A repeat: senders send several, it latches.
                        } else if e.engaged {
                            warn!(reason = %e.reason, "E-STOP engaged: motors zeroed until released");
                        } else {
                            info!(
                                reason = %e.reason,
                                "e-stop released (motors stay at zero until the next command)"
                            );
                        }
                    }
                    Err(e) => {
                        if let Some(n) = bad.check() {
                            warn!(suppressed = n, "undecodable e-stop sample ignored: {e}");
                        }
                    }
                }
            })
            .await
            .map_err(|e| anyhow!("cannot subscribe to cmd/estop: {e}"))?
    };
    let _duties = {
        let bridge = bridge.clone();
        let allowed = setup.allow_calibration;
        let refused = Limiter::new(WARN_EVERY);
        session
            .declare_subscriber(robot.key(WheelDutyCmd::TOPIC).to_string())
            .callback(move |sample| {
                let received = Instant::now();
                let result = decode_sample::<WheelDutyCmd>(&sample)
                    .map_err(|e| e.to_string())
                    .and_then(|cmd| {
                        if allowed {
                            bridge
                                .wheel_duty(cmd.wheel, cmd.duty, received)
                                .map_err(|e| e.to_string())
                        } else {
                            Err("ignored: start the bridge with --allow-calibration".to_owned())
                        }
                    });
                if let Err(e) = result
                    && let Some(n) = refused.check()
                {
                    warn!(suppressed = n, "wheel duty refused: {e}");
                }
            })
            .await
            .map_err(|e| anyhow!("cannot subscribe to cmd/wheel_duty: {e}"))?
    };

    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    let why = loop {
        tokio::select! {
            why = &mut shutdown => break why,
            report = reports.recv() => {
                let Some(report) = report else { break "bridge stopped" };
                wheels.put(wheel_state(report)).await?;
            }
        }
    };
    bridge.shutdown(why);
    // The zero state the shutdown published, and anything before it.
    while let Ok(report) = reports.try_recv() {
        let _ = wheels.put(wheel_state(report)).await;
    }
    Ok(())
}

fn wheel_state(r: WheelReport) -> WheelState {
    // The publisher stamps the header.
    WheelState { header: Header::default(), omega: r.omega, duty: r.duty }
}

struct ZeroOnDrop(Arc<SerialBridge>);

impl Drop for ZeroOnDrop {
    fn drop(&mut self) {
        self.0.shutdown("node stopping");
    }
}
