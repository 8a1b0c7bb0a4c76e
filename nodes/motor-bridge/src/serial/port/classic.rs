//! Opening the port where the kernel has no termios2 ioctls: qemu-user (Debian 12's 7.2)
//! answers `TCGETS2` with ENOSYS, so `serialport`'s open fails there. The same exclusive open
//! (`TIOCEXCL` and an exclusive `flock`, both required), with the classic termios calls
//! (`tcsetattr`, `cfsetspeed`) for raw 8N1 at a standard baud rate.
//!
//! Only taken when `TCGETS2` itself says ENOSYS on the opened port: a real kernel always has
//! it, so on the robot the port is opened by `serialport` as before.

use std::ffi::CString;
use std::io;
use std::mem::MaybeUninit;
use std::os::fd::{AsRawFd, FromRawFd, IntoRawFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::path::Path;
use std::time::Duration;

use serialport::{Error, ErrorKind, SerialPort, TTYPort};

/// A port opened and locked for this process alone, not yet configured.
pub(super) struct Locked(OwnedFd);

/// Opens `path` like `serialport` does (read-write, not as the controlling terminal, close on
/// exec), then makes it exclusive: `TIOCEXCL` (other opens fail, but root's) and an exclusive
/// `flock` (which root's opens respect too). Either failing fails the open.
pub(super) fn open_exclusive(path: &Path) -> Result<Locked, Error> {
    let c_path = CString::new(path.as_os_str().as_bytes())
        .map_err(|_| Error::new(ErrorKind::InvalidInput, "the port path contains a NUL byte"))?;
    let flags = libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC;
    // SAFETY: a valid NUL-terminated path; the fd returned is owned by nobody else.
    let fd = unsafe { libc::open(c_path.as_ptr(), flags) };
    if fd < 0 {
        return Err(os_error("open"));
    }
    // SAFETY: `fd` was just opened and is owned here only.
    let fd = unsafe { OwnedFd::from_raw_fd(fd) };
    // SAFETY: TIOCEXCL takes no argument.
    if unsafe { libc::ioctl(fd.as_raw_fd(), libc::TIOCEXCL) } < 0 {
        return Err(os_error("TIOCEXCL"));
    }
    // SAFETY: plain syscall on an owned fd.
    if unsafe { libc::flock(fd.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } < 0 {
        let e = io::Error::last_os_error();
        return Err(Error::new(
            ErrorKind::NoDevice,
            format!("the port is in use by another process (flock: {e})"),
        ));
    }
    Ok(Locked(fd))
}

impl Locked {
    /// Whether the kernel lacks the termios2 ioctls (`TCGETS2` is ENOSYS): only then is this
    /// module's open the one to use. Any other answer (success, or a real error that
    /// `serialport` reported already) means it is not.
    pub(super) fn lacks_termios2(&self) -> bool {
        let mut termios2 = MaybeUninit::<libc::termios2>::uninit();
        // SAFETY: TCGETS2 writes one `termios2` into the buffer given.
        let r = unsafe { libc::ioctl(self.0.as_raw_fd(), libc::TCGETS2, termios2.as_mut_ptr()) };
        r < 0 && io::Error::last_os_error().raw_os_error() == Some(libc::ENOSYS)
    }

    /// Raw 8N1 at `baud` without flow control (what `serialport` sets), blocking I/O with reads
    /// and writes that give up after `timeout`.
    pub(super) fn configure(self, baud: u32, timeout: Duration) -> Result<TTYPort, Error> {
        let speed = speed(baud).ok_or_else(|| {
            Error::new(ErrorKind::InvalidInput, format!("{baud} baud has no termios constant"))
        })?;
        let fd = self.0.as_raw_fd();
        let mut termios = MaybeUninit::<libc::termios>::uninit();
        // SAFETY: tcgetattr fills the termios given; it is read only after success.
        if unsafe { libc::tcgetattr(fd, termios.as_mut_ptr()) } < 0 {
            return Err(os_error("tcgetattr"));
        }
        // SAFETY: initialised by the successful tcgetattr above.
        let mut termios = unsafe { termios.assume_init() };
        // SAFETY: cfmakeraw and cfset*speed only write fields of the struct given.
        unsafe {
            libc::cfmakeraw(&mut termios);
            libc::cfsetispeed(&mut termios, speed);
            libc::cfsetospeed(&mut termios, speed);
        }
        termios.c_cflag &= !(libc::CSIZE | libc::PARENB | libc::CSTOPB | libc::CRTSCTS);
        termios.c_cflag |= libc::CS8 | libc::CREAD | libc::CLOCAL;
        termios.c_iflag &= !(libc::IXON | libc::IXOFF | libc::IXANY | libc::INPCK);
        termios.c_iflag |= libc::IGNPAR;
        // SAFETY: a fully initialised termios.
        if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &termios) } < 0 {
            return Err(os_error("tcsetattr"));
        }
        // Back to blocking: the port's reads and writes wait with poll(2) up to their timeout.
        // SAFETY: plain fcntl on an owned fd.
        if unsafe { libc::fcntl(fd, libc::F_SETFL, 0) } < 0 {
            return Err(os_error("fcntl"));
        }
        // SAFETY: the fd is open and handed over; TTYPort closes it. It takes TIOCEXCL and the
        // flock again (this open file description already holds both, so both succeed).
        let mut port = unsafe { TTYPort::from_raw_fd(self.0.into_raw_fd()) };
        port.set_timeout(timeout)?;
        Ok(port)
    }
}

/// The classic termios constant of a standard baud rate.
fn speed(baud: u32) -> Option<libc::speed_t> {
    Some(match baud {
        9_600 => libc::B9600,
        19_200 => libc::B19200,
        38_400 => libc::B38400,
        57_600 => libc::B57600,
        115_200 => libc::B115200,
        230_400 => libc::B230400,
        460_800 => libc::B460800,
        500_000 => libc::B500000,
        921_600 => libc::B921600,
        1_000_000 => libc::B1000000,
        _ => return None,
    })
}

fn os_error(call: &str) -> Error {
    let e = io::Error::last_os_error();
    Error::new(ErrorKind::Io(e.kind()), format!("{call}: {e}"))
}
