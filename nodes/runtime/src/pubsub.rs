//! Publishing: the message type fixes the key, the encoding, the codec and (through [`Qos`])
//! how it travels. [`Publisher`] stamps headers; [`RawPublisher`] sends bytes that are already
//! encoded (replay). Either may be advanced ([`Node::advanced_publisher`]): zenoh-ext's
//! `AdvancedPublisher`, whose cache lets subscribers recover what they missed. Subscriptions
//! are in [`crate::subscription`] and [`crate::advanced`], re-exported here.
//!
//! [`Node::advanced_publisher`]: crate::Node::advanced_publisher

use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use omni_protocol::codec::{Message, encode};
use omni_protocol::{Header, Key};
use zenoh::Wait as _;
use zenoh::bytes::{Encoding, ZBytes};

use crate::clock::Clock;
use crate::qos::{Qos, Recovery};

pub use crate::subscription::{
    Latest, RawSample, Received, Subscriber, SubscriberStats, Subscription,
};

/// Publishes payloads already encoded, on one key with one encoding and QoS.
pub struct RawPublisher {
    inner: Inner,
    key: String,
}

enum Inner {
    Plain(zenoh::pubsub::Publisher<'static>),
    /// A cache, sequence numbers (so subscribers see misses), a heartbeat and a liveliness
    /// token (so late subscribers find the cache).
    Advanced(zenoh_ext::AdvancedPublisher<'static>),
}

/// What an advanced publisher keeps and tells: see [`RawPublisher::declare_advanced`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Caching {
    /// A stream: `cache_samples` kept, misses detectable, a heartbeat, the publisher
    /// detectable by late subscribers.
    Stream(Recovery),
    /// Only the newest sample kept and never sent anywhere: a keeper of what another node
    /// published, for history queries after that node died ([`crate::Keeper`]).
    KeepLast,
}

impl RawPublisher {
    pub async fn declare(
        session: &zenoh::Session,
        key: &str,
        encoding: Encoding,
        qos: Qos,
    ) -> Result<Self> {
        let inner = Self::builder(session, key, encoding, qos)
            .await
            .map_err(|e| anyhow!("cannot declare publisher on {key}: {e}"))?;
        Ok(Self { inner: Inner::Plain(inner), key: key.to_owned() })
    }

    /// The one publisher configuration both kinds start from: key, encoding, QoS.
    fn builder<'a>(
        session: &'a zenoh::Session,
        key: &str,
        encoding: Encoding,
        qos: Qos,
    ) -> zenoh::pubsub::PublisherBuilder<'a, 'static> {
        session
            .declare_publisher(key.to_owned())
            .encoding(encoding)
            .congestion_control(qos.congestion_control)
            .priority(qos.priority)
            .express(qos.express)
    }

