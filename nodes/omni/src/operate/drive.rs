//! `omni drive`: jog the robot as the `teleop` command source (publish a body twist for a
//! while, then a zero twist).
//!
//! It waits until the bridge (or the simulator) is listening before it publishes: a jog that
//! starts before its route exists loses its first commands. The runtime's publishers stamp the
//! headers and set the QoS.

use std::time::{Duration, Instant};

use anyhow::Result;
use omni_protocol::{Header, SourceName, Twist2, TwistCmd};
use omni_runtime::{CommonArgs, Node};
use tracing::{info, warn};

use crate::BadInput;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Forward speed, m/s (body frame).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_name = "M_S")]
    pub vx: f64,
    /// Leftward speed, m/s (body frame).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_name = "M_S")]
    pub vy: f64,
    /// Turn rate, rad/s, counter-clockwise.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_name = "RAD_S")]
    pub wz: f64,
    /// How long to drive, seconds (0: until Ctrl-C).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub duration: f64,
    /// Twists per second (the bridge's deadman stops the motors if they come slower than its
    /// command timeout, 0.3 s by default).
    #[arg(long, default_value_t = 20.0, value_name = "HZ")]
    pub rate: f64,
    /// Wait at most this long for a bridge or simulator to listen, seconds.
    #[arg(long, default_value_t = 3.0, value_name = "S")]
    pub wait: f64,
    #[command(flatten)]
    pub common: CommonArgs,
}

impl Args {
    fn check(&self) -> Result<(), BadInput> {
        for (name, v) in [("--vx", self.vx), ("--vy", self.vy), ("--wz", self.wz)] {
            if !v.is_finite() {
                return Err(BadInput(format!("{name} {v}: must be a finite number")));
            }
        }
        if !(self.duration.is_finite() && (0.0..=3600.0).contains(&self.duration)) {
            return Err(BadInput(format!("--duration {}: must be 0..=3600 s", self.duration)));
        }
        if !(self.rate.is_finite() && (5.0..=1000.0).contains(&self.rate)) {
            return Err(BadInput(format!(
                "--rate {}: must be 5..=1000 Hz (slower trips the deadman)",
                self.rate
            )));
        }
        check_wait(self.wait)
    }
}

pub(crate) fn check_wait(wait: f64) -> Result<(), BadInput> {
    if wait.is_finite() && (0.0..=60.0).contains(&wait) {
        Ok(())
    } else {
        Err(BadInput(format!("--wait {wait}: must be 0..=60 s")))
    }
}

/// The command source a person at the keyboard speaks as (`robot.toml` ranks it above the
/// controller).
pub const TELEOP: &str = "teleop";

/// Zero twists sent at the end: more than one, so a lost sample does not leave the robot to
/// the deadman.
const FINAL_ZEROS: usize = 3;

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    args.check()?;
    omni_runtime::block_on(async move {
        let node = Node::start("drive", &args.common).await?;
        let result = drive(&node, &args).await;
        node.close("done").await;
        result
    })?
}

async fn drive(node: &Node, args: &Args) -> Result<()> {
    let twists = node.source_publisher::<TwistCmd>(&SourceName::new(TELEOP)?).await?;
    if !twists.wait_for_subscriber(Duration::from_secs_f64(args.wait)).await {
        warn!(key = %twists.key(), "no motor bridge or simulator is listening (yet); publishing anyway");
    }
    let twist = Twist2::new(args.vx, args.vy, args.wz);
    let period = Duration::from_secs_f64(1.0 / args.rate);
    info!(
        vx = args.vx, vy = args.vy, wz = args.wz,
        duration_s = args.duration, rate_hz = args.rate, key = %twists.key(),
        "driving"
    );
    let start = Instant::now();
    let end = (args.duration > 0.0).then(|| start + Duration::from_secs_f64(args.duration));
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    let mut sent = 0u64;
    let result: Result<()> = loop {
        tokio::select! {
            why = &mut shutdown => {
                info!(why, "interrupted");
                break Ok(());
            }
            _ = ticker.tick() => {
                if end.is_some_and(|e| Instant::now() >= e) {
                    break Ok(());
                }
                if let Err(e) = twists.put(TwistCmd { header: Header::default(), twist }).await {
                    break Err(e);
                }
                sent += 1;
            }
        }
    };
    // Whatever happened, end on zero.
    for _ in 0..FINAL_ZEROS {
        twists.put(TwistCmd { header: Header::default(), twist: Twist2::ZERO }).await?;
        tokio::time::sleep(period.min(Duration::from_millis(20))).await;
    }
    info!(twists = sent, elapsed_s = start.elapsed().as_secs_f64(), "stopped: zero twist sent");
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_drive_flags_are_bad_input() {
        let parse = |extra: &[&str]| crate::parse_flags::<Args>(extra);
        assert!(parse(&["--vx", "-0.2", "--wz", "0.5"]).check().is_ok());
        for bad in [
            &["--vx", "nan"][..],
            &["--wz", "inf"],
            &["--rate", "1"],
            &["--duration=-1"],
            &["--wait", "1e9"],
        ] {
            assert!(parse(bad).check().is_err(), "{bad:?}");
        }
    }
}
