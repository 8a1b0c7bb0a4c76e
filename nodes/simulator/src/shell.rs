//! The simulator's Zenoh shell: the plant on wall time at a fixed rate, obeying the newest
//! `cmd/twist` through the same safety gate and drive mapping as the motor bridge, publishing
//! `state/wheels` (what the bridge would) and `sim/truth`.
//!
//! Like the bridge, it slows to an idle rate while the wheels are stopped and no command is
//! being obeyed (a parked robot should cost next to nothing), and is back at full rate on the
//! first command.

use std::time::Duration;

use anyhow::Result;
use omni_protocol::{EStop, PoseEstimate, Topic, TwistCmd, WheelState};
use omni_runtime::{Node, RateLimit};
use tracing::{info, warn};

use crate::SimulatorCore;

/// Refused twists are logged at most this often.
const WARN_EVERY: Duration = Duration::from_secs(2);

pub async fn run(
    node: &Node,
    mut core: SimulatorCore,
    rate_hz: f64,
    idle_rate_hz: f64,
) -> Result<()> {
    let mut twists = node.latest::<TwistCmd>().await?;
    let mut estops = node.subscriber::<EStop>().await?;
    let wheels = node.publisher::<WheelState>().await?;
    let truth = node.publisher_on::<PoseEstimate>(Topic::SimTruth).await?;
    let clock = *node.clock();
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let idle_period = Duration::from_secs_f64(1.0 / idle_rate_hz.min(rate_hz));
    let mut next = tokio::time::Instant::now();
    let mut last_s = clock.now_s();
    let mut idle = false;
    let refused = RateLimit::new(WARN_EVERY);
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        let mut woken_by = None;
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            () = tokio::time::sleep_until(next) => {}
            // A command while parked: back to full rate at once if it moves the wheels.
            Some(twist) = twists.changed(), if idle => woken_by = Some(twist),
        }
        while let Some(estop) = estops.try_recv() {
            info!(engaged = estop.msg.engaged, reason = %estop.msg.reason, "e-stop");
            core.on_estop(estop.msg.engaged, &estop.msg.reason);
        }
        let woke_early = woken_by.is_some();
        if let Some(twist) = twists.take_new().or(woken_by)
            && let Err(err) = core.on_twist(twist.msg.twist, clock.at_s(twist.received))
            && let Some(suppressed) = refused.check()
        {
            warn!(suppressed, "twist refused, wheels stopped: {err}");
        }
        let now_s = clock.now_s();
        if woke_early && core.gate().stopped_at(now_s) {
            // A zero twist while parked changes nothing: keep the idle pace.
            continue;
        }
        // The real elapsed time, so the plant keeps pace with the wall clock; a stall (a
        // suspended process) is not replayed as one huge step.
        let elapsed_s = (now_s - last_s).clamp(0.0, 5.0 * idle_period.as_secs_f64());
        last_s = now_s;
        let step = core.advance(now_s, elapsed_s);
        wheels.put(step.wheels).await?;
        truth.put(step.truth).await?;
        // Parked: every wheel told zero (no command, the deadman, an e-stop, or zero twists)
        // and the plant at rest (a lagging motor may still be spinning down).
        idle = step.wheels.duty == [0; 4] && core.plant().omega().iter().all(|w| w.abs() < 1e-9);
        next = tokio::time::Instant::now() + if idle { idle_period } else { period };
    }
}
