//! The serial shell around [`BridgeCore`]: owns the port, a timer thread that wakes when the
//! core asks (pacing, deadman, keepalive, reopening) and a reader thread per opened port (board
//! replies, and the first sign of an unplugged cable). No Zenoh here: commands come in through
//! [`SerialBridge`]'s methods, which write at once when the link can take it, and wheel states
//! go out through a callback.
//!
//! Stopping is always a zero on the wire: [`SerialBridge::shutdown`] (and drop) write zeros
//! and drain them before closing; [`install_panic_hook`] makes a panic anywhere in the process
//! write zeros through a duplicate of the port's file descriptor before the process ends.

use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use omni_mecanum::GateError;
use omni_megapi::wire::{self, BoardEvent, ReplyParser, Value};
use omni_protocol::{Twist2, Wheel};
use omni_runtime::Clock;
use serialport::{ClearBuffer, SerialPort, TTYPort};
use tracing::{debug, info, warn};

use crate::core::{BridgeCore, LinkState, WheelReport};

/// Called with every wheel state to publish (from the bridge's threads: keep it short).
pub type Publish = Box<dyn Fn(WheelReport) + Send + Sync>;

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
    last_open_warning: Option<Instant>,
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
        let _ = PANIC_ZEROS.set(zeros.clone());
        let shared = Arc::new(Shared {
            inner: Mutex::new(Inner {
                core,
                port: None,
                generation: 0,
                closed: false,
                last_open_warning: None,
            }),
            wake: Condvar::new(),
            clock,
            path: path.to_owned(),
            baud,
            publish,
            stats: BridgeStats::default(),
            zeros,
        });
        let timer = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("bridge-timer".into())
                .spawn(move || timer_loop(&shared))?
        };
        Ok(SerialBridge { shared, timer: Mutex::new(Some(timer)) })
    }

    /// A twist received at `received`. Written at once if the link can take it.
    pub fn twist(&self, twist: Twist2, received: Instant) -> Result<(), GateError> {
        self.input(|core, t| core.on_twist(twist, t), received).unwrap_or(Ok(()))
    }

    /// A `cmd/twist` sample that did not decode: the wheels stop.
    pub fn bad_command(&self, received: Instant) {
        self.input(|core, t| core.on_bad_command(t), received);
    }

    /// A raw duty for one wheel (refused unless calibration was allowed).
    pub fn wheel_duty(&self, wheel: Wheel, duty: i16, received: Instant) -> Result<(), GateError> {
        self.input(|core, t| core.on_wheel_duty(wheel, duty, t), received).unwrap_or(Ok(()))
    }

    /// Engage or release the e-stop; whether that changed anything (repeats do not).
    pub fn estop(&self, engaged: bool, reason: &str, received: Instant) -> bool {
        self.input(
            |core, _| {
                let was = core.estop_engaged();
                core.on_estop(engaged, reason);
                was != engaged
            },
            received,
        )
        .unwrap_or(false)
    }

    fn input<R>(&self, f: impl FnOnce(&mut BridgeCore, f64) -> R, received: Instant) -> Option<R> {
        let mut inner = self.shared.lock();
        if inner.closed {
            return None;
        }
        let r = f(&mut inner.core, self.shared.clock.at_s(received));
        service(&self.shared, &mut inner);
        drop(inner);
        self.shared.wake.notify_one();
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
                if let Some(mut open) = inner.port.take() {
                    // Twice: should the port hold half a frame, the firmware swallows the first
                    // zero frame into it (see wire::FirmwareParser); the rest are obeyed.
                    let zeros = [self.shared.zeros.as_slice(), &self.shared.zeros].concat();
                    match guarded_write(&mut open.port, &zeros).and_then(|()| open.port.flush()) {
                        Ok(()) => info!(why, "motors zeroed, port closed"),
                        Err(e) => warn!(why, "could not zero the motors on the way out: {e}"),
                    }
                    forget_panic_fd();
                }
                (self.shared.publish)(WheelReport::STOP);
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
        let sleep = Duration::from_secs_f64((wake - now).clamp(0.0, MAX_SLEEP.as_secs_f64()));
        inner = shared.wake.wait_timeout(inner, sleep).map(|(g, _)| g).unwrap_or_else(|p| {
            let (g, _) = p.into_inner();
            g
        });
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
        let queued = inner.port.as_ref().and_then(|p| p.port.bytes_to_write().ok());
        let step = inner.core.step(now, queued.map(|q| q as usize));
        if step.open {
            open_port(shared, inner, now);
            continue;
        }
        if let Some(update) = step.write {
            let Some(open) = inner.port.as_mut() else { return };
            match guarded_write(&mut open.port, &update.bytes) {
                Ok(()) => {
                    shared.stats.updates_written.fetch_add(1, Ordering::Relaxed);
                    shared
                        .stats
                        .bytes_written
                        .fetch_add(update.bytes.len() as u64, Ordering::Relaxed);
                    (shared.publish)(update.report);
                }
                Err(e) => {
                    link_lost(shared, inner, &format!("write failed: {e}"));
                    continue;
                }
            }
        } else if let Some(report) = step.publish {
            (shared.publish)(report);
        }
        return;
    }
}

