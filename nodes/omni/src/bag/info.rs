//! `omni info FILE.mcap`: channels, types, counts, duration and rates of a recording.

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::bag::mcap_io::{self, Recording};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    pub file: PathBuf,
}

/// One channel's line in the summary.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelSummary {
    pub key: String,
    /// The omni type (schema name), or the Zenoh encoding of a raw channel.
    pub type_name: String,
    /// `json` or raw.
    pub message_encoding: String,
    pub messages: u64,
    pub undecodable: u64,
    pub first_ns: u64,
    pub last_ns: u64,
}

impl ChannelSummary {
    /// Messages per second between this channel's first and last message.
    pub fn rate_hz(&self) -> Option<f64> {
        let span_s = (self.last_ns - self.first_ns) as f64 * 1e-9;
        (self.messages >= 2 && span_s > 0.0).then(|| (self.messages - 1) as f64 / span_s)
    }
}

/// A recording, summarised.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Summary {
    pub messages: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub channels: Vec<ChannelSummary>,
    pub truncated: Option<String>,
}

impl Summary {
    pub fn duration_s(&self) -> f64 {
        (self.end_ns - self.start_ns) as f64 * 1e-9
    }
}

pub fn summarize(rec: &Recording) -> Summary {
    let mut by_channel: BTreeMap<u16, ChannelSummary> = BTreeMap::new();
    for m in &rec.messages {
        let c = by_channel.entry(m.channel_id).or_insert_with(|| {
            let info = rec.channel(m.channel_id);
            ChannelSummary {
                key: m.key.clone(),
                type_name: info
                    .and_then(|c| c.schema_name.clone().or_else(|| c.zenoh_encoding.clone()))
                    .unwrap_or_else(|| "?".into()),
                message_encoding: info.map_or_else(|| "?".into(), |c| c.message_encoding.clone()),
                messages: 0,
                undecodable: 0,
                first_ns: m.log_time_ns,
                last_ns: m.log_time_ns,
            }
        });
        c.messages += 1;
        c.undecodable +=
            u64::from(m.decoded.is_err() && c.message_encoding == mcap_io::JSON_ENCODING);
        c.first_ns = c.first_ns.min(m.log_time_ns);
        c.last_ns = c.last_ns.max(m.log_time_ns);
    }
    let mut channels: Vec<ChannelSummary> = by_channel.into_values().collect();
    channels.sort_by(|a, b| a.key.cmp(&b.key).then(a.type_name.cmp(&b.type_name)));
    Summary {
        messages: rec.messages.len() as u64,
        start_ns: channels.iter().map(|c| c.first_ns).min().unwrap_or(0),
        end_ns: channels.iter().map(|c| c.last_ns).max().unwrap_or(0),
        channels,
        truncated: rec.truncated.clone(),
    }
}

/// The text `omni info` prints.
pub fn format_summary(file: &str, size_bytes: u64, s: &Summary) -> String {
    let mut out = String::new();
    out.push_str(&format!("file:      {file} ({size_bytes} bytes)\n"));
    match &s.truncated {
        None => out.push_str("state:     complete\n"),
        Some(why) => out
            .push_str(&format!("state:     cut short, read up to the last whole chunk ({why})\n")),
    }
    out.push_str(&format!("messages:  {}\n", s.messages));
    out.push_str(&format!(
        "duration:  {:.3} s (log time {} .. {} ns)\n",
        s.duration_s(),
        s.start_ns,
        s.end_ns
    ));
    out.push_str(&format!("channels:  {}\n", s.channels.len()));
    if s.channels.is_empty() {
        return out;
    }
    let kw = s.channels.iter().map(|c| c.key.len()).max().unwrap_or(3).max(3);
    let tw = s.channels.iter().map(|c| c.type_name.len()).max().unwrap_or(4).max(4);
    let ew = s.channels.iter().map(|c| c.message_encoding.len()).max().unwrap_or(8).max(8);
    out.push_str(&format!(
        "\n{:kw$}  {:tw$}  {:ew$}  {:>9}  {:>9}\n",
        "KEY", "TYPE", "ENCODING", "MESSAGES", "RATE (Hz)"
    ));
    for c in &s.channels {
        let rate = c.rate_hz().map_or_else(|| "-".into(), |r| format!("{r:.2}"));
        let bad = if c.undecodable > 0 {
            format!("  ({} undecodable)", c.undecodable)
        } else {
            String::new()
        };
        out.push_str(&format!(
            "{:kw$}  {:tw$}  {:ew$}  {:>9}  {rate:>9}{bad}\n",
            c.key, c.type_name, c.message_encoding, c.messages
        ));
    }
    out
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let rec = mcap_io::read_file(&args.file)?;
    let size = std::fs::metadata(&args.file).map(|m| m.len()).unwrap_or(0);
    print!("{}", format_summary(&args.file.display().to_string(), size, &summarize(&rec)));
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use omni_protocol::codec::Message as _;
    use omni_protocol::{Header, Twist2, TwistCmd};

    use super::*;
    use crate::bag::mcap_io::McapWriter;

    #[test]
    fn counts_durations_rates() {
        let mut w = McapWriter::new(Cursor::new(Vec::new())).unwrap();
        for i in 0..11u64 {
            let m = TwistCmd { header: Header::new(i, i), twist: Twist2::ZERO };
            w.write_sample(
                "omni/a/cmd/twist",
                TwistCmd::ENCODING,
                &omni_protocol::encode(&m),
                i * 100_000_000,
            )
            .unwrap();
        }
        w.write_sample("omni/a/x", "text/plain", b"x", 2_000_000_000).unwrap();
        let rec = mcap_io::read_bytes(&w.finish().unwrap().into_inner()).unwrap();
        let s = summarize(&rec);
        assert_eq!(s.messages, 12);
        assert!((s.duration_s() - 2.0).abs() < 1e-9);
        assert_eq!(s.channels.len(), 2);
        let twist = &s.channels[0];
        assert_eq!((twist.type_name.as_str(), twist.messages), ("omni.TwistCmd", 11));
        assert!((twist.rate_hz().unwrap() - 10.0).abs() < 1e-9);
        assert_eq!(s.channels[1].type_name, "text/plain");
        let text = format_summary("f.mcap", 123, &s);
        assert!(
            text.contains("complete") && text.contains("omni.TwistCmd") && text.contains("10.00"),
            "{text}"
        );
    }
}
