//! Recoverable streams on the subscriber side (zenoh-ext's `AdvancedSubscriber`): every sample
//! of `T` in order, samples lost on the way (a router restart, a cut link) recovered from the
//! publisher's cache, what could not be recovered reported as a [`Missed`] event in the same
//! queue, and optionally the cached history at start. [`Keeper`] holds the newest sample of a
//! stream for history queries after its publisher died; [`last_cached`] asks for it.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use omni_protocol::Key;
use omni_protocol::codec::{Message, encode};
use tokio::sync::mpsc;
use tracing::warn;
use zenoh::Wait as _;
use zenoh_ext::{AdvancedSubscriberBuilderExt as _, HistoryConfig, RecoveryConfig};

use crate::clock::Clock;
use crate::pubsub::{Caching, Publisher};
use crate::subscription::{
    FIFO_DEPTH, RawSample, Received, SubscriberStats, decoder, warn_undecodable,
};

/// Samples of one source that were lost and could not be recovered (the cache no longer
/// held them, or the source is gone).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Missed {
    /// The publishing entity, `<zenoh id>/<entity id>`.
    pub source: String,
    /// How many samples.
    pub count: u32,
}

/// What an [`AdvancedSubscriber`] hands over, in the order it learnt it.
#[derive(Debug, Clone)]
pub enum Delivery<T> {
    Sample(Received<T>),
    Missed(Missed),
}

/// How much of the publishers' caches a new [`AdvancedSubscriber`] asks for at start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    /// Nothing: samples from now on (and what is recovered of the ones missed later).
    None,
    /// At most this many of each publisher's newest samples, oldest first.
    Last(usize),
}

/// A live advanced subscription on any key expression (undeclared on drop): raw samples to
/// one callback, misses to another, both on Zenoh's thread (`omni record` takes this form).
pub struct AdvancedSubscription {
    misses: zenoh_ext::SampleMissListener<()>,
    inner: zenoh_ext::AdvancedSubscriber<()>,
}

impl AdvancedSubscription {
    /// Every sample on `key_expr` (recovered ones in their place) to `on_sample`, and what is
    /// lost for good to `on_missed`; `history` of the caches first. Keep both short.
    pub async fn raw(
        session: &zenoh::Session,
        key_expr: &str,
        history: History,
        on_sample: impl Fn(RawSample<'_>) + Send + Sync + 'static,
        on_missed: impl Fn(Missed) + Send + Sync + 'static,
    ) -> Result<Self> {
        let builder = session
            .declare_subscriber(key_expr.to_owned())
            .callback(move |sample| {
                on_sample(RawSample { sample: &sample, received: Instant::now() })
            })
            .recovery(RecoveryConfig::default().heartbeat())
            .subscriber_detection();
        let inner = match history {
            History::None => builder.await,
            History::Last(n) => {
                builder.history(HistoryConfig::default().max_samples(n.max(1))).await
            }
        }
        .map_err(|e| anyhow!("cannot subscribe (advanced) to {key_expr}: {e}"))?;
        let misses = inner
            .sample_miss_listener()
            .callback(move |miss| {
                let id = miss.source();
                on_missed(Missed { source: format!("{}/{}", id.zid(), id.eid()), count: miss.nb() })
            })
            .await
            .map_err(|e| anyhow!("cannot listen for missed samples on {key_expr}: {e}"))?;
        Ok(Self { misses, inner })
    }

    /// Stops the subscription and waits until Zenoh has: no sample callback runs after this.
    pub async fn undeclare(self) -> Result<()> {
        drop(self.misses);
        self.inner.undeclare().await.map_err(|e| anyhow!("cannot undeclare: {e}"))
    }
}

/// Every sample of `T` in order, with recovery of what was missed (see the module docs).
pub struct AdvancedSubscriber<T: Message> {
    rx: mpsc::Receiver<Delivery<T>>,
    stats: Arc<SubscriberStats>,
    _sub: AdvancedSubscription,
}

impl<T: Message> AdvancedSubscriber<T> {
    pub(crate) async fn declare(
        session: &zenoh::Session,
        key: &str,
        history: History,
    ) -> Result<Self> {
        let (tx, rx) = mpsc::channel(FIFO_DEPTH);
        let stats: Arc<SubscriberStats> = Arc::default();
        let on_msg = {
            let tx = tx.clone();
            move |r, stats: &SubscriberStats| {
                if tx.try_send(Delivery::Sample(r)).is_err() {
                    stats.overflowed.fetch_add(1, Ordering::Relaxed);
                }
            }
        };
        let decode = decoder::<T>(key, on_msg, warn_undecodable::<T>());
        let s = stats.clone();
        let on_sample = move |sample: RawSample<'_>| decode(sample, &s);
        let s = stats.clone();
        let on_missed = move |missed: Missed| {
            s.missed.fetch_add(u64::from(missed.count), Ordering::Relaxed);
            if tx.try_send(Delivery::Missed(missed)).is_err() {
                s.overflowed.fetch_add(1, Ordering::Relaxed);
            }
        };
        let sub = AdvancedSubscription::raw(session, key, history, on_sample, on_missed).await?;
        Ok(Self { rx, stats, _sub: sub })
    }

