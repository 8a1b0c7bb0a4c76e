//! Typed publish/subscribe: the message type fixes the key, the encoding and the codec.

use std::marker::PhantomData;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use omni_protocol::codec::{DecodeError, Message, decode, encode};
use omni_protocol::{Header, Key, Topic};
use tokio::sync::{mpsc, watch};
use tracing::{info, warn};
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

use crate::clock::Clock;

/// Publishes `T` on its own topic; stamps each header (seq, stamp).
pub struct Publisher<T: Message> {
    inner: zenoh::pubsub::Publisher<'static>,
    key: Key,
    seq: AtomicU64,
    clock: Clock,
    _type: PhantomData<fn(T)>,
}

impl<T: Message> Publisher<T> {
    pub(crate) async fn declare(session: &zenoh::Session, key: Key, clock: Clock) -> Result<Self> {
        let inner = session
            .declare_publisher(key.to_string())
            .encoding(Encoding::from(T::ENCODING))
            // Commands and states are tiny and time-critical: never batch them.
            .express(true)
            .congestion_control(congestion_control(key.topic))
            .await
            .map_err(|e| anyhow!("cannot declare publisher on {key}: {e}"))?;
        Ok(Self { inner, key, seq: AtomicU64::new(0), clock, _type: PhantomData })
    }

    pub fn key(&self) -> &Key {
        &self.key
    }

    /// Stamps the header (next sequence number, wall-clock stamp) and publishes.
    pub async fn put(&self, mut msg: T) -> Result<T> {
        *msg.header_mut() = self.next_header();
        self.inner
            .put(encode(&msg))
            .await
            .map_err(|e| anyhow!("cannot publish on {}: {e}", self.key))?;
        Ok(msg)
    }

    fn next_header(&self) -> Header {
        Header { seq: self.seq.fetch_add(1, Ordering::Relaxed), stamp_ns: self.clock.stamp_ns() }
    }
}

/// What a publisher does when the link is congested. Streams of "the newest value" commands
/// drop (the next one supersedes it, and the deadman covers a gap); everything a consumer must
/// see in full blocks: the estimator integrates every wheel state, the planner must see
/// `Reached`, and an e-stop is never lost.
pub fn congestion_control(topic: Topic) -> CongestionControl {
    match topic {
        Topic::CmdTwist | Topic::CmdWheelDuty => CongestionControl::Drop,
        _ => CongestionControl::Block,
    }
}

/// A decoded sample and when it arrived here (local monotonic time: staleness is judged on
/// this, never on the sender's stamp).
#[derive(Debug, Clone)]
pub struct Received<T> {
    pub msg: T,
    pub received: Instant,
}

/// What a subscriber has seen: samples accepted, and samples dropped because they did not
/// decode (wrong type, wrong version, garbage, NaN).
#[derive(Debug, Default)]
pub struct SubscriberStats {
    pub received: AtomicU64,
    pub undecodable: AtomicU64,
    /// Samples a full queue could not take (FIFO subscribers only).
    pub overflowed: AtomicU64,
    first_logged: AtomicBool,
    last_warning: Mutex<Option<Instant>>,
}

impl SubscriberStats {
    pub fn received(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }
    pub fn undecodable(&self) -> u64 {
        self.undecodable.load(Ordering::Relaxed)
    }
}

/// At most one warning per key this often: a flood of garbage must not flood the log.
const WARN_EVERY: Duration = Duration::from_secs(5);

/// Decodes one sample for a subscriber of `T`, counting and (rate-limited) logging failures.
fn accept<T: Message>(
    sample: &Sample,
    expected: &Encoding,
    key: &Key,
    stats: &SubscriberStats,
) -> Option<Received<T>> {
    let received = Instant::now();
    let result = if sample.encoding() == expected {
        decode::<T>(&sample.payload().to_bytes())
    } else {
        Err(DecodeError::WrongType { expected: T::ENCODING, got: sample.encoding().to_string() })
    };
    match result {
        Ok(msg) => {
            stats.received.fetch_add(1, Ordering::Relaxed);
            if !stats.first_logged.swap(true, Ordering::Relaxed) {
                info!(key = %key, "first message");
            }
            Some(Received { msg, received })
        }
        Err(err) => {
            let dropped = stats.undecodable.fetch_add(1, Ordering::Relaxed) + 1;
            if let Ok(mut last) = stats.last_warning.lock()
                && last.is_none_or(|t| received.duration_since(t) >= WARN_EVERY)
            {
                *last = Some(received);
                warn!(key = %key, expected = T::TYPE_NAME, dropped_so_far = dropped, "dropped undecodable sample: {err}");
            }
            None
        }
    }
}

