//! Publishing: the message type fixes the key, the encoding, the codec and (through [`Qos`])
//! how it travels. [`Publisher`] stamps headers; [`RawPublisher`] sends bytes that are already
//! encoded (replay). Subscriptions are in [`crate::subscription`], re-exported here.

use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use omni_protocol::codec::{Message, encode};
use omni_protocol::{Header, Key};
use zenoh::Wait as _;
use zenoh::bytes::{Encoding, ZBytes};

use crate::clock::Clock;
use crate::qos::Qos;

pub use crate::subscription::{
    Latest, RawSample, Received, Subscriber, SubscriberStats, Subscription,
};

/// Publishes payloads already encoded, on one key with one encoding and QoS.
pub struct RawPublisher {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
}

impl RawPublisher {
    pub async fn declare(
        session: &zenoh::Session,
        key: &str,
        encoding: Encoding,
        qos: Qos,
    ) -> Result<Self> {
        let inner = session
            .declare_publisher(key.to_owned())
            .encoding(encoding)
            .congestion_control(qos.congestion_control)
            .priority(qos.priority)
            .express(qos.express)
            .await
            .map_err(|e| anyhow!("cannot declare publisher on {key}: {e}"))?;
        Ok(Self { inner, key: key.to_owned() })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    pub async fn put(&self, payload: impl Into<ZBytes>) -> Result<()> {
        self.inner.put(payload).await.map_err(|e| anyhow!("cannot publish on {}: {e}", self.key))
    }

    /// [`RawPublisher::put`] without a runtime: from a plain thread or a Zenoh callback.
    pub fn put_now(&self, payload: impl Into<ZBytes>) -> Result<()> {
        self.inner.put(payload).wait().map_err(|e| anyhow!("cannot publish on {}: {e}", self.key))
    }

    /// Waits until a subscriber matches, at most `timeout`; whether one did.
    pub async fn wait_for_subscriber(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.inner.matching_status().await.is_ok_and(|s| s.matching()) {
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
        Ok(Self { raw, key, seq: AtomicU64::new(0), clock, _type: PhantomData })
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
