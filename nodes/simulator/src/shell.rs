//! The simulator's Zenoh shell: the plant on wall time at a fixed rate, obeying the newest
//! `cmd/twist` through the same safety gate and drive mapping as the motor bridge, publishing
//! `state/wheels` (what the bridge would) and `sim/truth`.

use std::time::{Duration, Instant};

use anyhow::Result;
use omni_protocol::{EStop, PoseEstimate, Topic, TwistCmd, WheelState};
use omni_runtime::Node;
use tracing::{info, warn};

use crate::SimulatorCore;

/// Refused twists are logged at most this often.
const WARN_EVERY: Duration = Duration::from_secs(2);

pub async fn run(node: &Node, mut core: SimulatorCore, rate_hz: f64) -> Result<()> {
    let mut twists = node.latest::<TwistCmd>().await?;
    let mut estops = node.subscriber::<EStop>().await?;
    let wheels = node.publisher::<WheelState>().await?;
    let truth = node.publisher_on::<PoseEstimate>(Topic::SimTruth).await?;
    let clock = *node.clock();
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut last_s = clock.now_s();
    let mut last_warning: Option<Instant> = None;
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            _ = ticker.tick() => {}
        }
        while let Some(estop) = estops.try_recv() {
            info!(engaged = estop.msg.engaged, reason = %estop.msg.reason, "e-stop");
            core.on_estop(estop.msg.engaged, &estop.msg.reason);
        }
        if let Some(twist) = twists.take_new()
            && let Err(err) = core.on_twist(twist.msg.twist, clock.at_s(twist.received))
            && last_warning.is_none_or(|t| t.elapsed() >= WARN_EVERY)
        {
            last_warning = Some(Instant::now());
            warn!("twist refused, wheels stopped: {err}");
        }
        let now_s = clock.now_s();
        // The real elapsed time, so the plant keeps pace with the wall clock; a stall (a
        // suspended process) is not replayed as one huge step.
        let dt_s = (now_s - last_s).clamp(0.0, 5.0 * period.as_secs_f64());
        last_s = now_s;
        let step = core.step(now_s, dt_s);
        wheels.put(step.wheels).await?;
        truth.put(step.truth).await?;
    }
}
