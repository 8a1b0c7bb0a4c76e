//! A MegaPi on a pseudo-terminal: the bridge opens the emulator's slave path as if it were
//! `/dev/ttyUSB0`. It cuts frames with the firmware's own parser, records every motor command
//! with its arrival time, acks like firmware 0e.01.018, answers the version request, prints the
//! boot banner each time the port is opened (a real board resets then), and can read at the baud
//! rate so that a bridge writing faster than a real link would fills the kernel queue exactly
//! as it would on the robot.
//!
//! Dropping the [`Emulator`] closes the master side: for the bridge, the USB cable was pulled.

mod board;
mod pty;

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::wire;
use board::Shared;

/// How the emulated board behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// The version it reports; `None`: no banner and no version reply.
    pub firmware: Option<String>,
    /// Ack each run command with `ff 55 0d 0a` (firmware 0e.01.018 does; older ones do not).
    pub ack: bool,
    /// Read the port no faster than this baud rate (8N1), like a real link; `None`: as fast as
    /// the bytes come.
    pub link_baud: Option<u32>,
    /// Also make this path a symlink to the slave, so a replacement emulator can appear at the
    /// same path (an unplugged board plugged back in).
    pub link_path: Option<PathBuf>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            firmware: Some(wire::FIRMWARE_VERSION.to_owned()),
            ack: true,
            link_baud: None,
            link_path: None,
        }
    }
}

/// One motor command as the board received it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MotorRecord {
    /// When its last byte arrived (with link emulation: when it would have, at the baud rate).
    pub at: Instant,
    pub port: u8,
    /// As sent; the firmware obeys it clamped to +-255.
    pub duty: i16,
    /// How many times the port had been opened when it arrived (1 for the first opening).
    pub opening: u64,
}

/// Something for the plant: the board now runs `port` at `duty` (clamped), from `at`.
pub type MotorListener = Box<dyn FnMut(&MotorRecord) + Send>;

/// Why the emulator could not start.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("cannot open a pseudo-terminal")]
    Pty(#[source] io::Error),
    #[error("cannot point {} at the pseudo-terminal", link.display())]
    Link {
        link: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("cannot start the emulator thread")]
    Thread(#[source] io::Error),
}

/// A running emulated MegaPi.
pub struct Emulator {
    slave: PathBuf,
    link_path: Option<PathBuf>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Emulator {
    /// Opens a pty pair and starts serving its master side.
    pub fn start(config: EmulatorConfig) -> Result<Emulator, EmulatorError> {
        Self::start_with(config, None)
    }

    /// As [`Emulator::start`], calling `listener` for every motor command obeyed.
    pub fn start_with(
        config: EmulatorConfig,
        listener: Option<MotorListener>,
    ) -> Result<Emulator, EmulatorError> {
        let (master, slave_path) = pty::open_pty().map_err(EmulatorError::Pty)?;
        if let Some(link) = &config.link_path {
            replace_symlink(&slave_path, link)
                .map_err(|source| EmulatorError::Link { link: link.clone(), source })?;
        }
        let shared = Arc::new(Shared::default());
        let thread = {
            let shared = shared.clone();
            let config = config.clone();
            std::thread::Builder::new()
                .name("megapi-emulator".into())
                .spawn(move || {
                    // Best effort: frames are timestamped on time even beside a build.
                    let _ = crate::realtime::make_this_thread_realtime();
                    board::serve(master, config, shared, listener)
                })
                .map_err(EmulatorError::Thread)?
        };
        Ok(Emulator {
            slave: slave_path,
            link_path: config.link_path,
            shared,
            thread: Some(thread),
        })
    }

    /// The path to give the bridge: the symlink if one was asked for, else the slave.
    pub fn path(&self) -> &Path {
        self.link_path.as_deref().unwrap_or(&self.slave)
    }

    /// The pty's slave device, e.g. `/dev/pts/5`.
    pub fn slave_path(&self) -> &Path {
        &self.slave
    }

    /// Every motor command received so far.
    pub fn records(&self) -> Vec<MotorRecord> {
        self.shared.lock().records.clone()
    }

    /// What each port runs at now.
    pub fn duties(&self) -> BTreeMap<u8, i16> {
        self.shared.lock().duties.clone()
    }

    /// How many times the port has been opened.
    pub fn openings(&self) -> u64 {
        self.shared.openings.load(Ordering::Relaxed)
    }

    /// Bytes received in all.
    pub fn bytes_received(&self) -> u64 {
        self.shared.bytes.load(Ordering::Relaxed)
    }

    /// With link emulation: how often the emulator thread, reading a busy line, was descheduled
    /// for longer than it lets the line lag (100 ms; a loaded machine). The bytes after each
    /// such stall are dated later than a real line would deliver them, so timing figures taken
    /// across one are not the line's.
    pub fn line_stalls(&self) -> u64 {
        self.shared.line_stalls.load(Ordering::Relaxed)
    }

    /// Frames that were not motor commands (garbage the firmware parser cut out, resets).
    pub fn other_frames(&self) -> u64 {
        self.shared.lock().other_frames
    }

    /// How many version requests the board has received.
    pub fn version_requests(&self) -> u64 {
        self.shared.lock().version_requests
    }

    /// Waits until `done` holds for the records (checked on each new command), or `timeout`
    /// passes; returns the records either way and whether `done` held.
    pub fn wait_for(
        &self,
        timeout: Duration,
        mut done: impl FnMut(&[MotorRecord]) -> bool,
    ) -> (bool, Vec<MotorRecord>) {
        let deadline = Instant::now() + timeout;
        let mut state = self.shared.lock();
        loop {
            if done(&state.records) {
                return (true, state.records.clone());
            }
            let now = Instant::now();
            if now >= deadline {
                return (false, state.records.clone());
            }
            state = self
                .shared
                .changed
                .wait_timeout(state, deadline - now)
                .map(|(s, _)| s)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }

    /// Starts or stops reading at a baud rate (see [`EmulatorConfig::link_baud`]).
    pub fn set_link_baud(&self, baud: Option<u32>) {
        self.shared.link_baud.store(baud.unwrap_or(0), Ordering::Relaxed);
    }

    /// Whether someone has the port open now.
    pub fn is_open(&self) -> bool {
        self.shared.open.load(Ordering::Relaxed)
    }

    /// Waits until the port has been closed (the emulator noticed the hang-up).
    pub fn wait_for_close(&self, timeout: Duration) -> bool {
        self.wait_until(timeout, |e| !e.is_open())
    }

    /// Waits until the port has been opened `n` times.
    pub fn wait_for_openings(&self, n: u64, timeout: Duration) -> bool {
        self.wait_until(timeout, |e| e.openings() >= n)
    }

    /// Waits (woken by the emulator thread, polling every 20 ms at most) until `done` holds;
    /// false on timeout.
    fn wait_until(&self, timeout: Duration, done: impl Fn(&Self) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        let mut state = self.shared.lock();
        loop {
            if done(self) {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            state = self
                .shared
                .changed
                .wait_timeout(state, (deadline - now).min(Duration::from_millis(20)))
                .map(|(s, _)| s)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        // Remove the symlink only if it is still ours (a replacement may have taken it).
        if let Some(link) = &self.link_path
            && std::fs::read_link(link).is_ok_and(|target| target == self.slave)
        {
            let _ = std::fs::remove_file(link);
        }
    }
}

/// Points `link` at `target`, replacing whatever was there in one rename.
fn replace_symlink(target: &Path, link: &Path) -> io::Result<()> {
    let tmp = link.with_extension(format!("tmp{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)?;
    std::fs::rename(&tmp, link)
}
