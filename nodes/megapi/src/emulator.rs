//! A MegaPi on a pseudo-terminal: the bridge opens the emulator's slave path as if it were
//! `/dev/ttyUSB0`. It cuts frames with the firmware's own parser, records every motor command
//! with its arrival time, acks like firmware 0e.01.018, answers the version request, prints the
//! boot banner each time the port is opened (a real board resets then), and can read at the baud
//! rate so that a bridge writing faster than a real link would fills the kernel queue exactly
//! as it would on the robot.
//!
//! Dropping the [`Emulator`] closes the master side: for the bridge, the USB cable was pulled.

use std::collections::BTreeMap;
use std::ffi::CStr;
use std::fs::File;
use std::io::{self, Write};
use std::os::fd::{AsRawFd, FromRawFd};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::wire::{self, FirmwareParser, HostCommand, Value};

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

#[derive(Debug, Default)]
struct State {
    records: Vec<MotorRecord>,
    /// What each port runs at now (clamped, as the board obeys).
    duties: BTreeMap<u8, i16>,
    other_frames: u64,
    version_requests: u64,
}

#[derive(Default)]
struct Shared {
    state: Mutex<State>,
    changed: Condvar,
    openings: AtomicU64,
    open: AtomicBool,
    /// 0: no link emulation.
    link_baud: AtomicU32,
    bytes: AtomicU64,
    stop: AtomicBool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // The emulator thread never panics while holding the lock; recover anyway.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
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
    pub fn start(config: EmulatorConfig) -> io::Result<Emulator> {
        Self::start_with(config, None)
    }

