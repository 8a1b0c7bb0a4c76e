//! The bridge's Zenoh shell: `cmd/twist`, `cmd/estop` and `cmd/wheel_duty` in, `state/wheels`
//! out, the [`SerialBridge`] in between.
//!
//! Commands are taken in Zenoh's own callbacks (the runtime's decoding subscriptions, no
//! queue) and go straight to the bridge, which writes at once when the link can take it: no
//! extra thread hop, so nothing but the newest command can ever be written. A `cmd/twist`
//! sample that does not decode stops the wheels from its own callback (whoever sent it meant
//! to command them).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use omni_mecanum::{RobotConfig, SafetyGate};
use omni_protocol::{EStop, Header, TwistCmd, WheelDutyCmd, WheelState};
use omni_runtime::{Node, RateLimit};
use tracing::{info, warn};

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

/// Refused or undecodable commands are logged at most this often (with a count of the rest).
const WARN_EVERY: Duration = Duration::from_secs(2);

/// Serves until a stop signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT). On every way out (signal,
/// error, panic) the motors get zeros.
pub async fn run(node: &Node, setup: BridgeSetup) -> Result<()> {
    serial::install_panic_hook();
    let clock = *node.clock();
    let wheels = node.publisher::<WheelState>().await?;
    // Each report is stamped where it is made, right after its duties were written, and
    // published from here: the stamp says when the wheels were told, whenever it is sent.
    let (tx, mut reports) = tokio::sync::mpsc::unbounded_channel::<(WheelReport, u64)>();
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
        keepalive_s = ?setup.config.keepalive_s,
        settle_s = setup.config.settle_s,
        allow_calibration = setup.allow_calibration,
        "motor bridge serving"
    );

    let _twists = {
        let (bridge, zero) = (bridge.clone(), bridge.clone());
        let (bad, refused) = (RateLimit::new(WARN_EVERY), RateLimit::new(WARN_EVERY));
        node.subscribe::<TwistCmd>(
            move |cmd| {
                if let Err(e) = bridge.twist(cmd.msg.twist, cmd.received)
                    && let Some(n) = refused.check()
                {
                    warn!(suppressed = n, "twist refused, motors zeroed: {e}");
                }
            },
            move |sample, e| {
                zero.bad_command(sample.received);
                if let Some(n) = bad.check() {
                    warn!(
                        suppressed = n,
                        "undecodable sample on {}, motors zeroed: {e}",
                        sample.key()
                    );
                }
            },
        )
        .await?
    };
    let _estops = {
        let bridge = bridge.clone();
        let bad = RateLimit::new(WARN_EVERY);
        node.subscribe::<EStop>(
            move |e| {
                if !bridge.estop(e.msg.engaged, &e.msg.reason, e.received) {
                    // A repeat: senders send several, it latches.
                } else if e.msg.engaged {
                    warn!(reason = %e.msg.reason, "E-STOP engaged: motors zeroed until released");
                } else {
                    info!(
                        reason = %e.msg.reason,
                        "e-stop released (motors stay at zero until the next command)"
                    );
                }
            },
            move |_, e| {
                if let Some(n) = bad.check() {
                    warn!(suppressed = n, "undecodable e-stop sample ignored: {e}");
                }
            },
        )
        .await?
    };
    let _duties = {
        let bridge = bridge.clone();
        let allowed = setup.allow_calibration;
        let refused = Arc::new(RateLimit::new(WARN_EVERY));
        let bad = refused.clone();
        node.subscribe::<WheelDutyCmd>(
            move |cmd| {
                let result = if allowed {
                    bridge
                        .wheel_duty(cmd.msg.wheel, cmd.msg.duty, cmd.received)
                        .map_err(|e| e.to_string())
                } else {
                    Err("ignored: start the bridge with --allow-calibration".to_owned())
                };
                if let Err(e) = result
                    && let Some(n) = refused.check()
                {
                    warn!(suppressed = n, "wheel duty refused: {e}");
                }
            },
            move |_, e| {
                if let Some(n) = bad.check() {
                    warn!(suppressed = n, "wheel duty refused: {e}");
                }
            },
        )
        .await?
    };

    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    let why = loop {
        tokio::select! {
            why = &mut shutdown => break why,
            report = reports.recv() => {
                let Some((report, stamp_ns)) = report else { break "bridge stopped" };
                wheels.put_stamped(wheel_state(report), stamp_ns).await?;
            }
        }
    };
    bridge.shutdown(why);
    // The zero state the shutdown published, and anything before it.
    while let Ok((report, stamp_ns)) = reports.try_recv() {
        let _ = wheels.put_stamped(wheel_state(report), stamp_ns).await;
    }
    Ok(())
}

fn wheel_state(r: WheelReport) -> WheelState {
    // The publisher fills in the header.
    WheelState { header: Header::default(), omega: r.omega, duty: r.duty }
}

struct ZeroOnDrop(Arc<SerialBridge>);

impl Drop for ZeroOnDrop {
    fn drop(&mut self) {
        self.0.shutdown("node stopping");
    }
}
