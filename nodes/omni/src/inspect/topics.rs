//! `omni topics`: the live nodes (liveliness tokens `omni/<robot>/alive/<node>`) and the keys
//! seen during a short window, each with its message type, rate and publisher count.
//!
//! Publishers are told apart by their header sequence numbers (each publisher counts on its
//! own, see [`SeqStreams`]), so the count is known for omni types only.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use omni_runtime::CommonArgs;

use crate::inspect::live::{RawSample, SeqStreams, open_session, short_type};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Every robot, not only --robot.
    #[arg(long)]
    pub all: bool,
    /// How long to listen for keys, seconds (the unit of `omni hz --window`).
    #[arg(short, long, default_value_t = 1.0, value_name = "S")]
    pub window: f64,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// What was seen on one key during the window.
#[derive(Debug, Clone, Default)]
pub struct KeySeen {
    /// Message type names (or the Zenoh encoding of non-omni samples).
    pub types: BTreeSet<String>,
    pub samples: u64,
    first_s: Option<f64>,
    last_s: f64,
    seqs: SeqStreams,
    undecodable: u64,
}

impl KeySeen {
    /// Adds one sample that arrived at `t_s` (monotonic seconds).
    pub fn push(&mut self, t_s: f64, sample: &RawSample) {
        self.samples += 1;
        self.first_s.get_or_insert(t_s);
        self.last_s = t_s;
        match sample.decode() {
            Ok(msg) => {
                self.types.insert(msg.type_name().to_owned());
                self.seqs.push(msg.header().seq);
            }
            Err(_) => {
                self.undecodable += 1;
                self.types.insert(sample.encoding.clone());
            }
        }
    }

    /// Samples per second over the span they arrived in; `None` for fewer than 2.
    pub fn rate_hz(&self) -> Option<f64> {
        let span = self.last_s - self.first_s?;
        (self.samples >= 2 && span > 0.0).then(|| (self.samples - 1) as f64 / span)
    }

    /// Publishers, when the samples are omni types.
    pub fn publishers(&self) -> Option<usize> {
        (self.seqs.publishers() > 0).then(|| self.seqs.publishers())
    }
}

/// The table `omni topics` prints.
pub fn format_report(
    nodes: &BTreeMap<String, BTreeSet<String>>,
    keys: &BTreeMap<String, KeySeen>,
    window_s: f64,
) -> String {
    let mut out = String::new();
    if nodes.is_empty() {
        out.push_str("no live nodes\n");
    }
    for (robot, names) in nodes {
        out.push_str(&format!(
            "robot {robot}: {} node{} alive: {}\n",
            names.len(),
            if names.len() == 1 { "" } else { "s" },
            names.iter().cloned().collect::<Vec<_>>().join(", ")
        ));
    }
    if keys.is_empty() {
        out.push_str(&format!("no samples in {window_s:.1} s\n"));
        return out;
    }
    let width = keys.keys().map(String::len).max().unwrap_or(3).max(3);
    let types: BTreeMap<&String, String> = keys
        .iter()
        .map(|(k, s)| {
            (k, s.types.iter().map(|t| short_type(t).to_owned()).collect::<Vec<_>>().join("|"))
        })
        .collect();
    let twidth = types.values().map(String::len).max().unwrap_or(4).max(4);
    out.push_str(&format!(
        "\n{:width$}  {:twidth$}  {:>9}  {:>10}\n",
        "KEY", "TYPE", "RATE (Hz)", "PUBLISHERS"
    ));
    for (key, seen) in keys {
        let rate = seen.rate_hz().map_or_else(|| "-".to_owned(), |r| format!("{r:.1}"));
        let pubs = seen.publishers().map_or_else(|| "?".to_owned(), |p| p.to_string());
        let bad = if seen.undecodable > 0 {
            format!("  ({} undecodable)", seen.undecodable)
        } else {
            String::new()
        };
        out.push_str(&format!(
            "{key:width$}  {:twidth$}  {rate:>9}  {pubs:>10}{bad}\n",
            types[key]
        ));
    }
    out
}

