//! `omni hz KEY...`: how often keys arrive, like `ros2 topic hz`: rate, mean/min/max interval
//! and jitter (standard deviation of the interval) over the last `--window` seconds (the unit
//! of `omni topics --window`), refreshed every second, one line per key; plus samples lost
//! (gaps in the header sequence numbers).

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use omni_runtime::CommonArgs;

use crate::inspect::live::{self, RawSample, SeqStreams};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Short names (pose, wheels, twist, ...), topics (state/pose) or key expressions; one
    /// line per key each second.
    #[arg(required = true, num_args = 1.., value_name = "KEY")]
    pub keys: Vec<String>,
    /// Statistics over the samples of the last S seconds.
    #[arg(short, long, default_value_t = 10.0, value_name = "S")]
    pub window: f64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// The most arrivals a window keeps (bounds memory at any rate: 10 s of a 10 kHz key).
pub const MAX_SAMPLES: usize = 100_000;

/// Arrival statistics over a sliding window of the last `window_s` seconds.
#[derive(Debug, Clone)]
pub struct RateWindow {
    window_s: f64,
    arrivals_s: VecDeque<f64>,
}

/// What [`RateWindow`] reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateStats {
    /// Samples per second over the window.
    pub rate_hz: f64,
    pub mean_interval_s: f64,
    pub min_interval_s: f64,
    pub max_interval_s: f64,
    /// Standard deviation of the interval.
    pub jitter_s: f64,
    /// Samples in the window.
    pub samples: usize,
}

impl RateWindow {
    pub fn new(window_s: f64) -> Self {
        Self { window_s, arrivals_s: VecDeque::new() }
    }

    /// One arrival at `t_s` (monotonic seconds); arrivals older than the window go.
    pub fn push(&mut self, t_s: f64) {
        self.arrivals_s.push_back(t_s);
        while self.arrivals_s.len() > MAX_SAMPLES
            || self.arrivals_s.front().is_some_and(|&first| t_s - first > self.window_s)
        {
            self.arrivals_s.pop_front();
        }
    }

    /// `None` until two samples have arrived.
    pub fn stats(&self) -> Option<RateStats> {
        let n = self.arrivals_s.len();
        if n < 2 {
            return None;
        }
        let intervals =
            self.arrivals_s.iter().zip(self.arrivals_s.iter().skip(1)).map(|(a, b)| b - a);
        let (mut sum, mut sum_sq, mut min, mut max) = (0.0, 0.0, f64::INFINITY, 0.0f64);
        for dt in intervals {
            sum += dt;
            sum_sq += dt * dt;
            min = min.min(dt);
            max = max.max(dt);
        }
        let k = (n - 1) as f64;
        let mean = sum / k;
        let var = (sum_sq / k - mean * mean).max(0.0);
        Some(RateStats {
            rate_hz: if mean > 0.0 { 1.0 / mean } else { f64::INFINITY },
            mean_interval_s: mean,
            min_interval_s: min,
            max_interval_s: max,
            jitter_s: var.sqrt(),
            samples: n,
        })
    }
}

/// The report line for one key.
pub fn format_stats(key: &str, stats: Option<RateStats>, lost: u64) -> String {
    match stats {
        None => format!("{key}: fewer than 2 samples"),
        Some(s) => format!(
            "{key}: average rate {:.3} Hz  interval mean {:.5} s  min {:.5} s  max {:.5} s  jitter {:.5} s  window {}  lost {lost}",
            s.rate_hz, s.mean_interval_s, s.min_interval_s, s.max_interval_s, s.jitter_s, s.samples
        ),
    }
}

struct KeyState {
    window: RateWindow,
    seqs: SeqStreams,
    new_since_report: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    live::check_window(args.window)?;
    let mut keys = Vec::new();
    for arg in &args.keys {
        let key = live::resolve_key(arg, &args.common.robot)?;
        if !keys.contains(&key) {
            keys.push(key);
        }
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(crate::BadInput(format!(
            "--duration {d}: must be a positive number of seconds"
        ))
        .into());
    }
    omni_runtime::block_on(hz(args, keys))?
}

