//! The controller's Zenoh shell.
//!
//! It steps the core on every new pose (so a pose reaches the wheels in well under a
//! millisecond: the loop runs at the pose rate, which follows the bridge's wheel-state rate),
//! on every goal, e-stop and `state/bridge` message, and at least once per `dt_s` without one
//! while driving (so a stale pose is noticed and the twist goes to zero). Each step publishes
//! the twist (as source `controller`) and the status. On shutdown it publishes one zero twist.

use std::time::Duration;

use anyhow::Result;
use omni_mecanum::Slowest;
use omni_mecanum::params::ParamTable;
use omni_protocol::{
    BridgeStatus, EStop, EStopRelease, Goal, GoalStatus, Header, PoseEstimate, SourceName, Twist2,
    TwistCmd,
};
use omni_runtime::Node;
use tokio::time::Instant;
use tracing::info;

use crate::{Controller, ControllerParams, SOURCE};

/// How often a controller whose output is zero steps without a new pose or goal: faster than
/// any sane `command_timeout_s` (default 0.3 s) and than a pose timeout needs (a stale pose
/// only ever makes the output zero, which it already is).
const IDLE_PERIOD: Duration = Duration::from_millis(200);

/// `slowest`: the drive's ([`omni_mecanum::DriveModel::slowest`]), so that the controller never
/// stops tighter than it can.
pub async fn run(node: &Node, params: ControllerParams, slowest: Slowest) -> Result<()> {
    let mut controller = Controller::new(params).for_drive(slowest);
    let floor = controller.drive_floor();
    if floor.theta_rad > params.arrival.theta_rad || floor.xy_m > params.arrival.xy_m {
        info!(
            xy_m = floor.xy_m.max(params.arrival.xy_m),
            theta_deg = floor.theta_rad.max(params.arrival.theta_rad).to_degrees(),
            "the drive's slowest motion (its dead zones) widens the arrival band"
        );
    }
    let table = ParamTable::new(node.name(), params, ControllerParams::read_only());
    let mut tunables = omni_runtime::params::serve(node, table).await?;
    let mut goals = node.latest::<Goal>().await?;
    let mut poses = node.latest::<PoseEstimate>().await?;
    let mut estops = node.subscriber::<EStop>().await?;
    let mut releases = node.subscriber::<EStopRelease>().await?;
    let mut bridge = node.latest::<BridgeStatus>().await?;
    let twists = node.source_publisher::<TwistCmd>(&SourceName::new(SOURCE)?).await?;
    let statuses = node.publisher::<GoalStatus>().await?;
    let clock = *node.clock();
    let period = Duration::from_secs_f64(params.dt_s);
    let mut next_tick = Instant::now() + period;
    let mut last_hold = None;
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            Some(goal) = goals.changed() => controller.on_goal(&goal.msg),
            Some(params) = tunables.changed() => controller.set_params(params),
            Some(pose) = poses.changed() => controller.on_pose(&pose.msg, clock.at_s(pose.received)),
            Some(_) = estops.recv() => controller.on_estop(true),
            Some(_) = releases.recv() => controller.on_estop(false),
            Some(status) = bridge.changed() => {
                // The periodic status (2 Hz) changes nothing most of the time: the loop runs
                // at the pose rate, not faster.
                if !controller.on_bridge_status(&status.msg) {
                    continue;
                }
            }
            () = tokio::time::sleep_until(next_tick) => {}
        }
        let out = controller.step(clock.now_s());
        // Holding still, there is no hurry: a slower keepalive still beats the bridge's
        // deadman, and a new pose or goal steps at once anyway.
        next_tick =
            Instant::now() + if out.twist.is_zero() { IDLE_PERIOD.max(period) } else { period };
        twists.put(TwistCmd { header: Header::default(), twist: out.twist }).await?;
        statuses.put(out.status).await?;
        if out.status.hold != last_hold {
            last_hold = out.status.hold;
            match last_hold {
                Some(hold) => info!(?hold, "holding at zero"),
                None => info!(goal = out.status.id, "driving"),
            }
        }
    }
    twists.put(TwistCmd { header: Header::default(), twist: Twist2::ZERO }).await?;
    Ok(())
}
