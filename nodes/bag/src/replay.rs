//! `omni replay`'s pure part: which messages, under which keys, when, and with which payload.
//! Two streaming passes over a recording: [`survey`] (what will be published, so errors show
//! before a session opens and publishers are declared up front) then [`items`].
//!
//! Commands (`omni/<robot>/cmd/**`: twists, e-stops and their releases) are left out unless
//! asked for ([`Selection::include_commands`]): a replay must not drive a robot by accident.
//! The survey counts what it left out, per key, so the command line can say so.

use std::collections::{BTreeMap, BTreeSet};

use omni_protocol::RobotName;

use crate::reader::RecordedMessage;

/// One sample to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayItem {
    /// When to publish it, seconds after the start of the replay (already scaled).
    pub at_s: f64,
    pub key: String,
    pub encoding: String,
    pub payload: Vec<u8>,
}

/// What to replay, and how.
pub struct Selection<'a> {
    /// Keeps a message by its recorded key (the CLI matches Zenoh key expressions).
    pub keep: &'a dyn Fn(&str) -> bool,
    /// Publish under this robot instead of the recorded one.
    pub robot: Option<&'a RobotName>,
    /// Replay commands (`cmd/**`) too.
    pub include_commands: bool,
}

/// Whether a recorded key is a command to a robot: `omni/<robot>/cmd/**`.
pub fn is_command(key: &str) -> bool {
    key.strip_prefix("omni/")
        .and_then(|rest| rest.split_once('/'))
        .is_some_and(|(_, topic)| topic == "cmd" || topic.starts_with("cmd/"))
}

impl Selection<'_> {
    /// A command left out because commands were not asked for (after `keep`).
    fn skips_command(&self, key: &str) -> bool {
        !self.include_commands && (self.keep)(key) && is_command(key)
    }

    /// `None` for a message not selected; the item (at time 0) or why it cannot be replayed.
    fn item(&self, m: &RecordedMessage) -> Option<Result<ReplayItem, String>> {
        if !(self.keep)(m.key()) || self.skips_command(m.key()) {
            return None;
        }
        let key = remap_key(m.key(), self.robot);
        Some(m.wire().map(|(payload, encoding)| ReplayItem { at_s: 0.0, key, encoding, payload }))
    }
}

/// The skipped messages a survey keeps the reasons of; the rest are only counted.
pub const SKIPPED_KEPT: usize = 5;

/// What a replay will publish, from a first pass over the recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Survey {
    /// Messages that will be published.
    pub messages: u64,
    /// Log time of the first of them, ns: replay time 0.
    pub t0_ns: u64,
    /// Recorded duration, seconds (unscaled).
    pub duration_s: f64,
    /// (key, encoding) of every publisher needed, keys already remapped.
    pub publishers: BTreeSet<(String, String)>,
    /// Messages left out because they could not be turned back into a payload.
    pub skipped: u64,
    /// Why, for the first [`SKIPPED_KEPT`] of them.
    pub skipped_why: Vec<String>,
    /// Commands left out (no [`Selection::include_commands`]): count per recorded key.
    pub commands_skipped: BTreeMap<String, u64>,
}

/// The first pass: counts, time span and publishers of what `selection` keeps.
pub fn survey(messages: impl Iterator<Item = RecordedMessage>, selection: &Selection) -> Survey {
    let mut out = Survey::default();
    let (mut t0, mut t1) = (u64::MAX, 0);
    for m in messages {
        if selection.skips_command(m.key()) {
            *out.commands_skipped.entry(m.key().to_owned()).or_default() += 1;
            continue;
        }
        match selection.item(&m) {
            None => {}
            Some(Ok(ReplayItem { key, encoding, .. })) => {
                out.messages += 1;
                t0 = t0.min(m.log_time_ns);
                t1 = t1.max(m.log_time_ns);
                out.publishers.insert((key, encoding));
            }
            Some(Err(why)) => {
                out.skipped += 1;
                if out.skipped_why.len() < SKIPPED_KEPT {
                    out.skipped_why.push(format!("{} at {} ns: {why}", m.key(), m.log_time_ns));
                }
            }
        }
    }
    if out.messages > 0 {
        out.t0_ns = t0;
        out.duration_s = (t1 - t0) as f64 * 1e-9;
    }
    out
}

/// The second pass: the samples to publish, in the reader's order, timed from `t0_ns` at
/// `speed` (0 = all at once).
pub fn items<'a>(
    messages: impl Iterator<Item = RecordedMessage> + 'a,
    selection: &'a Selection<'a>,
    t0_ns: u64,
    speed: f64,
) -> impl Iterator<Item = ReplayItem> + 'a {
    messages.filter_map(move |m| {
        let item = selection.item(&m)?.ok()?;
        Some(ReplayItem { at_s: replay_time_s(m.log_time_ns, t0_ns, speed), ..item })
    })
}

/// When a message logged at `log_time_ns` is published, seconds after the start.
pub fn replay_time_s(log_time_ns: u64, t0_ns: u64, speed: f64) -> f64 {
    let recorded_s = log_time_ns.saturating_sub(t0_ns) as f64 * 1e-9;
    if speed > 0.0 { recorded_s / speed } else { 0.0 }
}

/// `omni/<recorded>/rest` -> `omni/<robot>/rest`; other keys unchanged.
pub fn remap_key(key: &str, robot: Option<&RobotName>) -> String {
    match (robot, key.strip_prefix("omni/").and_then(|r| r.split_once('/'))) {
        (Some(robot), Some((_, rest))) => format!("omni/{robot}/{rest}"),
        _ => key.to_owned(),
    }
}
