//! A running node: session, robot, liveliness token, typed endpoints.

use std::time::Duration;

use anyhow::{Result, anyhow};
use omni_protocol::RobotName;
use omni_protocol::codec::{DecodeError, Message};
use tracing::info;

use crate::advanced::{AdvancedSubscriber, History, Keeper};
use crate::args::CommonArgs;
use crate::clock::Clock;
use crate::liveliness;
use crate::pubsub::{Caching, Publisher, RawPublisher};
use crate::qos::{Qos, Recovery};
use crate::session;
use crate::subscription::{Latest, RawSample, Received, Subscriber, Subscription};

pub struct Node {
    name: String,
    robot: RobotName,
    session: zenoh::Session,
    clock: Clock,
    _alive: zenoh::liveliness::LivelinessToken,
}

impl Node {
    /// Opens the session and declares `omni/<robot>/alive/<name>`.
    pub async fn start(name: &str, args: &CommonArgs) -> Result<Node> {
        let alive_key = args.robot.alive_key(name)?;
        let session = session::open(&args.zenoh).await?;
        let alive = session
            .liveliness()
            .declare_token(alive_key.clone())
            .await
            .map_err(|e| anyhow!("cannot declare liveliness {alive_key}: {e}"))?;
        info!(node = name, robot = %args.robot, "started");
        Ok(Node {
            name: name.to_owned(),
            robot: args.robot.clone(),
            session,
            clock: Clock::new(),
            _alive: alive,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn robot(&self) -> &RobotName {
        &self.robot
    }

    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// A publisher of `T` on this robot's topic for `T`.
    pub async fn publisher<T: Message>(&self) -> Result<Publisher<T>> {
        Publisher::declare(&self.session, self.robot.key(T::TOPIC), self.clock).await
    }

    /// An advanced publisher of `T` on this robot's topic for `T`: the same typed API, plus a
    /// cache of [`Recovery::of`] its topic (which must be a state stream), miss detection and a
    /// heartbeat, so [`Node::advanced_subscriber`]s recover what a router restart or a cut link
    /// lost.
    pub async fn advanced_publisher<T: Message>(&self) -> Result<Publisher<T>> {
        let recovery = Recovery::of(T::TOPIC)
            .ok_or_else(|| anyhow!("{} is not a recoverable stream (qos::Recovery)", T::TOPIC))?;
        let key = self.robot.key(T::TOPIC);
        Publisher::declare_advanced(&self.session, key, self.clock, Caching::Stream(recovery)).await
    }

    /// Every sample of `T` in order, what was missed recovered from the publishers' caches,
    /// what could not be reported; `history` of the caches first.
    pub async fn advanced_subscriber<T: Message>(
        &self,
        history: History,
    ) -> Result<AdvancedSubscriber<T>> {
        let key = self.robot.key(T::TOPIC).to_string();
        AdvancedSubscriber::declare(&self.session, &key, history).await
    }

    /// The newest `T` a cache on this robot's topic holds (a live publisher's or a
    /// [`Keeper`]'s), waiting at most `deadline`; `None` if nobody answered.
    pub async fn last_cached<T: Message>(&self, deadline: Duration) -> Result<Option<Received<T>>> {
        let key = self.robot.key(T::TOPIC).to_string();
        crate::advanced::last_cached(&self.session, &key, deadline).await
    }

    /// Keeps the newest `T` others publish on this robot's topic for [`Node::last_cached`].
    pub async fn keeper<T: Message>(&self) -> Result<Keeper<T>> {
        Keeper::declare(&self.session, self.robot.key(T::TOPIC), self.clock).await
    }

    /// A publisher of `T` as command source `source` (`cmd/twist/<source>`).
    pub async fn source_publisher<T: Message>(
        &self,
        source: &omni_protocol::SourceName,
    ) -> Result<Publisher<T>> {
        Publisher::declare(&self.session, self.robot.source_key(T::TOPIC, source), self.clock).await
    }

    /// Every sample of `T` in order.
    pub async fn subscriber<T: Message>(&self) -> Result<Subscriber<T>> {
        self.subscriber_on(T::TOPIC).await
    }

    /// Only the newest sample of `T`.
    pub async fn latest<T: Message>(&self) -> Result<Latest<T>> {
        self.latest_on(T::TOPIC).await
    }

    /// `T` on this robot's topic for `T`, handed over on Zenoh's thread (no queue): decoded
    /// samples to `on_msg`, the others with their error to `on_undecodable`.
    pub async fn subscribe<T: Message>(
        &self,
        on_msg: impl Fn(Received<T>) + Send + Sync + 'static,
        on_undecodable: impl Fn(&RawSample<'_>, &DecodeError) + Send + Sync + 'static,
    ) -> Result<Subscription> {
        let key = self.robot.key(T::TOPIC).to_string();
        Subscription::decoded(&self.session, &key, on_msg, on_undecodable).await
    }

    /// Raw samples on any key expression (see [`Subscription::raw`]).
    pub async fn subscribe_raw(
        &self,
        key_expr: &str,
        on_sample: impl Fn(RawSample<'_>) + Send + Sync + 'static,
    ) -> Result<Subscription> {
        Subscription::raw(&self.session, key_expr, on_sample).await
    }

    /// Already-encoded payloads on `key`, with the QoS of the topic it names.
    pub async fn raw_publisher(
        &self,
        key: &str,
        encoding: zenoh::bytes::Encoding,
    ) -> Result<RawPublisher> {
        RawPublisher::declare(&self.session, key, encoding, Qos::of_key(key)).await
    }

    /// `T` on an explicit topic of this robot (e.g. a `PoseEstimate` on `sim/truth`).
    pub async fn publisher_on<T: Message>(
        &self,
        topic: omni_protocol::Topic,
    ) -> Result<Publisher<T>> {
        Publisher::declare(&self.session, self.robot.key(topic), self.clock).await
    }

    /// `T` on `key` with another QoS than its topic's (a test that must count every command
    /// it sent blocks instead of dropping).
    pub async fn publisher_with<T: Message>(
        &self,
        key: omni_protocol::Key,
        qos: Qos,
    ) -> Result<Publisher<T>> {
        Publisher::declare_with(&self.session, key, self.clock, qos).await
    }

    pub async fn latest_on<T: Message>(&self, topic: omni_protocol::Topic) -> Result<Latest<T>> {
        Latest::declare(&self.session, &self.robot.key(topic).to_string()).await
    }

    pub async fn subscriber_on<T: Message>(
        &self,
        topic: omni_protocol::Topic,
    ) -> Result<Subscriber<T>> {
        Subscriber::declare(&self.session, &self.robot.key(topic).to_string()).await
    }

    /// Waits until every node in `names` of this robot is alive.
    pub async fn wait_for(&self, names: &[&str], timeout: Duration) -> Result<()> {
        liveliness::wait_for(&self.session, &self.robot, names, timeout).await
    }

    /// Closes the session (undeclaring everything), logging the stop.
    pub async fn close(self, why: &str) {
        info!(node = %self.name, why, "stopped");
        let _ = self.session.close().await;
    }
}
