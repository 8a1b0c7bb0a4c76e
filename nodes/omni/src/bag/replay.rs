//! `omni replay FILE.mcap`: re-publishes a recording with its recorded timing (scaled by
//! `--speed`), JSON re-encoded into the exact omni payloads, raw samples as they came. The file
//! is streamed twice (a survey, then the replay), never held in memory; the schedule, selection
//! and remapping are [`omni_bag::replay`].
//!
//! Commands (`cmd/**`) are skipped, and said so per key, unless `--include-commands`; a
//! `--robot` whose motor bridge or simulator is alive is refused without `--yes`: recorded
//! poses and commands fed to a live robot move it.
//!
//! `--speed 0` publishes as fast as Zenoh takes it. Publishers block rather than drop when the
//! link is congested, at any speed, so a replay is lossless on the wire (a subscriber that
//! keeps only a bounded queue may still drop on its side).

use std::collections::HashMap;
use std::io::{IsTerminal as _, Write as _};
use std::path::PathBuf;
use std::time::Duration;

use omni_bag::replay::{Selection, Survey, items, survey};
use omni_protocol::{RobotName, RobotScope};
use omni_runtime::{Qos, RawPublisher, ZenohArgs};
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::qos::CongestionControl;

use crate::BadInput;
use crate::inspect::live;

/// How long a replay waits for its keys' subscribers to be known before it starts.
const SUBSCRIBER_WAIT: Duration = Duration::from_secs(2);

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    pub file: PathBuf,
    /// Time scale: 2 = twice as fast, 0 = as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Start again at the end, until Ctrl-C.
    #[arg(long = "loop")]
    pub looping: bool,
    /// Only these keys: short names (pose, wheels, ...), topics (state/pose, any robot) or key
    /// expressions (omni/robot/**).
    #[arg(long, num_args = 1.., value_name = "KEY")]
    pub keys: Vec<String>,
    /// Publish under this robot name instead of the recorded one (omni/<robot>/...). Refused
    /// if that robot's motor bridge or simulator is alive, unless --yes.
    #[arg(long, value_parser = parse_robot)]
    pub robot: Option<RobotName>,
    /// Replay the recorded commands too (cmd/**: twists, e-stops, e-stop releases); without
    /// it they are skipped.
    #[arg(long)]
    pub include_commands: bool,
    /// Replay into a --robot whose motor bridge or simulator is alive.
    #[arg(long)]
    pub yes: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn parse_robot(s: &str) -> Result<RobotName, String> {
    RobotName::new(s).map_err(|e| e.to_string())
}

/// `--keys` as key expressions: relative ones match any robot.
pub fn key_filters(args: &[String]) -> Result<Vec<KeyExpr<'static>>, BadInput> {
    args.iter()
        .map(|a| {
            live::key_expr(a, RobotScope::Any).map_err(|e| BadInput(format!("--keys {}", e.0)))
        })
        .collect()
}

/// Whether a recorded key is selected by `filters` (none = all).
pub fn selected(filters: &[KeyExpr<'_>], key: &str) -> bool {
    filters.is_empty()
        || KeyExpr::try_from(key).is_ok_and(|k| filters.iter().any(|f| f.intersects(&k)))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.speed.is_finite() && args.speed >= 0.0) {
        return Err(BadInput(format!(
            "--speed {}: must be 0 (as fast as possible) or positive",
            args.speed
        ))
        .into());
    }
    let filters = key_filters(&args.keys)?;
    let keep = |key: &str| selected(&filters, key);
    let selection = Selection {
        keep: &keep,
        robot: args.robot.as_ref(),
        include_commands: args.include_commands,
    };
    let mut reader = crate::bag::open(&args.file)?;
    let plan = survey(reader.by_ref(), &selection);
    if let Some(why) = reader.truncated() {
        eprintln!(
            "{}: the recording ends early ({why}); replaying what is there",
            args.file.display()
        );
    }
    for why in &plan.skipped_why {
        eprintln!("skipping {why}");
    }
    if plan.skipped > plan.skipped_why.len() as u64 {
        eprintln!("... and {} more skipped", plan.skipped - plan.skipped_why.len() as u64);
    }
    for (key, n) in &plan.commands_skipped {
        eprintln!("skipped {n} commands on {key} (--include-commands replays them)");
    }
    if plan.messages == 0 {
        return Err(BadInput(format!(
            "{}: nothing to replay (no messages match)",
            args.file.display()
        ))
        .into());
    }
    omni_runtime::block_on(replay(&args, &plan, &selection))?
}

