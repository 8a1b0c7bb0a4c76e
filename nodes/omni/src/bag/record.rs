//! `omni record`: every sample on the given keys (default `omni/<robot>/**`) into an MCAP file
//! (format in [`omni_bag`]).
//!
//! The Zenoh callback only copies the sample and stamps its receive time; a writer thread
//! encodes and writes, so a slow disk never stalls Zenoh's receive path (which would make
//! publishers drop). Chunks are flushed every [`FLUSH_EVERY`]: a recorder killed with -9 loses
//! at most that much. Ctrl-C, SIGTERM or `--duration` finish the file properly.
//!
//! Samples of advanced publishers (the state streams: numbered by their source) come through
//! an advanced subscription (zenoh-ext): lost on the way (a router restart, a cut link), they
//! are recovered from their publishers' caches and recorded in order; what cannot be recovered
//! is logged as a warning with its count. Every other sample comes through a plain
//! subscription: an advanced one orders un-numbered samples by the router's timestamps and
//! drops any that arrive out of that order (several publishers through one router).

use std::collections::BTreeMap;
use std::future::Future;
use std::io::{IsTerminal as _, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use omni_protocol::RobotName;
use omni_runtime::{AdvancedSubscription, History, Missed, Subscription, ZenohArgs};

use omni_bag::{McapWriter, Stored};

use crate::BadInput;
use crate::bag::bag_error;
use crate::inspect::live::{self, RawSample};

/// How often the open chunk is closed and written out.
pub use omni_bag::FLUSH_EVERY;

/// The liveliness token the recorder holds (`omni/<robot>/alive/record`), so tools and tests
/// can see it is subscribed before they publish.
pub const NODE_NAME: &str = "record";

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Keys to record: short names (pose, wheels, ...), topics or key expressions
    /// (default: omni/<robot>/**).
    pub keys: Vec<String>,
    /// Output file (default: omni-<robot>-<UTC date-time>.mcap).
    #[arg(short, long, value_name = "FILE.mcap")]
    pub output: Option<PathBuf>,
    /// Stop after this many seconds (default: until Ctrl-C or SIGTERM).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Robot name: the default keys are omni/<robot>/**.
    #[arg(long, default_value = "robot", value_parser = parse_robot)]
    pub robot: RobotName,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn parse_robot(s: &str) -> Result<RobotName, String> {
    RobotName::new(s).map_err(|e| e.to_string())
}

/// What a recording run wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordSummary {
    pub messages: u64,
    /// Message bytes as stored.
    pub bytes: u64,
    /// Messages per key.
    pub per_key: BTreeMap<String, u64>,
    /// Messages stored raw (not an omni type, or undecodable).
    pub raw: u64,
}

enum Event {
    Sample(RawSample),
    Stop,
}

/// Live counters the progress line reads.
#[derive(Debug, Default)]
struct Progress {
    messages: AtomicU64,
    bytes: AtomicU64,
}

/// The writer thread: samples in, MCAP out, a flush every [`FLUSH_EVERY`].
fn write_loop(
    mut writer: McapWriter<std::io::BufWriter<std::fs::File>>,
    rx: mpsc::Receiver<Event>,
    progress: Arc<Progress>,
) -> anyhow::Result<RecordSummary> {
    let mut summary = RecordSummary::default();
    let mut next_flush = Instant::now() + FLUSH_EVERY;
    let mut dirty = false;
    loop {
        let timeout = next_flush.saturating_duration_since(Instant::now());
        match rx.recv_timeout(timeout) {
            Ok(Event::Sample(s)) => {
                let stored = writer.write_sample(&s.key, &s.encoding, &s.payload, s.received_ns)?;
                if stored == Stored::Raw {
                    summary.raw += 1;
                }
                *summary.per_key.entry(s.key).or_insert(0) += 1;
                progress.messages.store(writer.messages(), Ordering::Relaxed);
                progress.bytes.store(writer.bytes(), Ordering::Relaxed);
                dirty = true;
            }
            Ok(Event::Stop) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        if Instant::now() >= next_flush {
            if dirty {
                writer.flush()?;
                dirty = false;
            }
            next_flush = Instant::now() + FLUSH_EVERY;
        }
    }
    summary.messages = writer.messages();
    summary.bytes = writer.bytes();
    writer.finish()?;
    Ok(summary)
}

/// The two subscriptions of one key expression (see the module docs).
struct Recording {
    numbered: AdvancedSubscription,
    plain: Subscription,
}

fn numbered(sample: &omni_runtime::RawSample<'_>) -> bool {
    sample.zenoh().source_info().is_some()
}

/// Every sample on `keys` goes to the writer thread, copied and stamped in the callback.
async fn subscribe(
    session: &zenoh::Session,
    keys: &[String],
    tx: mpsc::Sender<Event>,
) -> anyhow::Result<Vec<Recording>> {
    let mut subscriptions = Vec::new();
    for key in keys {
        let to_writer = tx.clone();
        let on_sample = move |sample: omni_runtime::RawSample<'_>| {
            if numbered(&sample) {
                let _ = to_writer.send(Event::Sample(RawSample::from_runtime(&sample)));
            }
        };
        let k = key.clone();
        let on_missed = move |m: Missed| {
            tracing::warn!(key = %k, source = %m.source, count = m.count, "samples lost for good: not recorded");
        };
        let numbered_sub =
            AdvancedSubscription::raw(session, key, History::None, on_sample, on_missed).await?;
        let to_writer = tx.clone();
        let plain = Subscription::raw(session, key, move |sample| {
            if !numbered(&sample) {
                let _ = to_writer.send(Event::Sample(RawSample::from_runtime(&sample)));
            }
        })
        .await?;
        subscriptions.push(Recording { numbered: numbered_sub, plain });
    }
    Ok(subscriptions)
}

