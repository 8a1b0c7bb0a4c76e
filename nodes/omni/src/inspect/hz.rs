//! `omni hz KEY`: how often a key arrives, like `ros2 topic hz`: rate, mean/min/max interval
//! and jitter (standard deviation of the interval) over the last `--window` samples, refreshed
//! every second; plus samples lost (gaps in the header sequence numbers).

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use omni_runtime::CommonArgs;

use crate::inspect::live::{self, RawSample, SeqStreams};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A short name (pose, wheels, twist, ...), a topic (state/pose) or a key expression.
    pub key: String,
    /// Statistics over the last N samples.
    #[arg(short, long, default_value_t = 1000, value_name = "N")]
    pub window: usize,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Arrival statistics over a sliding window of the last `window` samples.
#[derive(Debug, Clone)]
pub struct RateWindow {
    window: usize,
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
    pub fn new(window: usize) -> Self {
        let window = window.max(2);
        Self { window, arrivals_s: VecDeque::with_capacity(window) }
    }

    /// One arrival at `t_s` (monotonic seconds).
    pub fn push(&mut self, t_s: f64) {
        if self.arrivals_s.len() == self.window {
            self.arrivals_s.pop_front();
        }
        self.arrivals_s.push_back(t_s);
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
    let key = live::resolve_key(&args.key, &args.common.robot)?;
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(crate::BadInput(format!(
            "--duration {d}: must be a positive number of seconds"
        ))
        .into());
    }
    omni_runtime::block_on(hz(args, key))?
}

async fn hz(args: Args, key: String) -> anyhow::Result<()> {
    let session = live::open_session(&args.common.zenoh).await?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(Instant, RawSample)>();
    let subscriber = omni_runtime::Subscription::raw(&session, &key, move |sample| {
        let _ = tx.send((sample.received, RawSample::from_runtime(&sample)));
    })
    .await?;
    eprintln!("subscribed to {key}");
    let start = Instant::now();
    let deadline = args.duration.map(|d| start + Duration::from_secs_f64(d));
    let mut keys: BTreeMap<String, KeyState> = BTreeMap::new();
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
            _ = &mut until => { print_report(&key, &mut keys); break }
            _ = report.tick() => print_report(&key, &mut keys),
            got = rx.recv() => {
                let Some((at, sample)) = got else { break };
                let state = keys.entry(sample.key.clone()).or_insert_with(|| KeyState {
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
    drop(subscriber);
    let _ = session.close().await;
    Ok(())
}

fn print_report(pattern: &str, keys: &mut BTreeMap<String, KeyState>) {
    if keys.is_empty() {
        println!("{pattern}: no samples yet");
        return;
    }
    for (key, state) in keys.iter_mut() {
        if state.new_since_report == 0 {
            println!("{key}: no new samples");
        } else {
            println!("{}", format_stats(key, state.window.stats(), state.seqs.lost()));
        }
        state.new_since_report = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_rate() {
        let mut w = RateWindow::new(10);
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
        let mut w = RateWindow::new(100);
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
}
