//! The emulator thread: the board's behaviour. It notices the port being opened and closed,
//! cuts frames with the firmware's parser, records and obeys motor commands, acks, and answers
//! the version request.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use super::pty::{Ready, bytes_to_read, poll_master, read_master};
use super::{EmulatorConfig, MotorListener, MotorRecord};
use crate::wire::{self, FirmwareParser, HostCommand, Value};

/// What the board has been told, shared with the [`Emulator`](super::Emulator) handle.
#[derive(Debug, Default)]
pub(super) struct State {
    pub(super) records: Vec<MotorRecord>,
    /// What each port runs at now (clamped, as the board obeys).
    pub(super) duties: BTreeMap<u8, i16>,
    pub(super) other_frames: u64,
    pub(super) version_requests: u64,
}

/// The emulator thread's state and counters, shared with the handle.
#[derive(Default)]
pub(super) struct Shared {
    state: Mutex<State>,
    /// Notified on every change of `state` and of `open`.
    pub(super) changed: Condvar,
    pub(super) openings: AtomicU64,
    pub(super) open: AtomicBool,
    /// 0: no link emulation.
    pub(super) link_baud: AtomicU32,
    pub(super) bytes: AtomicU64,
    /// Reads that found bytes waiting longer than the line lag (see `run`).
    pub(super) line_stalls: AtomicU64,
    pub(super) stop: AtomicBool,
}

impl Shared {
    pub(super) fn lock(&self) -> MutexGuard<'_, State> {
        // The emulator thread never panics while holding the lock; recover anyway.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The emulator thread: watch for the slave being opened, then cut and obey frames.
pub(super) fn serve(
    mut master: File,
    config: EmulatorConfig,
    shared: Arc<Shared>,
    mut listener: Option<MotorListener>,
) {
    let fd = master.as_raw_fd();
    shared.link_baud.store(config.link_baud.unwrap_or(0), Ordering::Relaxed);
    let mut parser = FirmwareParser::new();
    let mut open = false;
    let mut buf = [0u8; 256];
    let mut line_free_at = Instant::now();
    // Bytes found waiting are taken to have followed the previous ones back to back, unless
    // that would date them more than this before they were read (the thread was descheduled
    // while the line had in fact gone idle; a real line never stalls, this thread may).
    let line_lag = Duration::from_millis(100);
    // The last pass read bytes at the line's pace (so the line was busy up to line_free_at).
    let mut paced = false;
    while !shared.stop.load(Ordering::Relaxed) {
        let baud = shared.link_baud.load(Ordering::Relaxed);
        let byte_time = (baud > 0).then(|| Duration::from_secs_f64(wire::link_time_s(1, baud)));
        // Bytes already waiting followed the previous ones back to back on the line; bytes
        // that had to be waited for arrived when the wait ended.
        let waiting = open && bytes_to_read(fd) > 0;
        let ready = if waiting { Ready::Data } else { poll_master(fd, Duration::from_millis(10)) };
        match ready {
            Ready::HungUp => {
                paced = false;
                if open {
                    open = false;
                    shared.open.store(false, Ordering::Relaxed);
                    parser = FirmwareParser::new();
                    shared.changed.notify_all();
                }
                // The master reports the hang-up at once while nobody has the slave open; look
                // again shortly.
                std::thread::sleep(Duration::from_millis(1));
            }
            Ready::Nothing | Ready::Data if !open => {
                // No hang-up any more: someone opened the slave.
                open = true;
                paced = false;
                on_open(&mut master, &config, &shared, &mut listener);
            }
            Ready::Nothing => paced = false,
            Ready::Data => {
                // With link emulation, one frame at a time keeps arrival times accurate.
                let chunk = if byte_time.is_some() { wire::MOTOR_FRAME_LEN } else { buf.len() };
                let n = read_master(fd, &mut buf[..chunk]);
                if n == 0 {
                    continue;
                }
                let read_at = Instant::now();
                shared.bytes.fetch_add(n as u64, Ordering::Relaxed);
                let mut at = match byte_time {
                    Some(_) if waiting => {
                        if paced && read_at - line_lag > line_free_at {
                            // Straight after a paced read the line was busy: this thread was
                            // descheduled past the lag, and these bytes are dated late.
                            shared.line_stalls.fetch_add(1, Ordering::Relaxed);
                        }
                        line_free_at.max(read_at - line_lag)
                    }
                    _ => read_at,
                };
                for &c in &buf[..n] {
                    if let Some(t) = byte_time {
                        at += t;
                    }
                    let Some(frame) = parser.push(c) else { continue };
                    on_frame(frame.command(), at, &mut master, &config, &shared, &mut listener);
                }
                paced = byte_time.is_some();
                if byte_time.is_some() {
                    line_free_at = at;
                    // Read no further ahead than the line: the rest waits in the kernel queue.
                    let now = Instant::now();
                    if at > now {
                        std::thread::sleep(at - now);
                    }
                } else {
                    line_free_at = read_at;
                }
            }
        }
    }
}

/// The port was opened: a real board resets (motors off) and prints its banner.
fn on_open(
    master: &mut File,
    config: &EmulatorConfig,
    shared: &Shared,
    listener: &mut Option<MotorListener>,
) {
    shared.openings.fetch_add(1, Ordering::Relaxed);
    shared.open.store(true, Ordering::Relaxed);
    let ports: Vec<u8> = {
        let mut state = shared.lock();
        let ports = state.duties.keys().copied().collect();
        state.duties.values_mut().for_each(|d| *d = 0);
        ports
    };
    if let Some(l) = listener {
        let opening = shared.openings.load(Ordering::Relaxed);
        for port in ports {
            l(&MotorRecord { at: Instant::now(), port, duty: 0, opening });
        }
    }
    if let Some(version) = &config.firmware {
        let _ = master.write(&wire::banner(version));
    }
    shared.changed.notify_all();
}

fn on_frame(
    command: HostCommand,
    at: Instant,
    master: &mut File,
    config: &EmulatorConfig,
    shared: &Shared,
    listener: &mut Option<MotorListener>,
) {
    let opening = shared.openings.load(Ordering::Relaxed);
    match command {
        HostCommand::Motor { port, duty } => {
            let record = MotorRecord { at, port, duty, opening };
            {
                let mut state = shared.lock();
                state.records.push(record);
                state.duties.insert(port, duty.clamp(-wire::MAX_DUTY, wire::MAX_DUTY));
            }
            if let Some(l) = listener {
                l(&MotorRecord { duty: duty.clamp(-wire::MAX_DUTY, wire::MAX_DUTY), ..record });
            }
            if config.ack {
                let _ = master.write(&wire::ACK);
            }
        }
        HostCommand::GetVersion { idx } => {
            shared.lock().version_requests += 1;
            if let Some(version) = &config.firmware {
                let _ = master.write(&wire::reply_frame(idx, &Value::Text(version.clone())));
            }
        }
        HostCommand::Reset => {
            let mut state = shared.lock();
            state.other_frames += 1;
            state.duties.values_mut().for_each(|d| *d = 0);
            drop(state);
            if config.ack {
                let _ = master.write(&wire::ACK);
            }
        }
        HostCommand::Other { .. } => shared.lock().other_frames += 1,
    }
    shared.changed.notify_all();
}
