//! `omni-runtime`: the Zenoh shell every Omni node shares.
//!
//! * [`args`]: `--robot`, `--zenoh FILE`, `--connect`, `--listen`, `--mode` (flattened into
//!   every node's command line).
//! * [`session`]: a Zenoh session from those arguments, loopback by default, no multicast.
//! * [`Node`]: a session + the robot's name + a liveliness token + typed publishers and
//!   subscribers ([`pubsub`], [`subscription`]) whose message type fixes key, encoding,
//!   codec and QoS ([`qos`]: one table for every topic).
//! * Advanced (recoverable) streams: [`Node::advanced_publisher`] (zenoh-ext's
//!   `AdvancedPublisher`: a cache sized by [`Recovery`], miss detection, a heartbeat) and
//!   [`Node::advanced_subscriber`] ([`AdvancedSubscriber`]: recovery of missed samples, a
//!   [`Missed`] event for what is lost for good, optional [`History`]); [`Keeper`] and
//!   [`Node::last_cached`] for the newest sample of a stream whose publisher died.
//! * [`clock`], [`shutdown`], [`logging`]: monotonic time for the cores, the stop signals,
//!   `tracing` with `RUST_LOG` and [`RateLimit`]ed warnings.

mod advanced;
pub mod args;
pub mod clock;
pub mod liveliness;
pub mod logging;
mod node;
pub mod params;
pub mod pubsub;
pub mod qos;
pub mod session;
pub mod shutdown;
pub mod subscription;

pub use advanced::{AdvancedSubscriber, AdvancedSubscription, Delivery, History, Keeper, Missed};
pub use args::{CommonArgs, Mode, ZenohArgs};
pub use clock::Clock;
pub use logging::{RateLimit, log_limited};
pub use node::Node;
pub use pubsub::{Caching, Latest, Publisher, RawPublisher, Received, Subscriber, SubscriberStats};
pub use qos::{Qos, Recovery};
pub use shutdown::shutdown_signal;
pub use subscription::{RawSample, Subscription};

/// Runs an async node on the multi-thread tokio runtime Zenoh needs (a current-thread runtime
/// panics inside `zenoh::open`). Two workers: the nodes are small. Zenoh's own pools follow
/// `ZENOH_RUNTIME`, which a binary sets first thing ([`zenoh_runtime_env::install_lean`]).
pub fn block_on<F: std::future::Future>(fut: F) -> anyhow::Result<F::Output> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the tokio runtime: {e}"))?;
    Ok(rt.block_on(fut))
}

/// Zenoh's own thread pools. Its default is six threads in five runtimes per process; an Omni
/// node moves a few hundred small messages a second, so all of Zenoh's work is handed over to
/// one runtime of one worker: fewer threads, fewer wake-ups, less idle CPU and memory. Set
/// `ZENOH_RUNTIME` yourself to override.
pub mod zenoh_runtime_env {
    pub const NAME: &str = "ZENOH_RUNTIME";
    pub const LEAN: &str = "(rx: (handover: app), acc: (handover: app), net: (handover: app), app: (worker_threads: 1))";

    /// Sets `ZENOH_RUNTIME` to [`LEAN`] unless the user set it (Zenoh reads it once, lazily).
    ///
    /// # Safety
    /// Changing the environment while another thread may read it is undefined behaviour
    /// (`setenv` can free what a concurrent `getenv` is reading). Call this before any thread
    /// exists: as the first statement of `main`.
    pub unsafe fn install_lean() {
        if std::env::var_os(NAME).is_none() {
            // SAFETY: the caller guarantees that this process has no other thread yet.
            unsafe { std::env::set_var(NAME, LEAN) };
        }
    }
}
