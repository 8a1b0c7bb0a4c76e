//! The serial shell around [`BridgeCore`]: owns the port, a timer thread that wakes when the
//! core asks (pacing, deadman, keepalive, reopening) and a reader thread per opened port (board
//! replies, and the first sign of an unplugged cable). No Zenoh here: commands come in through
//! [`SerialBridge`]'s methods, which write at once when the link can take it, and wheel states
//! go out through a callback.
//!
//! A command's path is short on purpose: lock, core, one `write(2)`, then the bookkeeping (the
//! state to publish, a look at the kernel queue, waking the timer only if the core now wants
//! to be woken earlier than the timer planned).
//!
//! Stopping is always a zero on the wire: [`SerialBridge::shutdown`] (and drop) write zeros
//! and drain them before closing; [`install_panic_hook`] makes a panic anywhere in the process
//! write zeros through a duplicate of the port before the process ends.

mod port;
mod zeros;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use omni_mecanum::{GateError, Heard};
use omni_megapi::wire;
use omni_protocol::{BridgeStatus, Twist2, Wheel};
use omni_runtime::{Clock, RateLimit};
use serialport::{SerialPort, TTYPort};
use tracing::{info, warn};

use crate::core::{BridgeCore, LinkState, WheelReport};

pub use zeros::install_panic_hook;

/// Called with every wheel state to publish (from the bridge's threads: keep it short).
pub type Publish = Box<dyn Fn(Report) + Send + Sync>;

/// What the bridge publishes.
#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    /// `state/wheels`.
    Wheels(WheelReport),
    /// `state/bridge`.
    Status(BridgeStatus),
}

/// Reads give up after this long so the reader notices a replaced port; writes wait at most
/// this long for room (the pacing means there always is, on a healthy link).
const IO_TIMEOUT: Duration = Duration::from_millis(100);
/// The timer thread never sleeps longer than this (a safety net, not a mechanism).
const MAX_SLEEP: Duration = Duration::from_millis(500);
/// Failed opens are logged at warn level at most this often.
const OPEN_WARN_EVERY: Duration = Duration::from_secs(10);

/// Counters for tests and logs.
#[derive(Debug, Default)]
pub struct BridgeStats {
    pub updates_written: AtomicU64,
    pub bytes_written: AtomicU64,
    pub acks: AtomicU64,
    pub opens: AtomicU64,
    pub link_losses: AtomicU64,
}

struct OpenPort {
    port: TTYPort,
    generation: u64,
}

struct Inner {
    core: BridgeCore,
    port: Option<OpenPort>,
    generation: u64,
    closed: bool,
    /// When the timer thread will wake unless notified, seconds on the clock.
    timer_wake_s: f64,
}

struct Shared {
    inner: Mutex<Inner>,
    wake: Condvar,
    clock: Clock,
    path: PathBuf,
    baud: u32,
    publish: Publish,
    stats: BridgeStats,
    /// Four zero frames for the wired ports, written on every way out.
    zeros: Vec<u8>,
    /// The generation of the open port (0: none) and whether the bridge stopped, for the
    /// reader thread, which wakes on every ack and need not take the lock to know it is stale.
    live_generation: AtomicU64,
    closed: AtomicBool,
    open_warnings: RateLimit,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock ends the process (the panic hook), so a poisoned lock
        // is only seen in tests; the core is still consistent (it does no I/O).
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The running bridge: a port (reopened whenever it goes away) driven by a core.
pub struct SerialBridge {
    shared: Arc<Shared>,
    timer: Mutex<Option<JoinHandle<()>>>,
}

impl SerialBridge {
    /// Starts serving `path` at `baud`; the port is opened (and reopened) by the timer thread,
    /// so this returns at once even if the port is not there yet.
    pub fn start(
        core: BridgeCore,
        path: &Path,
        baud: u32,
        clock: Clock,
        publish: Publish,
    ) -> std::io::Result<SerialBridge> {
        let commands = core.model().motor_commands([0; 4]);
        let zeros = wire::motor_update(&commands).to_vec();
        zeros::set_panic_zeros(&zeros);
        let shared = Arc::new(Shared {
            inner: Mutex::new(Inner {
                core,
                port: None,
                generation: 0,
                closed: false,
                timer_wake_s: f64::NEG_INFINITY,
            }),
            wake: Condvar::new(),
            clock,
            path: path.to_owned(),
            baud,
            publish,
            stats: BridgeStats::default(),
            zeros,
            live_generation: AtomicU64::new(0),
            closed: AtomicBool::new(false),
            open_warnings: RateLimit::new(OPEN_WARN_EVERY),
        });
        let timer = {
            let shared = shared.clone();
            std::thread::Builder::new().name("bridge-timer".into()).spawn(move || {
                match omni_megapi::realtime::make_this_thread_realtime() {
                    Ok(()) => info!("the deadman and pacing timer runs at real-time priority"),
                    Err(e) => warn!(
                        "the deadman and pacing timer runs at normal priority ({e}): under load \
                             it can fire late; give the bridge CAP_SYS_NICE or LimitRTPRIO={}",
                        omni_megapi::realtime::PRIORITY
                    ),
                }
                timer_loop(&shared)
            })?
        };
        Ok(SerialBridge { shared, timer: Mutex::new(Some(timer)) })
    }

