//! `omni replay FILE.mcap`: re-publishes a recording with its recorded timing (scaled by
//! `--speed`), JSON re-encoded into the exact omni payloads, raw samples as they came.
//!
//! `--speed 0` publishes as fast as Zenoh takes it. Publishers block rather than drop when the
//! link is congested, at any speed, so a replay is lossless on the wire (a subscriber that
//! keeps only a bounded queue may still drop on its side).

use std::collections::HashMap;
use std::io::{IsTerminal as _, Write as _};
use std::path::PathBuf;
use std::time::Duration;

use omni_protocol::RobotName;
use omni_runtime::ZenohArgs;
use zenoh::key_expr::KeyExpr;
use zenoh::qos::CongestionControl;

use crate::BadInput;
use crate::bag::mcap_io::{self, Recording};
use crate::inspect::live::ALIASES;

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
    /// Publish under this robot name instead of the recorded one (omni/<robot>/...).
    #[arg(long, value_parser = parse_robot)]
    pub robot: Option<RobotName>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn parse_robot(s: &str) -> Result<RobotName, String> {
    RobotName::new(s).map_err(|e| e.to_string())
}

/// One sample to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayItem {
    /// When to publish it, seconds after the start of the replay (already scaled).
    pub at_s: f64,
    pub key: String,
    pub encoding: String,
    pub payload: Vec<u8>,
}

/// What a recording becomes on the wire.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayPlan {
    pub items: Vec<ReplayItem>,
    /// Messages left out because they could not be turned back into a payload, with why.
    pub skipped: Vec<String>,
    /// Recorded duration, seconds (unscaled).
    pub duration_s: f64,
}

/// `--keys` as key expressions: relative ones match any robot.
pub fn key_filters(args: &[String]) -> Result<Vec<KeyExpr<'static>>, BadInput> {
    args.iter()
        .map(|a| {
            let a = a.trim();
            let expr = if a.starts_with("omni/") {
                a.to_owned()
            } else if let Some(abs) = a.strip_prefix('/') {
                abs.to_owned()
            } else if let Some((_, t)) = ALIASES.iter().find(|(n, _)| *n == a) {
                format!("omni/*/{t}")
            } else {
                format!("omni/*/{a}")
            };
            KeyExpr::try_from(expr.clone()).map_err(|e| {
                BadInput(format!("--keys {a:?} -> {expr:?}: not a key expression: {e}"))
            })
        })
        .collect()
}

/// `omni/<recorded>/rest` -> `omni/<robot>/rest`; other keys unchanged.
pub fn remap_key(key: &str, robot: Option<&RobotName>) -> String {
    match (robot, key.strip_prefix("omni/").and_then(|r| r.split_once('/'))) {
        (Some(robot), Some((_, rest))) => format!("omni/{robot}/{rest}"),
        _ => key.to_owned(),
    }
}