fn open_port(shared: &Arc<Shared>, inner: &mut Inner, now_s: f64) {
    let path = shared.path.to_string_lossy();
    let opened = serialport::new(path.as_ref(), shared.baud)
        .timeout(IO_TIMEOUT)
        .open_native()
        .and_then(|port| {
            // Whatever the previous session left unread is stale.
            port.clear(ClearBuffer::Input)?;
            let reader = port.try_clone_native()?;
            Ok((port, reader))
        });
    match opened {
        Ok((port, reader)) => {
            inner.generation += 1;
            let generation = inner.generation;
            set_panic_fd(port.as_raw_fd());
            inner.port = Some(OpenPort { port, generation });
            inner.core.on_link_up(now_s);
            inner.last_open_warning = None;
            shared.stats.opens.fetch_add(1, Ordering::Relaxed);
            info!(port = %path, baud = shared.baud, "port open; zeroing the motors");
            let shared = shared.clone();
            let spawned = std::thread::Builder::new()
                .name("bridge-reader".into())
                .spawn(move || reader_loop(&shared, reader, generation));
            if let Err(e) = spawned {
                warn!("cannot start the port reader (board replies will not be logged): {e}");
            }
        }
        Err(e) => {
            inner.core.on_open_failed(now_s);
            let retry = match inner.core.link() {
                LinkState::Down { retry_at_s, .. } => retry_at_s - now_s,
                _ => 0.0,
            };
            if inner.last_open_warning.is_none_or(|t| t.elapsed() >= OPEN_WARN_EVERY) {
                inner.last_open_warning = Some(Instant::now());
                warn!(port = %path, "cannot open the port ({e}); retrying every <= {:.1} s", retry);
            } else {
                debug!(port = %path, "cannot open the port ({e}); retry in {retry:.2} s");
            }
        }
    }
}

/// The port went away: close it, tell the core (which retries), publish what the board was
/// last told (without a watchdog it keeps doing it).
fn link_lost(shared: &Shared, inner: &mut Inner, why: &str) {
    if inner.port.take().is_some() {
        forget_panic_fd();
        shared.stats.link_losses.fetch_add(1, Ordering::Relaxed);
        let report = inner.core.on_link_down(shared.clock.now_s());
        warn!(
            port = %shared.path.display(),
            "serial link lost ({why}); the board keeps its last duties {:?} until reconnected",
            report.duty
        );
        (shared.publish)(report);
    }
}

