//! The pseudo-terminal under the emulator: opening a pair, then polling and reading its master
//! side. The crate's only `unsafe` is here: plain libc calls on descriptors it owns.

use std::ffi::CStr;
use std::fs::File;
use std::io;
use std::mem::MaybeUninit;
use std::os::fd::{AsRawFd, FromRawFd, RawFd};
use std::os::unix::fs::OpenOptionsExt;
use std::path::PathBuf;
use std::time::Duration;

fn os_result(r: libc::c_int) -> io::Result<libc::c_int> {
    if r < 0 { Err(io::Error::last_os_error()) } else { Ok(r) }
}

/// A pty pair: the master (non-blocking: replies to a host that does not read are lost, as on
/// a real UART, and never stall the emulator) and the slave's path. Both are opened
/// close-on-exec, so processes started later (the bridge itself, in tests) do not inherit the
/// master and keep the "cable" plugged in after the emulator is gone. The slave is set to raw
/// mode (no echo) and closed again: the master then reports a hang-up until someone opens the
/// slave, which is how the emulator notices the bridge opening (and closing) the port.
pub(super) fn open_pty() -> io::Result<(File, PathBuf)> {
    let flags = libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC | libc::O_NONBLOCK;
    // SAFETY: posix_openpt takes flags only and returns a new descriptor or -1.
    let fd = os_result(unsafe { libc::posix_openpt(flags) })?;
    // SAFETY: `fd` was just opened and nothing else owns it; the `File` closes it, on the error
    // returns below too.
    let master = unsafe { File::from_raw_fd(fd) };
    // SAFETY: grantpt takes a descriptor, here an open pty master.
    os_result(unsafe { libc::grantpt(fd) })?;
    // SAFETY: unlockpt takes a descriptor, here an open pty master.
    os_result(unsafe { libc::unlockpt(fd) })?;
    let mut name = [0u8; 128];
    // SAFETY: `name` is a writable buffer of the length given; ptsname_r writes at most that
    // many bytes, the NUL included.
    let r = unsafe { libc::ptsname_r(fd, name.as_mut_ptr().cast(), name.len()) };
    if r != 0 {
        // ptsname_r returns the error number rather than setting errno.
        return Err(io::Error::from_raw_os_error(r));
    }
    let path = CStr::from_bytes_until_nul(&name).map_err(io::Error::other)?;
    let path = PathBuf::from(path.to_string_lossy().into_owned());
    let slave = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
        .open(&path)?;
    let mut termios = MaybeUninit::<libc::termios>::uninit();
    // SAFETY: tcgetattr fills the termios it is pointed at, for an open descriptor.
    os_result(unsafe { libc::tcgetattr(slave.as_raw_fd(), termios.as_mut_ptr()) })?;
    // SAFETY: tcgetattr succeeded, so it initialised `termios`.
    let mut termios = unsafe { termios.assume_init() };
    // SAFETY: cfmakeraw only edits the termios it is pointed at.
    unsafe { libc::cfmakeraw(&mut termios) };
    // SAFETY: tcsetattr only reads the termios it is pointed at, for an open descriptor.
    os_result(unsafe { libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &termios) })?;
    drop(slave);
    Ok((master, path))
}

/// What `poll` says about the master side.
pub(super) enum Ready {
    Data,
    /// Nobody has the slave open.
    HungUp,
    Nothing,
}

/// Waits up to `timeout` for the master side to have bytes or to hang up.
pub(super) fn poll_master(fd: RawFd, timeout: Duration) -> Ready {
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: `pfd` is one valid pollfd for the duration of the call, and the count says one.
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

/// Bytes waiting in the master's queue (0 if that cannot be told).
pub(super) fn bytes_to_read(fd: RawFd) -> libc::c_int {
    let mut n: libc::c_int = 0;
    // SAFETY: FIONREAD writes one c_int, through a pointer to `n`, which lives past the call.
    let r = unsafe { libc::ioctl(fd, libc::FIONREAD, &mut n) };
    if r < 0 { 0 } else { n }
}

/// Reads what is there (non-blocking) into `buf`; 0 when nothing was (or on an error).
pub(super) fn read_master(fd: RawFd, buf: &mut [u8]) -> usize {
    // SAFETY: read writes at most `buf.len()` bytes into `buf`, which is borrowed mutably.
    let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    usize::try_from(n).unwrap_or(0)
}