    /// A twist received at `received`. Written at once if the link can take it.
    /// A raw sample from `cmd/**` (see [`BridgeCore::on_sample`]); `None` once shut down.
    pub fn sample(
        &self,
        topic: &str,
        encoding: &str,
        payload: &[u8],
        received: Instant,
    ) -> Option<Heard> {
        self.input(|core, t| core.on_sample(topic, encoding, payload, t), received)
    }

    /// A decoded twist from `source` (benchmarks and tests; the node uses
    /// [`SerialBridge::sample`]).
    pub fn twist(&self, source: &str, twist: Twist2, received: Instant) -> Result<(), GateError> {
        self.input(|core, t| core.on_twist(source, twist, t), received).unwrap_or(Ok(()))
    }

    pub fn wheel_duty(&self, wheel: Wheel, duty: i16, received: Instant) -> Result<(), GateError> {
        self.input(|core, t| core.on_wheel_duty(wheel, duty, t), received).unwrap_or(Ok(()))
    }

    /// Engages the e-stop; whether it was not latched before.
    pub fn engage(&self, reason: &str, received: Instant) -> bool {
        self.input(|core, _| core.engage(reason), received).unwrap_or(false)
    }

    /// Releases the e-stop; whether it was latched.
    pub fn release(&self, received: Instant) -> bool {
        self.input(|core, _| core.release(), received).unwrap_or(false)
    }

    /// Runtime parameters ([`BridgeCore::set_params`]), taken at the timer's next wake-up.
    pub fn set_params(&self, params: &crate::BridgeParams) {
        self.input(|core, _| core.set_params(params), Instant::now());
    }

    /// Whether the wheels are told to turn now.
    pub fn moving(&self) -> bool {
        self.shared.lock().core.report().duty != [0; 4]
    }

    /// Whether the e-stop is latched.
    pub fn estop(&self) -> Option<String> {
        self.shared.lock().core.gate().estop().map(str::to_owned)
    }

    fn input<R>(&self, f: impl FnOnce(&mut BridgeCore, f64) -> R, received: Instant) -> Option<R> {
        let mut inner = self.shared.lock();
        if inner.closed {
            return None;
        }
        let r = f(&mut inner.core, self.shared.clock.at_s(received));
        service(&self.shared, &mut inner);
        // The timer sleeps until the core's last wake time; wake it only if the core wants to
        // be woken earlier now (a command the pacing held back): a write moves it later.
        let now_s = self.shared.clock.now_s();
        let earlier = inner.core.next_wake_s(now_s) < inner.timer_wake_s;
        drop(inner);
        if earlier {
            self.shared.wake.notify_one();
        }
        Some(r)
    }

    pub fn link(&self) -> LinkState {
        self.shared.lock().core.link()
    }

    pub fn stats(&self) -> &BridgeStats {
        &self.shared.stats
    }