fn reader_loop(shared: &Arc<Shared>, mut port: TTYPort, generation: u64) {
    let mut parser = ReplyParser::new();
    let mut buf = [0u8; 256];
    loop {
        let result = port.read(&mut buf);
        {
            let inner = shared.lock();
            if inner.closed || inner.port.as_ref().is_none_or(|p| p.generation != generation) {
                return;
            }
        }
        match result {
            Ok(0) => {
                let mut inner = shared.lock();
                link_lost(shared, &mut inner, "end of file");
                drop(inner);
                shared.wake.notify_all();
                return;
            }
            Ok(n) => {
                for event in parser.feed(&buf[..n]) {
                    on_board_event(shared, event);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                let mut inner = shared.lock();
                if inner.port.as_ref().is_some_and(|p| p.generation == generation) {
                    link_lost(shared, &mut inner, &format!("read failed: {e}"));
                }
                drop(inner);
                shared.wake.notify_all();
                return;
            }
        }
    }
}

fn on_board_event(shared: &Shared, event: BoardEvent) {
    match event {
        BoardEvent::Ack => {
            shared.stats.acks.fetch_add(1, Ordering::Relaxed);
        }
        BoardEvent::Banner(version) => {
            info!(firmware = %version, "MegaPi booted (banner)");
        }
        BoardEvent::Reply { value: Value::Text(text), .. } => {
            info!(firmware = %wire::FirmwareVersion::new(&text), "MegaPi firmware version");
        }
        BoardEvent::Reply { idx, value } => debug!(idx, ?value, "MegaPi reply"),
        BoardEvent::Garbage(n) => debug!(bytes = n, "unparseable bytes from the MegaPi"),
    }
}

/// Every write to a port holds this; the panic hook takes it for good, so that nothing is
/// written after its zeros (the other threads run on while the panic is reported).
static PORT_WRITE: Mutex<()> = Mutex::new(());

fn guarded_write(port: &mut TTYPort, bytes: &[u8]) -> std::io::Result<()> {
    let _guard = PORT_WRITE.lock().unwrap_or_else(|p| p.into_inner());
    port.write_all(bytes)
}

/// The panic hook waits at most this long for a write in progress (a panic inside a write
/// would hold the lock forever).
const PANIC_LOCK_WAIT: Duration = Duration::from_millis(100);

/// A duplicate of the open port's descriptor, for the panic hook (-1: none).
static PANIC_FD: AtomicI32 = AtomicI32::new(-1);
static PANIC_ZEROS: OnceLock<Vec<u8>> = OnceLock::new();

fn set_panic_fd(fd: i32) {
    // SAFETY: dup of a descriptor we own; the duplicate is closed in forget_panic_fd.
    let dup = unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 0) };
    let old = PANIC_FD.swap(dup, Ordering::SeqCst);
    close_fd(old);
}

fn forget_panic_fd() {
    close_fd(PANIC_FD.swap(-1, Ordering::SeqCst));
}

fn close_fd(fd: i32) {
    if fd >= 0 {
        // SAFETY: a descriptor this module duplicated and nobody else holds.
        unsafe { libc::close(fd) };
    }
}