    /// An advanced publisher (zenoh-ext): same key, encoding and QoS, plus what `caching`
    /// says. Subscribers that lost samples (a router restart, a cut link) get them back from
    /// the cache when the route returns ([`crate::AdvancedSubscriber`]).
    pub async fn declare_advanced(
        session: &zenoh::Session,
        key: &str,
        encoding: Encoding,
        qos: Qos,
        caching: Caching,
    ) -> Result<Self> {
        use zenoh_ext::{AdvancedPublisherBuilderExt as _, CacheConfig, MissDetectionConfig};
        let plain = Self::builder(session, key, encoding, qos);
        let declared = match caching {
            Caching::Stream(recovery) => {
                plain
                    .cache(CacheConfig::default().max_samples(recovery.cache_samples()))
                    .sample_miss_detection(
                        MissDetectionConfig::default().sporadic_heartbeat(Recovery::HEARTBEAT),
                    )
                    .publisher_detection()
                    .await
            }
            Caching::KeepLast => {
                // Sequence numbers (miss detection without a heartbeat) rather than timestamps,
                // which would need `timestamping` in every session's config.
                plain
                    .allowed_destination(zenoh::sample::Locality::SessionLocal)
                    .cache(CacheConfig::default().max_samples(1))
                    .sample_miss_detection(MissDetectionConfig::default())
                    .await
            }
        };
        let inner =
            declared.map_err(|e| anyhow!("cannot declare advanced publisher on {key}: {e}"))?;
        Ok(Self { inner: Inner::Advanced(inner), key: key.to_owned() })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    pub async fn put(&self, payload: impl Into<ZBytes>) -> Result<()> {
        match &self.inner {
            Inner::Plain(p) => p.put(payload).await,
            Inner::Advanced(p) => p.put(payload).await,
        }
        .map_err(|e| anyhow!("cannot publish on {}: {e}", self.key))
    }

    /// [`RawPublisher::put`] without a runtime: from a plain thread or a Zenoh callback.
    pub fn put_now(&self, payload: impl Into<ZBytes>) -> Result<()> {
        match &self.inner {
            Inner::Plain(p) => p.put(payload).wait(),
            Inner::Advanced(p) => p.put(payload).wait(),
        }
        .map_err(|e| anyhow!("cannot publish on {}: {e}", self.key))
    }

    /// Whether this is an advanced (cached, recoverable) publisher.
    pub fn is_advanced(&self) -> bool {
        matches!(self.inner, Inner::Advanced(_))
    }

    /// Waits until a subscriber matches, at most `timeout`; whether one did.
    pub async fn wait_for_subscriber(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            let status = match &self.inner {
                Inner::Plain(p) => p.matching_status().await,
                Inner::Advanced(p) => p.matching_status().await,
            };
            if status.is_ok_and(|s| s.matching()) {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

/// Publishes `T` on its own topic with its topic's [`Qos`]; stamps each header (seq, stamp).
pub struct Publisher<T: Message> {
    raw: RawPublisher,
    key: Key,
    seq: AtomicU64,
    clock: Clock,
    _type: PhantomData<fn(T)>,
}

impl<T: Message> Publisher<T> {
    pub(crate) async fn declare(session: &zenoh::Session, key: Key, clock: Clock) -> Result<Self> {
        let qos = Qos::of(key.topic);
        Self::declare_with(session, key, clock, qos).await
    }

    pub(crate) async fn declare_with(
        session: &zenoh::Session,
        key: Key,
        clock: Clock,
        qos: Qos,
    ) -> Result<Self> {
        if key.is_pattern() {
            anyhow::bail!(
                "cannot publish on {key}: a {} publisher names its command source \
                 (Node::source_publisher)",
                key.topic
            );
        }
        let raw =
            RawPublisher::declare(session, &key.to_string(), Encoding::from(T::ENCODING), qos)
                .await?;
        Ok(Self::over(raw, key, clock))
    }

    /// An advanced publisher of `T` on `key` (its topic's QoS), caching as `caching` says.
    pub(crate) async fn declare_advanced(
        session: &zenoh::Session,
        key: Key,
        clock: Clock,
        caching: Caching,
    ) -> Result<Self> {
        let encoding = Encoding::from(T::ENCODING);
        let qos = Qos::of(key.topic);
        let raw = RawPublisher::declare_advanced(session, &key.to_string(), encoding, qos, caching)
            .await?;
        Ok(Self::over(raw, key, clock))
    }

    fn over(raw: RawPublisher, key: Key, clock: Clock) -> Self {
        Self { raw, key, seq: AtomicU64::new(0), clock, _type: PhantomData }
    }

    /// Whether this is an advanced (cached, recoverable) publisher.
    pub fn is_advanced(&self) -> bool {
        self.raw.is_advanced()
    }

    pub(crate) fn raw(&self) -> &RawPublisher {
        &self.raw
    }

    pub fn key(&self) -> &Key {
        &self.key
    }

    /// Stamps the header (next sequence number, wall-clock stamp) and publishes.
    pub async fn put(&self, mut msg: T) -> Result<T> {
        *msg.header_mut() = self.next_header();
        self.raw.put(encode(&msg)).await?;
        Ok(msg)
    }

    /// Publishes with the next sequence number but the stamp of when the message's content
    /// happened (`stamp_ns` from this node's [`Clock::stamp_ns`]), not when it is sent: the
    /// motor bridge stamps a wheel state with the instant its duties went on the wire, so a
    /// late publish cannot shift the interval the estimator integrates them over.
    pub async fn put_stamped(&self, mut msg: T, stamp_ns: u64) -> Result<T> {
        *msg.header_mut() = Header { seq: self.seq.fetch_add(1, Ordering::Relaxed), stamp_ns };
        self.raw.put(encode(&msg)).await?;
        Ok(msg)
    }

    /// [`Publisher::put`] without a runtime: from a plain thread or a Zenoh callback.
    pub fn put_now(&self, mut msg: T) -> Result<T> {
        *msg.header_mut() = self.next_header();
        self.raw.put_now(encode(&msg))?;
        Ok(msg)
    }

    /// Waits until a subscriber matches, at most `timeout`; whether one did (a command sent
    /// before its route exists is lost).
    pub async fn wait_for_subscriber(&self, timeout: Duration) -> bool {
        self.raw.wait_for_subscriber(timeout).await
    }

    fn next_header(&self) -> Header {
        Header { seq: self.seq.fetch_add(1, Ordering::Relaxed), stamp_ns: self.clock.stamp_ns() }
    }
}