/// Subscribes to `key`, decoding every sample as `T` (see [`accept`]) and handing the good ones
/// to `sink`, which says whether it could take it (a full FIFO cannot: counted as overflow).
async fn declare_decoded<T: Message>(
    session: &zenoh::Session,
    key: Key,
    sink: impl Fn(Received<T>) -> bool + Send + Sync + 'static,
) -> Result<(zenoh::pubsub::Subscriber<()>, Arc<SubscriberStats>)> {
    let stats = Arc::new(SubscriberStats::default());
    let expected = Encoding::from(T::ENCODING);
    let (s, k) = (stats.clone(), key.clone());
    let inner = session
        .declare_subscriber(key.to_string())
        .callback(move |sample| {
            if let Some(r) = accept::<T>(&sample, &expected, &k, &s)
                && !sink(r)
            {
                s.overflowed.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to {key}: {e}"))?;
    Ok((inner, stats))
}

/// Every sample of `T`, in order (the estimator integrates each wheel state).
pub struct Subscriber<T: Message> {
    rx: mpsc::Receiver<Received<T>>,
    stats: Arc<SubscriberStats>,
    _inner: zenoh::pubsub::Subscriber<()>,
}

/// How many samples a FIFO subscriber holds before it drops (and counts) new ones.
const FIFO_DEPTH: usize = 4096;

impl<T: Message> Subscriber<T> {
    pub(crate) async fn declare(session: &zenoh::Session, key: Key) -> Result<Self> {
        let (tx, rx) = mpsc::channel(FIFO_DEPTH);
        let (inner, stats) = declare_decoded(session, key, move |r| tx.try_send(r).is_ok()).await?;
        Ok(Self { rx, stats, _inner: inner })
    }

    /// The next sample; `None` once the session is closed.
    pub async fn recv(&mut self) -> Option<Received<T>> {
        self.rx.recv().await
    }

    pub fn try_recv(&mut self) -> Option<Received<T>> {
        self.rx.try_recv().ok()
    }

    pub fn stats(&self) -> &Arc<SubscriberStats> {
        &self.stats
    }
}

/// Only the newest sample of `T` (a ring of one): a slow consumer acts on the latest command,
/// never on a backlog.
pub struct Latest<T: Message> {
    rx: watch::Receiver<Option<Received<T>>>,
    stats: Arc<SubscriberStats>,
    _inner: zenoh::pubsub::Subscriber<()>,
}

impl<T: Message> Latest<T> {
    pub(crate) async fn declare(session: &zenoh::Session, key: Key) -> Result<Self> {
        let (tx, rx) = watch::channel(None);
        let (inner, stats) = declare_decoded(session, key, move |r| {
            tx.send_replace(Some(r));
            true
        })
        .await?;
        Ok(Self { rx, stats, _inner: inner })
    }

    /// Waits for a sample newer than the last one taken, and takes it.
    pub async fn changed(&mut self) -> Option<Received<T>> {
        loop {
            self.rx.changed().await.ok()?;
            if let Some(r) = self.rx.borrow_and_update().clone() {
                return Some(r);
            }
        }
    }

    /// The newest sample if one arrived since the last take.
    pub fn take_new(&mut self) -> Option<Received<T>> {
        if self.rx.has_changed().unwrap_or(false) {
            self.rx.borrow_and_update().clone()
        } else {
            None
        }
    }

    /// The newest sample ever received, taken or not.
    pub fn peek(&self) -> Option<Received<T>> {
        self.rx.borrow().clone()
    }

    pub fn stats(&self) -> &Arc<SubscriberStats> {
        &self.stats
    }
}