async fn hz(args: Args, patterns: Vec<String>) -> anyhow::Result<()> {
    let session = live::open_session(&args.common.zenoh).await?;
    // Each sample tagged with the pattern (index) it came in on.
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(usize, Instant, RawSample)>();
    let mut subscribers = Vec::new();
    for (i, key) in patterns.iter().enumerate() {
        let tx = tx.clone();
        let sub = omni_runtime::Subscription::raw(&session, key, move |sample| {
            let _ = tx.send((i, sample.received, RawSample::from_runtime(&sample)));
        })
        .await?;
        subscribers.push(sub);
        eprintln!("subscribed to {key}");
    }
    drop(tx);
    let start = Instant::now();
    let deadline = args.duration.map(|d| start + Duration::from_secs_f64(d));
    let mut keys: BTreeMap<(usize, String), KeyState> = BTreeMap::new();
    let mut report = tokio::time::interval_at(
        tokio::time::Instant::now() + Duration::from_secs(1),
        Duration::from_secs(1),
    );
    let signal = omni_runtime::shutdown_signal();
    tokio::pin!(signal);
    let until = async {
        match deadline {
            Some(d) => tokio::time::sleep_until(d.into()).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(until);
    loop {
        tokio::select! {
            _ = &mut signal => break,
            _ = &mut until => { print_report(&patterns, &mut keys); break }
            _ = report.tick() => print_report(&patterns, &mut keys),
            got = rx.recv() => {
                let Some((i, at, sample)) = got else { break };
                let state = keys.entry((i, sample.key.clone())).or_insert_with(|| KeyState {
                    window: RateWindow::new(args.window),
                    seqs: SeqStreams::default(),
                    new_since_report: 0,
                });
                state.window.push(at.duration_since(start).as_secs_f64());
                if let Ok(msg) = sample.decode() {
                    state.seqs.push(msg.header().seq);
                }
                state.new_since_report += 1;
            }
        }
    }
    drop(subscribers);
    let _ = session.close().await;
    Ok(())
}

/// One line per key seen, in the order of the patterns given; a pattern nothing matched yet
/// gets a line too.
fn print_report(patterns: &[String], keys: &mut BTreeMap<(usize, String), KeyState>) {
    for (i, pattern) in patterns.iter().enumerate() {
        let mut seen = false;
        for ((_, key), state) in keys.range_mut((i, String::new())..(i + 1, String::new())) {
            seen = true;
            if state.new_since_report == 0 {
                println!("{key}: no new samples");
            } else {
                println!("{}", format_stats(key, state.window.stats(), state.seqs.lost()));
            }
            state.new_since_report = 0;
        }
        if !seen {
            println!("{pattern}: no samples yet");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_rate() {
        // A 0.19 s window at 50 Hz holds the newest sample and the 9 before it.
        let mut w = RateWindow::new(0.19);
        assert!(w.stats().is_none());
        for i in 0..100 {
            w.push(i as f64 * 0.02);
        }
        let s = w.stats().unwrap();
        assert_eq!(s.samples, 10);
        assert!((s.rate_hz - 50.0).abs() < 1e-9, "{s:?}");
        assert!(s.jitter_s < 1e-9);
    }

    #[test]
    fn jitter_min_max() {
        let mut w = RateWindow::new(100.0);
        for t in [0.0, 0.1, 0.3, 0.4, 0.6] {
            w.push(t);
        }
        let s = w.stats().unwrap();
        assert!((s.mean_interval_s - 0.15).abs() < 1e-12);
        assert!((s.min_interval_s - 0.1).abs() < 1e-12);
        assert!((s.max_interval_s - 0.2).abs() < 1e-12);
        assert!((s.jitter_s - 0.05).abs() < 1e-9, "{s:?}");
        let line = format_stats("k", Some(s), 2);
        assert!(line.contains("6.667 Hz") && line.contains("lost 2"), "{line}");
    }

    #[test]
    fn the_window_is_seconds_and_several_keys_parse() {
        let mut w = RateWindow::new(1.0);
        for i in 0..=300 {
            w.push(f64::from(i) / 100.0);
        }
        assert_eq!(w.stats().unwrap().samples, 101, "the last second at 100 Hz, both ends");
        let a = crate::parse_flags::<Args>(&["pose", "wheels", "--window", "2.5"]);
        assert_eq!((a.keys, a.window), (vec!["pose".into(), "wheels".into()], 2.5));
        assert!(crate::inspect::live::check_window(0.0).is_err());
    }
}
