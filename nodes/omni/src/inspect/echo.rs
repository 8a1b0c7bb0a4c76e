//! `omni echo KEY`: every sample on a key (or key expression), decoded by its encoding.
//!
//! One line per sample: human-readable by default, JSON lines with `--json` (`key`,
//! `received_ns`, `type`, then the fields of the Rust type). A sample that is not an omni type
//! or does not decode prints as hex with the reason, and echo goes on.

use std::io::Write as _;

use anyhow::Context as _;
use omni_runtime::CommonArgs;

use crate::inspect::live::{self, RawSample};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to print: a short name (pose, wheels, twist, goal, status, estop, truth,
    /// wheel_duty), a topic (state/pose) or a key expression (omni/robot/**).
    pub key: String,
    /// JSON lines instead of text.
    #[arg(long)]
    pub json: bool,
    /// Exit after this many samples.
    #[arg(short = 'n', long, value_name = "N")]
    pub count: Option<u64>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// The line echo prints for one sample.
pub fn format_sample(sample: &RawSample, json: bool) -> String {
    // A camera frame: its header, not hundreds of kilobytes of pixels.
    if sample.encoding == omni_protocol::IMAGE_ENCODING {
        return match (omni_protocol::ImageFrame::decode(&sample.payload), json) {
            (Ok(f), false) => format!(
                "{}  Image  seq={} stamp_ns={} capture_stamp_ns={} {} x {} px {} ({} bytes of pixels)",
                sample.key,
                f.header.seq,
                f.header.stamp_ns,
                f.capture_stamp_ns,
                f.width_px,
                f.height_px,
                f.format.name(),
                f.pixels.len()
            ),
            (Ok(f), true) => serde_json::json!({
                "key": sample.key,
                "received_ns": sample.received_ns,
                "type": "omni.Image",
                "header": { "seq": f.header.seq, "stamp_ns": f.header.stamp_ns },
                "capture_stamp_ns": f.capture_stamp_ns,
                "width_px": f.width_px,
                "height_px": f.height_px,
                "format": f.format.name(),
            })
            .to_string(),
            (Err(e), true) => live::json_undecodable(sample, &e.to_string()),
            (Err(e), false) => {
                format!("{}  undecodable ({e}); {} bytes", sample.key, sample.payload.len())
            }
        };
    }
    match (sample.decode(), json) {
        (Ok(msg), true) => live::json_line(&sample.key, sample.received_ns, &msg),
        (Ok(msg), false) => {
            format!("{}  {}  {}", sample.key, live::short_type(msg.type_name()), live::human(&msg))
        }
        (Err(reason), true) => live::json_undecodable(sample, &reason),
        (Err(reason), false) => format!(
            "{}  undecodable ({reason}); {} bytes, encoding {:?}: {}",
            sample.key,
            sample.payload.len(),
            sample.encoding,
            live::hex(&sample.payload, 64)
        ),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let key = live::resolve_key(&args.key, &args.common.robot)?;
    omni_runtime::block_on(echo(args, key))?
}

async fn echo(args: Args, key: String) -> anyhow::Result<()> {
    let session = live::open_session(&args.common.zenoh).await?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let subscriber = omni_runtime::Subscription::raw(&session, &key, move |sample| {
        let _ = tx.send(RawSample::from_runtime(&sample));
    })
    .await?;
    if args.count == Some(0) {
        return Ok(());
    }
    let mut printed = 0u64;
    let stdout = std::io::stdout();
    let signal = omni_runtime::shutdown_signal();
    tokio::pin!(signal);
    loop {
        tokio::select! {
            _ = &mut signal => break,
            sample = rx.recv() => {
                let Some(sample) = sample else { break };
                let line = format_sample(&sample, args.json);
                let mut out = stdout.lock();
                // A closed pipe (`omni echo pose | head`) ends echo quietly.
                if writeln!(out, "{line}").and_then(|()| out.flush()).is_err() {
                    break;
                }
                printed += 1;
                if args.count.is_some_and(|n| printed >= n) {
                    break;
                }
            }
        }
    }
    drop(subscriber);
    session.close().await.map_err(|e| anyhow::anyhow!("{e}")).context("closing the session")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use omni_protocol::codec::Message as _;
    use omni_protocol::{Header, Pose2, PoseEstimate, Twist2};

    use super::*;

    #[test]
    fn a_frame_prints_its_header_not_its_pixels() {
        let frame = omni_protocol::ImageFrame {
            header: omni_protocol::Header::new(4, 20),
            capture_stamp_ns: 10,
            width_px: 8,
            height_px: 2,
            format: omni_protocol::PixelFormat::Gray8,
            pixels: vec![7; 16],
        };
        let s = sample(omni_protocol::IMAGE_ENCODING, frame.encode());
        let line = format_sample(&s, false);
        assert!(
            line.ends_with(
                "Image  seq=4 stamp_ns=20 capture_stamp_ns=10 8 x 2 px gray8 (16 bytes of pixels)"
            ),
            "{line}"
        );
        let v: serde_json::Value = serde_json::from_str(&format_sample(&s, true)).unwrap();
        assert_eq!((v["type"].as_str(), v["width_px"].as_u64()), (Some("omni.Image"), Some(8)));
        let bad = sample(omni_protocol::IMAGE_ENCODING, vec![1, 2, 3]);
        assert!(format_sample(&bad, false).contains("3 bytes is shorter than the 40-byte header"));
    }

    fn sample(encoding: &str, payload: Vec<u8>) -> RawSample {
        RawSample {
            key: "omni/r/state/pose".into(),
            encoding: encoding.into(),
            payload,
            received_ns: 11,
        }
    }

    #[test]
    fn decoded_and_undecodable_lines() {
        let p = PoseEstimate {
            header: Header::new(4, 5),
            pose: Pose2::new(1.0, 2.0, 0.5),
            twist: Twist2::ZERO,
            gaps: 0,
            last_gap_s: 0.0,
            covariance: [0.0; 6],
            through: None,
        };
        let good = sample(PoseEstimate::ENCODING, omni_protocol::encode(&p));
        let line = format_sample(&good, true);
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["key"], "omni/r/state/pose");
        assert_eq!(v["received_ns"], 11);
        assert_eq!(v["pose"]["theta"], 0.5);
        assert_eq!(v["header"]["seq"], 4);
        let text = format_sample(&good, false);
        assert!(text.contains("PoseEstimate") && text.contains("x=1.0000"), "{text}");

        let bad = sample(PoseEstimate::ENCODING, vec![1, 2, 3]);
        let v: serde_json::Value = serde_json::from_str(&format_sample(&bad, true)).unwrap();
        assert_eq!(v["hex"], "010203");
        assert!(v["error"].as_str().unwrap().contains("PoseEstimate"), "{v}");
        let other = sample("text/plain", b"hi".to_vec());
        let text = format_sample(&other, false);
        assert!(text.contains("undecodable") && text.contains("6869"), "{text}");
    }
}