/// Records `keys` (key expressions) from `session` into `path` until `stop` resolves. Once
/// subscribed it declares the liveliness token `alive_key` (if given), so whoever waits for it
/// knows nothing published after is missed. With `progress`, a progress line on stderr.
/// For `omni demo` too.
pub async fn record(
    session: &zenoh::Session,
    path: &Path,
    keys: &[String],
    stop: impl Future<Output = ()>,
    progress: bool,
    alive_key: Option<&str>,
) -> anyhow::Result<RecordSummary> {
    let writer = McapWriter::create(path).map_err(bag_error)?;
    let (tx, rx) = mpsc::channel::<Event>();
    let counters = Arc::new(Progress::default());
    let thread = {
        let counters = counters.clone();
        std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || write_loop(writer, rx, counters))
            .context("cannot start the writer thread")?
    };
    let subscribers = subscribe(session, keys, tx.clone()).await?;
    let token = match alive_key {
        Some(k) => Some(
            session
                .liveliness()
                .declare_token(k.to_owned())
                .await
                .map_err(|e| anyhow::anyhow!("cannot declare liveliness {k}: {e}"))?,
        ),
        None => None,
    };

    let started = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    tokio::pin!(stop);
    let failed = loop {
        tokio::select! {
            () = &mut stop => break false,
            _ = tick.tick() => {
                if thread.is_finished() {
                    break true;
                }
                if progress {
                    eprint!(
                        "\rrecording {:7.1} s  {:9} messages  {:>10}  -> {}   ",
                        started.elapsed().as_secs_f64(),
                        counters.messages.load(Ordering::Relaxed),
                        human_bytes(counters.bytes.load(Ordering::Relaxed)),
                        path.display()
                    );
                    let _ = std::io::stderr().flush();
                }
            }
        }
    };
    drop(token);
    for sub in subscribers {
        let _ = sub.numbered.undeclare().await;
        let _ = sub.plain.undeclare().await;
    }
    let _ = tx.send(Event::Stop);
    drop(tx);
    if progress {
        eprintln!();
    }
    let result = tokio::task::spawn_blocking(move || thread.join())
        .await
        .context("waiting for the writer thread")?
        .map_err(|_| anyhow::anyhow!("the MCAP writer thread panicked"))?;
    let summary = result.with_context(|| format!("recording to {}", path.display()))?;
    if failed {
        anyhow::bail!("the MCAP writer stopped early");
    }
    Ok(summary)
}

fn human_bytes(b: u64) -> String {
    match b {
        0..1_000 => format!("{b} B"),
        1_000..1_000_000 => format!("{:.1} kB", b as f64 / 1e3),
        _ => format!("{:.1} MB", b as f64 / 1e6),
    }
}

/// `omni-<robot>-YYYYmmdd-HHMMSS.mcap`, in UTC.
pub fn default_file_name(robot: &RobotName, unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    // Howard Hinnant's civil-from-days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "omni-{robot}-{year:04}{month:02}{day:02}-{:02}{:02}{:02}.mcap",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let duration = match args.duration {
        Some(d) if !(d.is_finite() && d > 0.0) => {
            return Err(
                BadInput(format!("--duration {d}: must be a positive number of seconds")).into()
            );
        }
        d => d.map(Duration::from_secs_f64),
    };
    let keys: Vec<String> = if args.keys.is_empty() {
        vec![args.robot.all_keys()]
    } else {
        args.keys.iter().map(|k| live::resolve_key(k, &args.robot)).collect::<Result<_, _>>()?
    };
    let path = args.output.clone().unwrap_or_else(|| {
        PathBuf::from(default_file_name(
            &args.robot,
            omni_runtime::clock::wall_ns() / 1_000_000_000,
        ))
    });
    omni_runtime::block_on(async move {
        let session = live::open_session(&args.zenoh).await?;
        let alive_key = args.robot.alive_key(NODE_NAME)?;
        let stop = async move {
            match duration {
                Some(d) => {
                    tokio::select! {
                        _ = tokio::time::sleep(d) => {}
                        _ = omni_runtime::shutdown_signal() => {}
                    }
                }
                None => {
                    omni_runtime::shutdown_signal().await;
                }
            }
        };
        eprintln!("recording {} to {}", keys.join(" "), path.display());
        let progress = std::io::stderr().is_terminal();
        let result = record(&session, &path, &keys, stop, progress, Some(&alive_key)).await;
        let _ = session.close().await;
        let summary = result?;
        eprintln!(
            "wrote {}: {} messages ({}) on {} keys{}",
            path.display(),
            summary.messages,
            human_bytes(summary.bytes),
            summary.per_key.len(),
            if summary.raw > 0 { format!(", {} stored raw", summary.raw) } else { String::new() }
        );
        Ok(())
    })?
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_names_are_utc_date_times() {
        let r = RobotName::new("rb5").unwrap();
        assert_eq!(default_file_name(&r, 0), "omni-rb5-19700101-000000.mcap");
        // 2024-02-29 13:45:07 UTC
        assert_eq!(default_file_name(&r, 1_709_214_307), "omni-rb5-20240229-134507.mcap");
    }

    #[test]
    fn bytes_for_people() {
        assert_eq!(human_bytes(999), "999 B");
        assert_eq!(human_bytes(1_500), "1.5 kB");
        assert_eq!(human_bytes(2_500_000), "2.5 MB");
    }
}