/// The samples to publish, in recorded (receive) order, at `speed`.
pub fn plan(
    rec: &Recording,
    filters: &[KeyExpr<'_>],
    robot: Option<&RobotName>,
    speed: f64,
) -> ReplayPlan {
    let mut messages: Vec<&mcap_io::RecordedMessage> = rec
        .messages
        .iter()
        .filter(|m| {
            filters.is_empty()
                || KeyExpr::try_from(m.key.as_str())
                    .is_ok_and(|k| filters.iter().any(|f| f.intersects(&k)))
        })
        .collect();
    messages.sort_by_key(|m| m.log_time_ns);
    let t0 = messages.first().map_or(0, |m| m.log_time_ns);
    let t1 = messages.last().map_or(0, |m| m.log_time_ns);
    let mut out = ReplayPlan { duration_s: (t1 - t0) as f64 * 1e-9, ..Default::default() };
    for m in messages {
        match rec.wire(m) {
            Ok((payload, encoding)) => {
                let recorded_s = (m.log_time_ns - t0) as f64 * 1e-9;
                out.items.push(ReplayItem {
                    at_s: if speed > 0.0 { recorded_s / speed } else { 0.0 },
                    key: remap_key(&m.key, robot),
                    encoding,
                    payload,
                });
            }
            Err(why) => out.skipped.push(format!("{} at {} ns: {why}", m.key, m.log_time_ns)),
        }
    }
    out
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
    let rec = mcap_io::read_file(&args.file)?;
    if let Some(why) = &rec.truncated {
        eprintln!(
            "{}: the recording ends early ({why}); replaying what is there",
            args.file.display()
        );
    }
    let plan = plan(&rec, &filters, args.robot.as_ref(), args.speed);
    for why in plan.skipped.iter().take(5) {
        eprintln!("skipping {why}");
    }
    if plan.skipped.len() > 5 {
        eprintln!("... and {} more skipped", plan.skipped.len() - 5);
    }
    if plan.items.is_empty() {
        return Err(BadInput(format!(
            "{}: nothing to replay (no messages match)",
            args.file.display()
        ))
        .into());
    }
    omni_runtime::block_on(replay(args, plan))?
}

async fn replay(args: Args, plan: ReplayPlan) -> anyhow::Result<()> {
    let session = crate::inspect::live::open_session(&args.zenoh).await?;
    let mut publishers = HashMap::new();
    for item in &plan.items {
        let id = (item.key.clone(), item.encoding.clone());
        if publishers.contains_key(&id) {
            continue;
        }
        let p = session
            .declare_publisher(item.key.clone())
            .encoding(zenoh::bytes::Encoding::from(item.encoding.as_str()))
            .congestion_control(CongestionControl::Block)
            // Timed replays keep their timing; a fast one batches.
            .express(args.speed > 0.0)
            .await
            .map_err(|e| anyhow::anyhow!("cannot declare a publisher on {}: {e}", item.key))?;
        publishers.insert(id, p);
    }
    let progress = std::io::stderr().is_terminal();
    eprintln!(
        "replaying {} messages ({:.1} s recorded) from {}{}",
        plan.items.len(),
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
        let start = tokio::time::Instant::now();
        let mut last_progress = start;
        for item in &plan.items {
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
            p.put(item.payload.clone())
                .await
                .map_err(|e| anyhow::anyhow!("cannot publish on {}: {e}", item.key))?;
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

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use omni_protocol::codec::Message as _;
    use omni_protocol::{Header, Twist2, TwistCmd};

    use super::*;
    use crate::bag::mcap_io::McapWriter;

    fn recording() -> Recording {
        let mut w = McapWriter::new(Cursor::new(Vec::new())).unwrap();
        for i in 0..4u64 {
            let m = TwistCmd {
                header: Header::new(i, i),
                twist: Twist2::new(0.1 * i as f64, 0.0, 0.0),
            };
            w.write_sample(
                "omni/a/cmd/twist",
                TwistCmd::ENCODING,
                &omni_protocol::encode(&m),
                1_000_000_000 + i * 500_000_000,
            )
            .unwrap();
        }
        w.write_sample("omni/a/other", "text/plain", b"x", 1_250_000_000).unwrap();
        mcap_io::read_bytes(&w.finish().unwrap().into_inner()).unwrap()
    }

    #[test]
    fn plans_keep_timing_payloads_and_remap_robots() {
        let rec = recording();
        let robot = RobotName::new("b").unwrap();
        let p = plan(&rec, &[], Some(&robot), 2.0);
        assert_eq!(p.items.len(), 5);
        assert!((p.duration_s - 1.5).abs() < 1e-9);
        let times: Vec<f64> = p.items.iter().map(|i| i.at_s).collect();
        assert_eq!(times, vec![0.0, 0.125, 0.25, 0.5, 0.75]);
        assert_eq!(p.items[0].key, "omni/b/cmd/twist");
        assert_eq!(p.items[1].key, "omni/b/other");
        assert_eq!(p.items[1].payload, b"x");
        let m = TwistCmd { header: Header::new(3, 3), twist: Twist2::new(0.1 * 3.0, 0.0, 0.0) };
        assert_eq!(p.items[4].payload, omni_protocol::encode(&m));
        assert_eq!(p.items[4].encoding, TwistCmd::ENCODING);

        let fast = plan(&rec, &key_filters(&["twist".into()]).unwrap(), None, 0.0);
        assert_eq!(fast.items.len(), 4);
        assert!(fast.items.iter().all(|i| i.at_s == 0.0 && i.key == "omni/a/cmd/twist"));
    }

    #[test]
    fn remapping() {
        let r = RobotName::new("new").unwrap();
        assert_eq!(remap_key("omni/old/state/pose", Some(&r)), "omni/new/state/pose");
        assert_eq!(remap_key("other/key", Some(&r)), "other/key");
        assert_eq!(remap_key("omni/old/state/pose", None), "omni/old/state/pose");
    }
}