    /// As [`Emulator::start`], calling `listener` for every motor command obeyed.
    pub fn start_with(
        config: EmulatorConfig,
        listener: Option<MotorListener>,
    ) -> io::Result<Emulator> {
        let (master, slave_path) = open_pty()?;
        if let Some(link) = &config.link_path {
            replace_symlink(&slave_path, link)?;
        }
        let shared = Arc::new(Shared::default());
        let thread = {
            let shared = shared.clone();
            let config = config.clone();
            std::thread::Builder::new()
                .name("megapi-emulator".into())
                .spawn(move || serve(master, config, shared, listener))?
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

    /// Frames that were not motor commands (garbage the firmware parser cut out, resets).
    pub fn other_frames(&self) -> u64 {
        self.shared.lock().other_frames
    }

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

fn os_result(r: libc::c_int) -> io::Result<libc::c_int> {
    if r < 0 { Err(io::Error::last_os_error()) } else { Ok(r) }
}

/// A pty pair: the master (non-blocking: replies to a host that does not read are lost, as on
/// a real UART, and never stall the emulator) and the slave's path. Both are opened
/// close-on-exec, so processes started later (the bridge itself, in tests) do not inherit the
/// master and keep the "cable" plugged in after the emulator is gone. The slave is set to raw
/// mode (no echo) and closed again: the master then reports a hang-up until someone opens the
/// slave, which is how the emulator notices the bridge opening (and closing) the port.
fn open_pty() -> io::Result<(File, PathBuf)> {
    let flags = libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC | libc::O_NONBLOCK;
    // SAFETY: plain libc calls on a descriptor this function owns; `File` takes ownership.
    let master = unsafe { File::from_raw_fd(os_result(libc::posix_openpt(flags))?) };
    let fd = master.as_raw_fd();
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: `name` is a writable buffer of the length given.
    unsafe {
        os_result(libc::grantpt(fd))?;
        os_result(libc::unlockpt(fd))?;
        if libc::ptsname_r(fd, name.as_mut_ptr(), name.len()) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    // SAFETY: ptsname_r wrote a NUL-terminated string into `name`.
    let path = unsafe { CStr::from_ptr(name.as_ptr()) };
    let path = PathBuf::from(path.to_string_lossy().into_owned());
    let slave = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(&path)?;
    let mut termios = std::mem::MaybeUninit::<libc::termios>::uninit();
    // SAFETY: tcgetattr fills the termios it is given; cfmakeraw and tcsetattr use it.
    unsafe {
        os_result(libc::tcgetattr(slave.as_raw_fd(), termios.as_mut_ptr()))?;
        let mut termios = termios.assume_init();
        libc::cfmakeraw(&mut termios);
        os_result(libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &termios))?;
    }
    drop(slave);
    Ok((master, path))
}

/// Points `link` at `target`, replacing whatever was there in one rename.
fn replace_symlink(target: &Path, link: &Path) -> io::Result<()> {
    let tmp = link.with_extension(format!("tmp{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)?;
    std::fs::rename(&tmp, link)
}

/// What `poll` says about the master side.
enum Ready {
    Data,
    /// Nobody has the slave open.
    HungUp,
    Nothing,
}

fn poll_master(fd: i32, timeout: Duration) -> Ready {
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: one valid pollfd, its count, a timeout.
    let n = unsafe { libc::poll(&mut pfd, 1, ms) };
    if n <= 0 {
        return Ready::Nothing;
    }
    if pfd.revents & libc::POLLIN != 0 {
        Ready::Data
    } else if pfd.revents & (libc::POLLHUP | libc::POLLERR) != 0 {
        Ready::HungUp
    } else {
        Ready::Nothing
    }
}

fn bytes_to_read(fd: i32) -> libc::c_int {
    let mut n: libc::c_int = 0;
    // SAFETY: FIONREAD writes one int.
    let r = unsafe { libc::ioctl(fd, libc::FIONREAD, &mut n) };
    if r < 0 { 0 } else { n }
}

fn read_master(fd: i32, buf: &mut [u8]) -> usize {
    // SAFETY: writes at most buf.len() bytes into buf.
    let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    usize::try_from(n).unwrap_or(0)
}

/// The emulator thread: watch for the slave being opened, then cut and obey frames.
fn serve(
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
    while !shared.stop.load(Ordering::Relaxed) {
        let baud = shared.link_baud.load(Ordering::Relaxed);
        let byte_time = (baud > 0).then(|| Duration::from_secs_f64(wire::link_time_s(1, baud)));
        // Bytes already waiting followed the previous ones back to back on the line; bytes
        // that had to be waited for arrived when the wait ended.
        let waiting = open && bytes_to_read(fd) > 0;
        let ready = if waiting { Ready::Data } else { poll_master(fd, Duration::from_millis(10)) };
        match ready {
            Ready::HungUp => {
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
                on_open(&mut master, &config, &shared, &mut listener);
            }
            Ready::Nothing => {}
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
                    Some(_) if waiting => line_free_at.max(read_at - line_lag),
                    _ => read_at,
                };
                for &c in &buf[..n] {
                    if let Some(t) = byte_time {
                        at += t;
                    }
                    let Some(frame) = parser.push(c) else { continue };
                    on_frame(frame.command(), at, &mut master, &config, &shared, &mut listener);
                }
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

#[cfg(test)]
mod tests {
    use std::io::Read;

    use serialport::TTYPort;

    use super::*;
    use crate::wire::{BoardEvent, FirmwareVersion, ReplyParser};

    const TIMEOUT: Duration = Duration::from_secs(5);

    fn open(path: &Path) -> TTYPort {
        serialport::new(path.to_string_lossy(), wire::DEFAULT_BAUD)
            .timeout(Duration::from_millis(100))
            .open_native()
            .unwrap()
    }

    /// Reads board events until `n` have arrived (or the timeout).
    fn read_events(port: &mut TTYPort, n: usize) -> Vec<BoardEvent> {
        let mut parser = ReplyParser::new();
        let mut events = Vec::new();
        let deadline = Instant::now() + TIMEOUT;
        let mut buf = [0u8; 256];
        while events.len() < n && Instant::now() < deadline {
            if let Ok(k) = port.read(&mut buf) {
                events.extend(parser.feed(&buf[..k]));
            }
        }
        events
    }

    #[test]
    fn records_frames_acks_and_banners() {
        let emu = Emulator::start(EmulatorConfig::default()).unwrap();
        let mut port = open(emu.path());
        assert_eq!(
            read_events(&mut port, 1),
            vec![BoardEvent::Banner(FirmwareVersion::new("0e.01.018"))]
        );
        port.write_all(&wire::motor_update(&[(11, -50), (2, 50), (3, 300), (10, 0)])).unwrap();
        port.write_all(&wire::version_request(4)).unwrap();
        let (ok, records) = emu.wait_for(TIMEOUT, |r| r.len() == 4);
        assert!(ok);
        let got: Vec<(u8, i16, u64)> =
            records.iter().map(|r| (r.port, r.duty, r.opening)).collect();
        assert_eq!(got, vec![(11, -50, 1), (2, 50, 1), (3, 300, 1), (10, 0, 1)]);
        assert_eq!(emu.duties().get(&3), Some(&255), "the firmware clamps");
        let events = read_events(&mut port, 5);
        assert!(events[..4].iter().all(|e| *e == BoardEvent::Ack), "{events:?}");
        assert_eq!(events[4], BoardEvent::Reply { idx: 4, value: Value::Text("0e.01.018".into()) });
        assert_eq!(emu.openings(), 1);
    }

    #[test]
    fn reopening_resets_the_board() {
        let emu = Emulator::start(EmulatorConfig::default()).unwrap();
        let mut port = open(emu.path());
        port.write_all(&wire::motor_frame(2, 80)).unwrap();
        assert!(emu.wait_for(TIMEOUT, |r| r.len() == 1).0);
        assert_eq!(read_events(&mut port, 2).len(), 2, "banner and ack");
        drop(port);
        assert!(emu.wait_for_close(TIMEOUT));
        // Opened again: a reset board runs nothing, and prints its banner again.
        let mut port = open(emu.path());
        assert!(emu.wait_for_openings(2, TIMEOUT));
        assert_eq!(emu.duties().get(&2), Some(&0));
        let events = read_events(&mut port, 1);
        assert!(matches!(events[..], [BoardEvent::Banner(_)]), "{events:?}");
    }

    #[test]
    fn link_emulation_reads_at_the_baud_rate() {
        let config = EmulatorConfig { link_baud: Some(115_200), ..EmulatorConfig::default() };
        let emu = Emulator::start(config).unwrap();
        let mut port = open(emu.path());
        // 40 updates at once: 1440 bytes take 125 ms on a real link.
        let t0 = Instant::now();
        for i in 0..40 {
            port.write_all(&wire::motor_update(&[(11, i), (2, i), (3, i), (10, i)])).unwrap();
        }
        let (ok, records) = emu.wait_for(TIMEOUT, |r| r.len() == 160);
        assert!(ok);
        let first = records[0].at.duration_since(t0).as_secs_f64();
        let span = records[159].at.duration_since(records[0].at).as_secs_f64();
        // Arrival times are the line's, whatever the scheduling: 159 frames after the first.
        let expected = 159.0 * 9.0 * 10.0 / 115_200.0;
        assert!((span - expected).abs() < 1e-6, "{span} vs {expected}");
        assert!(first < 0.1, "{first}");
    }

    #[test]
    fn a_symlink_follows_the_newest_board() {
        let dir = std::env::temp_dir().join(format!("omni-emu-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("ttyMEGAPI");
        let config = EmulatorConfig { link_path: Some(link.clone()), ..EmulatorConfig::default() };
        let first = Emulator::start(config.clone()).unwrap();
        assert_eq!(std::fs::read_link(&link).unwrap(), first.slave_path());
        let second = Emulator::start(config).unwrap();
        assert_eq!(std::fs::read_link(&link).unwrap(), second.slave_path());
        drop(first);
        assert!(link.exists(), "the old board must not remove the new board's link");
        drop(second);
        assert!(std::fs::symlink_metadata(&link).is_err());
        let _ = std::fs::remove_dir(&dir);
    }
}