    /// The next sample or miss; `None` once the session is closed.
    pub async fn recv(&mut self) -> Option<Delivery<T>> {
        self.rx.recv().await
    }

    pub fn try_recv(&mut self) -> Option<Delivery<T>> {
        self.rx.try_recv().ok()
    }

    /// Samples received, undecodable, overflowed, and missed for good.
    pub fn stats(&self) -> &Arc<SubscriberStats> {
        &self.stats
    }
}

/// The newest `T` any publisher's cache (or a [`Keeper`]) on `key` holds, asked for once:
/// waits at most `deadline` for a first answer, then a little for others, and keeps the one
/// with the newest stamp. `None` when nobody answered.
pub async fn last_cached<T: Message>(
    session: &zenoh::Session,
    key: &str,
    deadline: Duration,
) -> Result<Option<Received<T>>> {
    /// Other caches answer the same query within a few milliseconds of the first.
    const SETTLE: Duration = Duration::from_millis(150);
    let mut sub = AdvancedSubscriber::<T>::declare(session, key, History::Last(1)).await?;
    let mut end = tokio::time::Instant::now() + deadline;
    let mut newest: Option<Received<T>> = None;
    loop {
        let got = tokio::select! {
            d = sub.recv() => d,
            () = tokio::time::sleep_until(end) => break,
        };
        match got {
            Some(Delivery::Sample(r)) => {
                if newest.is_none() {
                    end = end.min(tokio::time::Instant::now() + SETTLE);
                }
                let stamp = |r: &Received<T>| r.msg.header().stamp_ns;
                if newest.as_ref().is_none_or(|n| stamp(&r) > stamp(n)) {
                    newest = Some(r);
                }
            }
            Some(Delivery::Missed(_)) => {}
            None => break,
        }
    }
    Ok(newest)
}

/// Holds the newest `T` another node publishes on `key`, never sending it anywhere, so a
/// history query ([`last_cached`]) still finds it after that node died (`kill -9` takes the
/// publisher's own cache with it). The wheel-side node keeps the last `state/pose` this way.
pub struct Keeper<T: Message> {
    _sub: zenoh::pubsub::Subscriber<()>,
    _type: std::marker::PhantomData<fn(T)>,
}

impl<T: Message> Keeper<T> {
    pub(crate) async fn declare(session: &zenoh::Session, key: Key, clock: Clock) -> Result<Self> {
        let key_str = key.to_string();
        let cache =
            Publisher::<T>::declare_advanced(session, key, clock, Caching::KeepLast).await?;
        let on_msg = move |r: Received<T>, _: &SubscriberStats| {
            // The original header and bytes: the keeper is a copy, not a new source of poses.
            if let Err(e) = cache.raw().put_now(encode(&r.msg)) {
                warn!("cannot keep the newest sample: {e}");
            }
        };
        let decode = decoder::<T>(&key_str, on_msg, warn_undecodable::<T>());
        let stats = SubscriberStats::default();
        let sub = session
            .declare_subscriber(key_str.clone())
            // Only what others publish: the keeper's own copies stay in its session.
            .allowed_origin(zenoh::sample::Locality::Remote)
            .callback(move |sample| {
                decode(RawSample { sample: &sample, received: Instant::now() }, &stats)
            })
            .wait()
            .map_err(|e| anyhow!("cannot keep {key_str}: {e}"))?;
        Ok(Self { _sub: sub, _type: std::marker::PhantomData })
    }
}