pub fn run(args: Args) -> anyhow::Result<()> {
    crate::inspect::live::check_window(args.window)?;
    omni_runtime::block_on(topics(args))?
}

async fn topics(args: Args) -> anyhow::Result<()> {
    let robot = args.common.robot.to_string();
    let (keys_expr, alive_expr) = if args.all {
        ("omni/**".to_owned(), "omni/*/alive/*".to_owned())
    } else {
        (format!("omni/{robot}/**"), format!("omni/{robot}/alive/*"))
    };
    let session = open_session(&args.common.zenoh).await?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(Instant, RawSample)>();
    let subscriber = omni_runtime::Subscription::raw(&session, &keys_expr, move |sample| {
        let _ = tx.send((sample.received, RawSample::from_runtime(&sample)));
    })
    .await?;
    let start = Instant::now();
    let end = tokio::time::Instant::now() + Duration::from_secs_f64(args.window);
    let mut keys: BTreeMap<String, KeySeen> = BTreeMap::new();
    loop {
        tokio::select! {
            _ = tokio::time::sleep_until(end) => break,
            got = rx.recv() => {
                let Some((at, sample)) = got else { break };
                keys.entry(sample.key.clone()).or_default().push(at.duration_since(start).as_secs_f64(), &sample);
            }
        }
    }
    drop(subscriber);
    let nodes = alive(&session, &alive_expr).await?;
    let _ = session.close().await;
    print!("{}", format_report(&nodes, &keys, args.window));
    Ok(())
}

/// Live nodes by robot, from the liveliness tokens matching `expr`.
async fn alive(
    session: &zenoh::Session,
    expr: &str,
) -> anyhow::Result<BTreeMap<String, BTreeSet<String>>> {
    let replies = session
        .liveliness()
        .get(expr)
        .timeout(Duration::from_millis(500))
        .await
        .map_err(|e| anyhow::anyhow!("liveliness query {expr} failed: {e}"))?;
    let mut nodes: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            let parts: Vec<&str> = sample.key_expr().as_str().split('/').collect();
            if let ["omni", robot, "alive", node] = parts.as_slice() {
                nodes.entry((*robot).to_owned()).or_default().insert((*node).to_owned());
            }
        }
    }
    Ok(nodes)
}

#[cfg(test)]
mod tests {
    use omni_protocol::codec::Message as _;
    use omni_protocol::{Header, Twist2, TwistCmd};

    use super::*;

    fn twist(seq: u64) -> RawSample {
        let m = TwistCmd { header: Header::new(seq, 0), twist: Twist2::ZERO };
        RawSample {
            key: "omni/r/cmd/twist".into(),
            encoding: TwistCmd::ENCODING.into(),
            payload: omni_protocol::encode(&m),
            received_ns: 0,
        }
    }

    #[test]
    fn report_has_types_rates_and_publishers() {
        let mut seen = KeySeen::default();
        for i in 0..11 {
            seen.push(i as f64 * 0.1, &twist(100 + i));
            seen.push(i as f64 * 0.1 + 0.05, &twist(i));
        }
        assert_eq!(seen.publishers(), Some(2));
        let rate = seen.rate_hz().unwrap();
        assert!((rate - 21.0 / 1.05).abs() < 1e-9, "{rate}");
        let mut raw = KeySeen::default();
        raw.push(
            0.0,
            &RawSample {
                key: "omni/r/x".into(),
                encoding: "text/plain".into(),
                payload: vec![],
                received_ns: 0,
            },
        );
        let keys =
            BTreeMap::from([("omni/r/cmd/twist".to_owned(), seen), ("omni/r/x".to_owned(), raw)]);
        let nodes = BTreeMap::from([("r".to_owned(), BTreeSet::from(["controller".to_owned()]))]);
        let text = format_report(&nodes, &keys, 1.0);
        assert!(text.contains("robot r: 1 node alive: controller"), "{text}");
        assert!(text.contains("TwistCmd") && text.contains("20.0"), "{text}");
        assert!(text.contains("text/plain") && text.contains("(1 undecodable)"), "{text}");
    }
}