    /// Zeroes the motors (written and drained whatever the pacing says), closes the port and
    /// stops. Nothing is written after this.
    pub fn shutdown(&self, why: &str) {
        {
            let mut inner = self.shared.lock();
            if !inner.closed {
                inner.closed = true;
                self.shared.closed.store(true, Ordering::SeqCst);
                if let Some(mut open) = inner.port.take() {
                    // Twice: should the port hold half a frame, the firmware swallows the first
                    // zero frame into it (see wire::FirmwareParser); the rest are obeyed.
                    let zeros = [self.shared.zeros.as_slice(), &self.shared.zeros].concat();
                    match zeros::guarded_write(&mut open.port, &zeros)
                        .and_then(|()| open.port.flush())
                    {
                        Ok(()) => info!(why, "motors zeroed, port closed"),
                        Err(e) => warn!(why, "could not zero the motors on the way out: {e}"),
                    }
                    zeros::forget_panic_port();
                }
                let now_s = self.shared.clock.now_s();
                let report =
                    WheelReport { duty: [0; 4], omega: [0.0; 4], ..inner.core.report_at(now_s) };
                (self.shared.publish)(Report::Wheels(report));
                inner.core.on_close();
                (self.shared.publish)(Report::Status(inner.core.status(now_s)));
            }
        }
        self.shared.wake.notify_all();
        let timer =
            self.timer.lock().map(|mut t| t.take()).unwrap_or_else(|p| p.into_inner().take());
        if let Some(t) = timer {
            let _ = t.join();
        }
    }
}

/// `omni motor-bridge --zero-and-exit`: opens the port (exclusively, as the bridge does),
/// writes zero to all four motors twice and waits until the bytes are on the wire. systemd's
/// `ExecStopPost=` runs it after the bridge is gone however it went (SIGKILL and the OOM
/// killer included), so the board never keeps the last duties of a dead bridge.
pub fn write_zeros(
    path: &Path,
    baud: u32,
    model: &omni_mecanum::DriveModel,
) -> std::io::Result<()> {
    let zeros = wire::motor_update(&model.motor_commands([0; 4]));
    let mut port = port::open_exclusive(path, baud, IO_TIMEOUT)?;
    port.write_all(&[zeros.as_slice(), zeros.as_slice()].concat())?;
    // tcdrain: returns once the bytes have left.
    port.flush()
}

impl Drop for SerialBridge {
    fn drop(&mut self) {
        self.shutdown("stopping");
    }
}

fn timer_loop(shared: &Arc<Shared>) {
    let mut inner = shared.lock();
    loop {
        if inner.closed {
            return;
        }
        service(shared, &mut inner);
        let now = shared.clock.now_s();
        let wake = inner.core.next_wake_s(now);
        let sleep = (wake - now).clamp(0.0, MAX_SLEEP.as_secs_f64());
        inner.timer_wake_s = now + sleep;
        inner = shared
            .wake
            .wait_timeout(inner, Duration::from_secs_f64(sleep))
            .map(|(g, _)| g)
            .unwrap_or_else(|p| {
                let (g, _) = p.into_inner();
                g
            });
        // Awake (and holding the lock): inputs need not notify until the next sleep.
        inner.timer_wake_s = f64::INFINITY;
    }
}

/// Does what the core says until it has nothing more to do right now.
fn service(shared: &Arc<Shared>, inner: &mut Inner) {
    if inner.closed {
        return;
    }
    // Each round either opens, writes or publishes; a few rounds cover open -> zero.
    for _ in 0..4 {
        let now = shared.clock.now_s();
        let queued = match &inner.port {
            Some(p) if inner.core.wants_kernel_queue(now) => p.port.bytes_to_write().ok(),
            _ => None,
        };
        let step = inner.core.step(now, queued.map(|q| q as usize));
        if step.open {
            port::open(shared, inner, now);
            continue;
        }
        if let Some(update) = step.write {
            let Some(open) = inner.port.as_mut() else { return };
            match zeros::guarded_write(&mut open.port, &update.bytes) {
                Ok(()) => {
                    // The bytes are on their way: now the bookkeeping.
                    if let Some(late_s) = inner.core.on_write_done(shared.clock.now_s()) {
                        info!(
                            "deadman: no fresh command, motors zeroed {:.1} ms after the deadline",
                            late_s * 1e3
                        );
                    }
                    if let Ok(q) = open.port.bytes_to_write() {
                        inner.core.observe_kernel_queue(shared.clock.now_s(), q as usize);
                    }
                    shared.stats.updates_written.fetch_add(1, Ordering::Relaxed);
                    shared
                        .stats
                        .bytes_written
                        .fetch_add(update.bytes.len() as u64, Ordering::Relaxed);
                    if let Some(report) = step.publish {
                        (shared.publish)(Report::Wheels(report));
                    }
                }
                Err(e) => {
                    port::link_lost(shared, inner, &format!("write failed: {e}"));
                    continue;
                }
            }
        } else if let Some(report) = step.publish {
            (shared.publish)(Report::Wheels(report));
        }
        if let Some(status) = step.status {
            (shared.publish)(Report::Status(status));
        }
        return;
    }
}

#[cfg(test)]
mod tests;
