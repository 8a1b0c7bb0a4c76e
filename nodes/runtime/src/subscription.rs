//! Subscribing: one raw form ([`Subscription::raw`]: a callback per sample, on Zenoh's thread,
//! for any key expression) and one decoding form on top of it ([`Subscription::decoded`]: a
//! callback per decoded `T` and one per sample that does not decode, with the error). The
//! FIFO [`Subscriber`] and the latest-only [`Latest`] are decoding subscriptions.

use std::borrow::Cow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use omni_protocol::codec::{DecodeError, Message, decode};
use tokio::sync::{mpsc, watch};
use tracing::{info, warn};
use zenoh::bytes::Encoding;
use zenoh::sample::Sample;

use crate::logging::RateLimit;

/// One sample as it arrived, not decoded yet.
pub struct RawSample<'a> {
    pub(crate) sample: &'a Sample,
    /// Local monotonic receive time (staleness is judged on this, never the sender's stamp).
    pub received: Instant,
}

impl RawSample<'_> {
    pub fn key(&self) -> &str {
        self.sample.key_expr().as_str()
    }

    pub fn encoding(&self) -> &Encoding {
        self.sample.encoding()
    }

    /// The payload bytes (borrowed when Zenoh holds them in one piece).
    pub fn payload(&self) -> Cow<'_, [u8]> {
        self.sample.payload().to_bytes()
    }

    /// Decodes the payload as `T`, checking the encoding names `T` first.
    pub fn decode<T: Message>(&self, expected: &Encoding) -> Result<T, DecodeError> {
        if self.sample.encoding() == expected {
            decode::<T>(&self.payload())
        } else {
            Err(DecodeError::WrongType {
                expected: T::ENCODING,
                got: self.sample.encoding().to_string(),
            })
        }
    }

    /// The Zenoh sample itself (attachments, timestamps, QoS).
    pub fn zenoh(&self) -> &Sample {
        self.sample
    }
}

/// A decoded sample and when it arrived here (local monotonic time).
#[derive(Debug, Clone)]
pub struct Received<T> {
    pub msg: T,
    pub received: Instant,
}

/// What a subscription has seen: samples accepted (raw: every sample), samples dropped
/// because they did not decode (wrong type, wrong version, garbage, NaN).
#[derive(Debug, Default)]
pub struct SubscriberStats {
    pub received: AtomicU64,
    pub undecodable: AtomicU64,
    /// Samples a full queue could not take (FIFO subscribers only).
    pub overflowed: AtomicU64,
    /// Samples an advanced subscriber knows it missed and could not recover.
    pub missed: AtomicU64,
    first_logged: AtomicBool,
}

impl SubscriberStats {
    pub fn received(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }
    pub fn undecodable(&self) -> u64 {
        self.undecodable.load(Ordering::Relaxed)
    }
    pub fn overflowed(&self) -> u64 {
        self.overflowed.load(Ordering::Relaxed)
    }
    pub fn missed(&self) -> u64 {
        self.missed.load(Ordering::Relaxed)
    }
}

/// A live subscription (undeclared on drop) and its counters.
pub struct Subscription {
    _inner: zenoh::pubsub::Subscriber<()>,
    stats: Arc<SubscriberStats>,
}

