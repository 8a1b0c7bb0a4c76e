//! `omni info`'s summary of a recording: channels, types, counts, duration and rates, built
//! one message at a time.

use std::collections::BTreeMap;

use crate::JSON_ENCODING;
use crate::reader::RecordedMessage;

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

/// Builds a [`Summary`] from messages pushed one at a time: memory per channel, not per
/// message.
#[derive(Debug, Default)]
pub struct Summarizer {
    by_channel: BTreeMap<u16, ChannelSummary>,
    messages: u64,
}

impl Summarizer {
    pub fn push(&mut self, m: &RecordedMessage) {
        let info = &m.channel;
        let c = self.by_channel.entry(info.id).or_insert_with(|| ChannelSummary {
            key: info.key.clone(),
            type_name: info
                .schema_name
                .clone()
                .or_else(|| info.zenoh_encoding.clone())
                .unwrap_or_else(|| "?".into()),
            message_encoding: info.message_encoding.clone(),
            messages: 0,
            undecodable: 0,
            first_ns: m.log_time_ns,
            last_ns: m.log_time_ns,
        });
        c.messages += 1;
        c.undecodable += u64::from(m.decoded.is_err() && c.message_encoding == JSON_ENCODING);
        c.first_ns = c.first_ns.min(m.log_time_ns);
        c.last_ns = c.last_ns.max(m.log_time_ns);
        self.messages += 1;
    }

    /// The summary; `truncated` is why the read stopped early, if it did.
    pub fn finish(self, truncated: Option<String>) -> Summary {
        let mut channels: Vec<ChannelSummary> = self.by_channel.into_values().collect();
        channels.sort_by(|a, b| a.key.cmp(&b.key).then(a.type_name.cmp(&b.type_name)));
        Summary {
            messages: self.messages,
            start_ns: channels.iter().map(|c| c.first_ns).min().unwrap_or(0),
            end_ns: channels.iter().map(|c| c.last_ns).max().unwrap_or(0),
            channels,
            truncated,
        }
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
