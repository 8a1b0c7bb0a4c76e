//! `omni estop [--release]`: engage (or release) the e-stop and wait until a motor bridge or
//! simulator says so on `state/bridge`.
//!
//! The e-stop publishers block under congestion, go at `Priority::RealTime` and express
//! (`Qos::ESTOP`), and repeat until acknowledged: success means the latch is seen, not that
//! some subscriber (a recorder counts) matched.

use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use omni_protocol::{BridgeStatus, EStop, EStopRelease, Header};
use omni_runtime::{CommonArgs, Node};

use super::drive::check_wait;

#[derive(Debug, clap::Args)]
pub struct EstopArgs {
    /// Release a latched e-stop (the motors stay at zero until the next command).
    #[arg(long)]
    pub release: bool,
    /// Why, for the logs and `state/bridge`.
    #[arg(long, value_name = "TEXT")]
    pub reason: Option<String>,
    /// Wait at most this long for a bridge or simulator to acknowledge, seconds; nobody
    /// acknowledging is an error (exit 1).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub wait: f64,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// How often the command is repeated until acknowledged.
const REPEAT_EVERY: Duration = Duration::from_millis(50);

/// Whether `status` acknowledges what was asked.
fn acknowledges(status: &BridgeStatus, engage: bool) -> bool {
    status.estop.is_some() == engage
}

pub fn run_estop(args: EstopArgs) -> Result<()> {
    omni_runtime::logging::init();
    check_wait(args.wait)?;
    let engage = !args.release;
    let reason = args.reason.clone().unwrap_or_else(|| {
        if engage { "omni estop".into() } else { "omni estop --release".into() }
    });
    omni_runtime::block_on(async move {
        let node = Node::start("estop", &args.common).await?;
        let result = send_until_acknowledged(&node, engage, &reason, args.wait).await;
        node.close("done").await;
        let status = result?;
        let what = if engage { "e-stop engaged" } else { "e-stop released" };
        let latch = status.estop.as_deref().map_or(String::new(), |r| format!(" (latched: {r})"));
        println!("{what}: acknowledged by {} on robot {}{latch}", status.node, node_robot(&args));
        Ok(())
    })?
}

fn node_robot(args: &EstopArgs) -> &str {
    args.common.robot.as_str()
}

/// Publishes the engage (or release) every [`REPEAT_EVERY`] until a `state/bridge` status
/// shows it, at most `wait_s`. The one e-stop sender: `omni estop` and `omni teleop`'s keys.
pub(crate) async fn send_until_acknowledged(
    node: &Node,
    engage: bool,
    reason: &str,
    wait_s: f64,
) -> Result<BridgeStatus> {
    let mut statuses = node.subscriber::<BridgeStatus>().await?;
    let engages = node.publisher::<EStop>().await?;
    let releases = node.publisher::<EStopRelease>().await?;
    let key = if engage { engages.key().to_string() } else { releases.key().to_string() };
    let deadline = Instant::now() + Duration::from_secs_f64(wait_s);
    let mut ticker = tokio::time::interval(REPEAT_EVERY);
    loop {
        tokio::select! {
            _ = ticker.tick() => {
                if Instant::now() >= deadline {
                    let what = if engage { "engaged" } else { "released" };
                    bail!(
                        "no motor bridge or simulator acknowledged on state/bridge within {wait_s} s \
                         (is one running, on robot {} and this router?): the e-stop is NOT known \
                         to be {what}; sent on {key}",
                        node.robot()
                    );
                }
                if engage {
                    engages.put(EStop::new(Header::default(), reason)).await?;
                } else {
                    releases.put(EStopRelease::new(Header::default(), reason)).await?;
                }
            }
            Some(status) = statuses.recv() => {
                if acknowledges(&status.msg, engage) {
                    return Ok(status.msg);
                }
            }
        }
    }
}