impl Subscription {
    /// Every sample on `key_expr` (a key or a key expression such as `omni/r1/**`), handed
    /// to `on_sample` on Zenoh's thread: keep it short, never block in it.
    pub async fn raw(
        session: &zenoh::Session,
        key_expr: &str,
        on_sample: impl Fn(RawSample<'_>) + Send + Sync + 'static,
    ) -> Result<Self> {
        Self::raw_counted(session, key_expr, Arc::default(), move |s, stats| {
            stats.received.fetch_add(1, Ordering::Relaxed);
            on_sample(s);
        })
        .await
    }

    async fn raw_counted(
        session: &zenoh::Session,
        key_expr: &str,
        stats: Arc<SubscriberStats>,
        on_sample: impl Fn(RawSample<'_>, &SubscriberStats) + Send + Sync + 'static,
    ) -> Result<Self> {
        let s = stats.clone();
        let inner = session
            .declare_subscriber(key_expr.to_owned())
            .callback(move |sample| {
                on_sample(RawSample { sample: &sample, received: Instant::now() }, &s)
            })
            .await
            .map_err(|e| anyhow!("cannot subscribe to {key_expr}: {e}"))?;
        Ok(Self { _inner: inner, stats })
    }

    /// Every sample on `key`, decoded as `T`: the good ones to `on_msg`, the others (with the
    /// error) to `on_undecodable`, both on Zenoh's thread, with no queue in between.
    pub async fn decoded<T: Message>(
        session: &zenoh::Session,
        key: &str,
        on_msg: impl Fn(Received<T>) + Send + Sync + 'static,
        on_undecodable: impl Fn(&RawSample<'_>, &DecodeError) + Send + Sync + 'static,
    ) -> Result<Self> {
        Self::decoded_counted(session, key, Arc::default(), move |r, _| on_msg(r), on_undecodable)
            .await
    }

    async fn decoded_counted<T: Message>(
        session: &zenoh::Session,
        key: &str,
        stats: Arc<SubscriberStats>,
        on_msg: impl Fn(Received<T>, &SubscriberStats) + Send + Sync + 'static,
        on_undecodable: impl Fn(&RawSample<'_>, &DecodeError) + Send + Sync + 'static,
    ) -> Result<Self> {
        Self::raw_counted(session, key, stats, decoder(key, on_msg, on_undecodable)).await
    }

    /// Stops the subscription and waits until Zenoh has: no callback runs after this.
    pub async fn undeclare(self) -> Result<()> {
        self._inner.undeclare().await.map_err(|e| anyhow::anyhow!("cannot undeclare: {e}"))
    }

    pub fn stats(&self) -> &Arc<SubscriberStats> {
        &self.stats
    }
}

/// The decoding step every typed subscription (plain or advanced) puts in front of its
/// handler: counts, logs the first message, and hands over a decoded `T` or the error.
pub(crate) fn decoder<T: Message>(
    key: &str,
    on_msg: impl Fn(Received<T>, &SubscriberStats) + Send + Sync + 'static,
    on_undecodable: impl Fn(&RawSample<'_>, &DecodeError) + Send + Sync + 'static,
) -> impl Fn(RawSample<'_>, &SubscriberStats) + Send + Sync + 'static {
    let expected = Encoding::from(T::ENCODING);
    let k = key.to_owned();
    move |sample, stats| match sample.decode::<T>(&expected) {
        Ok(msg) => {
            stats.received.fetch_add(1, Ordering::Relaxed);
            if !stats.first_logged.swap(true, Ordering::Relaxed) {
                info!(key = %k, "first message");
            }
            on_msg(Received { msg, received: sample.received }, stats);
        }
        Err(err) => {
            stats.undecodable.fetch_add(1, Ordering::Relaxed);
            on_undecodable(&sample, &err);
        }
    }
}

/// At most one warning per subscription this often: a flood of garbage must not flood the log.
const WARN_EVERY: Duration = Duration::from_secs(5);

/// The undecodable-sample handler of the typed subscribers: a rate-limited warning.
pub fn warn_undecodable<T: Message>() -> impl Fn(&RawSample<'_>, &DecodeError) + Send + Sync {
    let limit = RateLimit::new(WARN_EVERY);
    move |sample, err| {
        if let Some(suppressed) = limit.check_at(sample.received) {
            warn!(key = %sample.key(), expected = T::TYPE_NAME, suppressed, "dropped undecodable sample: {err}");
        }
    }
}

/// Every sample of `T`, in order (the estimator integrates each wheel state).
pub struct Subscriber<T: Message> {
    rx: mpsc::Receiver<Received<T>>,
    sub: Subscription,
}

/// How many samples a FIFO subscriber holds before it drops (and counts) new ones.
pub(crate) const FIFO_DEPTH: usize = 4096;

impl<T: Message> Subscriber<T> {
    pub(crate) async fn declare(session: &zenoh::Session, key: &str) -> Result<Self> {
        let (tx, rx) = mpsc::channel(FIFO_DEPTH);
        let on_msg = move |r, stats: &SubscriberStats| {
            if tx.try_send(r).is_err() {
                stats.overflowed.fetch_add(1, Ordering::Relaxed);
            }
        };
        let sub = Subscription::decoded_counted(
            session,
            key,
            Arc::default(),
            on_msg,
            warn_undecodable::<T>(),
        )
        .await?;
        Ok(Self { rx, sub })
    }

    /// The next sample; `None` once the session is closed.
    pub async fn recv(&mut self) -> Option<Received<T>> {
        self.rx.recv().await
    }

    pub fn try_recv(&mut self) -> Option<Received<T>> {
        self.rx.try_recv().ok()
    }

    pub fn stats(&self) -> &Arc<SubscriberStats> {
        self.sub.stats()
    }
}

/// Only the newest sample of `T` (a ring of one): a slow consumer acts on the latest command,
/// never on a backlog.
pub struct Latest<T: Message> {
    rx: watch::Receiver<Option<Received<T>>>,
    sub: Subscription,
}

impl<T: Message> Latest<T> {
    pub(crate) async fn declare(session: &zenoh::Session, key: &str) -> Result<Self> {
        let (tx, rx) = watch::channel(None);
        let on_msg = move |r| {
            tx.send_replace(Some(r));
        };
        let sub = Subscription::decoded(session, key, on_msg, warn_undecodable::<T>()).await?;
        Ok(Self { rx, sub })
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
        self.sub.stats()
    }
}