/// Makes any panic in the process write zeros to the open port and end the process (exit code
/// 101): a bridge that panicked may not keep the motors running on its last command. For the
/// node binary; tests that must survive their own failed assertions do not install it.
pub fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            // Stop every other writer first, for good: the process ends below.
            let deadline = Instant::now() + PANIC_LOCK_WAIT;
            let guard = loop {
                match PORT_WRITE.try_lock() {
                    Ok(g) => break Some(g),
                    Err(std::sync::TryLockError::Poisoned(p)) => break Some(p.into_inner()),
                    Err(std::sync::TryLockError::WouldBlock) if Instant::now() < deadline => {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    Err(std::sync::TryLockError::WouldBlock) => break None,
                }
            };
            std::mem::forget(guard);
            let fd = PANIC_FD.load(Ordering::SeqCst);
            if fd >= 0
                && let Some(zeros) = PANIC_ZEROS.get()
            {
                let twice = [zeros.as_slice(), zeros].concat();
                // SAFETY: writes our own buffer to a descriptor we duplicated; no locks, no
                // allocation beyond the one above, so it works whatever state the panic left.
                unsafe {
                    libc::write(fd, twice.as_ptr().cast(), twice.len());
                    libc::tcdrain(fd);
                }
            }
            previous(info);
            eprintln!("motor bridge panicked: motors zeroed, exiting");
            std::process::exit(101);
        }));
    });
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex as StdMutex;

    use omni_mecanum::{RobotConfig, SafetyGate};
    use omni_megapi::emulator::{Emulator, EmulatorConfig, MotorRecord};

    use super::*;
    use crate::core::BridgeConfig;

    const TIMEOUT: Duration = Duration::from_secs(5);

    fn bridge(path: &Path) -> (SerialBridge, Arc<StdMutex<Vec<WheelReport>>>) {
        let robot = RobotConfig::seed();
        let gate = SafetyGate::new(robot.drive_model(), robot.safety);
        let clock = Clock::new();
        let config = BridgeConfig { settle_s: 0.0, ..BridgeConfig::default() };
        let core = BridgeCore::new(gate, config, clock.now_s());
        let reports = Arc::new(StdMutex::new(Vec::new()));
        let sink = reports.clone();
        let publish: Publish = Box::new(move |r| sink.lock().unwrap().push(r));
        (SerialBridge::start(core, path, 115_200, clock, publish).unwrap(), reports)
    }

    fn last_four(records: &[MotorRecord]) -> Vec<(u8, i16)> {
        records.iter().rev().take(4).rev().map(|r| (r.port, r.duty)).collect()
    }

    #[test]
    fn zeroes_on_open_drives_and_zeroes_on_shutdown() {
        let emu = Emulator::start(EmulatorConfig::default()).unwrap();
        let (bridge, reports) = bridge(emu.path());
        let (ok, records) = emu.wait_for(TIMEOUT, |r| r.len() >= 4);
        assert!(ok, "{records:?}");
        assert_eq!(last_four(&records[..4]), vec![(3, 0), (2, 0), (11, 0), (10, 0)]);
        bridge.twist(Twist2::new(0.2, 0.0, 0.0), Instant::now()).unwrap();
        let (ok, _) = emu.wait_for(TIMEOUT, |r| r.iter().any(|m| m.duty == 46));
        assert!(ok);
        bridge.shutdown("test");
        let zeros = vec![(3, 0), (2, 0), (11, 0), (10, 0)];
        let (ok, records) = emu.wait_for(TIMEOUT, |r| last_four(r) == zeros);
        assert!(ok, "{records:?}");
        let reports = reports.lock().unwrap();
        assert!(reports.iter().any(|r| r.duty == [46; 4]));
        assert_eq!(reports.last(), Some(&WheelReport::STOP));
        assert!(bridge.stats().acks.load(Ordering::Relaxed) > 0, "acks are read");
    }

    #[test]
    fn reconnects_to_a_new_board_and_zeroes_first() {
        let dir = std::env::temp_dir().join(format!("omni-serial-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("ttyMEGAPI");
        let config = EmulatorConfig { link_path: Some(link.clone()), ..EmulatorConfig::default() };
        let first = Emulator::start(config.clone()).unwrap();
        let (bridge, _) = bridge(&link);
        assert!(first.wait_for(TIMEOUT, |r| r.len() >= 4).0);
        // Keep a twist alive all along.
        let keep = |b: &SerialBridge| b.twist(Twist2::new(0.2, 0.0, 0.0), Instant::now()).unwrap();
        keep(&bridge);
        assert!(first.wait_for(TIMEOUT, |r| r.iter().any(|m| m.duty == 46)).0);
        drop(first);
        let deadline = Instant::now() + TIMEOUT;
        while !matches!(bridge.link(), LinkState::Down { .. }) && Instant::now() < deadline {
            keep(&bridge);
            std::thread::yield_now();
        }
        assert!(matches!(bridge.link(), LinkState::Down { .. }));
        let second = Emulator::start(config).unwrap();
        let deadline = Instant::now() + TIMEOUT;
        let driving = |r: &[MotorRecord]| r.len() >= 8 && r.iter().any(|m| m.duty == 46);
        while !driving(&second.records()) && Instant::now() < deadline {
            keep(&bridge);
            second.wait_for(Duration::from_millis(20), |r| !r.is_empty());
        }
        let records = second.records();
        assert!(records.len() >= 8, "{records:?}");
        assert_eq!(last_four(&records[..4]), vec![(3, 0), (2, 0), (11, 0), (10, 0)]);
        assert!(records.iter().any(|m| m.duty == 46), "then it drives again");
        assert_eq!(bridge.stats().link_losses.load(Ordering::Relaxed), 1);
        drop(bridge);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