async fn replay(args: &Args, plan: &Survey, selection: &Selection<'_>) -> anyhow::Result<()> {
    let session = live::open_session(&args.zenoh).await?;
    if let Some(robot) = &args.robot
        && !args.yes
    {
        refuse_a_live_robot(&session, robot).await?;
    }
    let mut publishers = HashMap::new();
    for (key, encoding) in &plan.publishers {
        let qos = Qos {
            // Lossless on the wire whatever the key (commands too, when they are replayed).
            congestion_control: CongestionControl::Block,
            // Timed replays keep their timing; a fast one batches.
            express: args.speed > 0.0,
            ..Qos::of_key(key)
        };
        let p =
            RawPublisher::declare(&session, key, Encoding::from(encoding.as_str()), qos).await?;
        publishers.insert((key.clone(), encoding.clone()), p);
    }
    // A fresh session does not know its subscribers yet and a put before it does goes nowhere:
    // a fast replay would lose its first samples. Wait, bounded, for every key's subscriber.
    let deadline = tokio::time::Instant::now() + SUBSCRIBER_WAIT;
    for p in publishers.values() {
        p.wait_for_subscriber(deadline.saturating_duration_since(tokio::time::Instant::now()))
            .await;
    }
    let progress = std::io::stderr().is_terminal();
    eprintln!(
        "replaying {} messages ({:.1} s recorded) from {}{}",
        plan.messages,
        plan.duration_s,
        args.file.display(),
        if args.speed > 0.0 {
            format!(" at {}x", args.speed)
        } else {
            " as fast as possible".into()
        }
    );
    let signal = omni_runtime::shutdown_signal();
    tokio::pin!(signal);
    let mut published = 0u64;
    'outer: loop {
        // Each round streams the file again: one chunk in memory at a time.
        let reader = crate::bag::open(&args.file)?;
        let start = tokio::time::Instant::now();
        let mut last_progress = start;
        for item in items(reader, selection, plan.t0_ns, args.speed) {
            let due = start + Duration::from_secs_f64(item.at_s);
            if due > tokio::time::Instant::now() {
                tokio::select! {
                    _ = &mut signal => break 'outer,
                    _ = tokio::time::sleep_until(due) => {}
                }
            }
            let Some(p) = publishers.get(&(item.key.clone(), item.encoding.clone())) else {
                continue;
            };
            p.put(item.payload).await?;
            published += 1;
            if progress && last_progress.elapsed() >= Duration::from_millis(250) {
                last_progress = tokio::time::Instant::now();
                eprint!(
                    "\rreplayed {published} messages, {:.1} s   ",
                    start.elapsed().as_secs_f64()
                );
                let _ = std::io::stderr().flush();
            }
        }
        if !args.looping {
            break;
        }
    }
    if progress {
        eprintln!();
    }
    drop(publishers);
    // Closing drains the transmit queue: every message put above goes out.
    let _ = session.close().await;
    eprintln!("replayed {published} messages");
    Ok(())
}

/// The nodes whose liveliness means a robot (or its simulator) obeys what it is sent.
const DRIVERS: [&str; 2] = ["motor-bridge", "simulator"];

/// An error naming the live driver of `robot`, if it has one.
async fn refuse_a_live_robot(session: &zenoh::Session, robot: &RobotName) -> anyhow::Result<()> {
    let alive = omni_runtime::liveliness::alive(session, robot).await?;
    if let Some(driver) = DRIVERS.iter().find(|d| alive.contains(**d)) {
        return Err(BadInput(format!(
            "--robot {robot}: its {driver} is alive (omni/{robot}/alive/{driver}); a replay into \
             it feeds a live robot recorded data. Add --yes to replay anyway"
        ))
        .into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_filters_match_any_robot() {
        let f = key_filters(&["twist".into()]).unwrap();
        // Twists are per source (`cmd/twist/<source>`): the alias names every source.
        assert!(selected(&f, "omni/a/cmd/twist/teleop") && selected(&f, "omni/b/cmd/twist/x"));
        assert!(!selected(&f, "omni/a/other"));
        assert!(selected(&[], "omni/a/other"));
        let f = key_filters(&["state/*".into(), "/demo/x".into()]).unwrap();
        assert!(selected(&f, "omni/r/state/pose") && selected(&f, "demo/x"));
        let err = key_filters(&["poze".into()]).unwrap_err().0;
        assert!(err.contains("--keys") && err.contains("poze"), "{err}");
    }
}
