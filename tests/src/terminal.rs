//! A pseudo-terminal for end-to-end tests of interactive commands (`omni teleop`): the child's
//! stdin and stdout are the slave side; the test types on the master side and reads what the
//! child shows. Hanging up (dropping the master) is how a terminal window or SSH session goes
//! away.

use std::fs::File;
use std::io::{Read as _, Write as _};
use std::os::fd::{AsRawFd, FromRawFd};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// The master side of a pty, with everything the child wrote so far kept.
pub struct Terminal {
    master: Arc<File>,
    slave: File,
    screen: Arc<Mutex<Vec<u8>>>,
    stop: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
}

impl Terminal {
    /// Opens a pty pair of 80 x 24 characters (both ends close-on-exec; the child gets the
    /// slave through its stdio).
    pub fn open() -> Terminal {
        let (mut master_fd, mut slave_fd) = (-1, -1);
        let size = libc::winsize { ws_row: 24, ws_col: 80, ws_xpixel: 0, ws_ypixel: 0 };
        // SAFETY: openpty writes two descriptors through valid pointers and reads the window
        // size it is given; name and termios are optional (null).
        let r = unsafe {
            libc::openpty(
                &mut master_fd,
                &mut slave_fd,
                std::ptr::null_mut(),
                std::ptr::null(),
                &size,
            )
        };
        assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
        for fd in [master_fd, slave_fd] {
            // SAFETY: fcntl on descriptors we just opened.
            unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
        }
        // SAFETY: both descriptors were just opened and are owned by nothing else.
        let (master, slave) =
            unsafe { (File::from_raw_fd(master_fd), File::from_raw_fd(slave_fd)) };
        let master = Arc::new(master);
        let screen = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let reader = {
            let (master, screen, stop) = (master.clone(), screen.clone(), stop.clone());
            std::thread::spawn(move || read_master(&master, &screen, &stop))
        };
        Terminal { master, slave, screen, stop, reader: Some(reader) }
    }

    /// The slave side, for a child's stdin and stdout.
    pub fn slave(&self) -> &File {
        &self.slave
    }

    /// Types `bytes` (raw: `\x03` is Ctrl-C, `\x1b[A` the up arrow).
    pub fn type_keys(&self, bytes: &[u8]) {
        (&*self.master).write_all(bytes).expect("cannot write to the pty master");
    }

    /// What the child wrote so far, lossily as text.
    pub fn screen(&self) -> String {
        String::from_utf8_lossy(&self.screen.lock().expect("screen lock")).into_owned()
    }

    /// Whether the slave is in canonical mode with echo on (a terminal as a shell leaves it,
    /// i.e. not in raw mode).
    pub fn is_cooked(&self) -> bool {
        let mut t = std::mem::MaybeUninit::<libc::termios>::uninit();
        // SAFETY: tcgetattr fills the termios it is pointed at, for an open descriptor.
        let r = unsafe { libc::tcgetattr(self.slave.as_raw_fd(), t.as_mut_ptr()) };
        assert_eq!(r, 0, "tcgetattr: {}", std::io::Error::last_os_error());
        // SAFETY: tcgetattr succeeded, so it initialised `t`.
        let t = unsafe { t.assume_init() };
        t.c_lflag & libc::ICANON != 0 && t.c_lflag & libc::ECHO != 0
    }

    /// Closes the master (and our copy of the slave): the child's terminal is gone.
    pub fn hang_up(mut self) {
        self.close();
    }

    fn close(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

impl Drop for Terminal {
    fn drop(&mut self) {
        self.close();
    }
}

/// Drains the master (a child blocks once the pty's buffer is full) until told to stop.
fn read_master(master: &File, screen: &Mutex<Vec<u8>>, stop: &AtomicBool) {
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        let mut pfd = libc::pollfd { fd: master.as_raw_fd(), events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd for the duration of the call.
        let n = unsafe { libc::poll(&mut pfd, 1, 20) };
        if n <= 0 || pfd.revents & libc::POLLIN == 0 {
            if n > 0 {
                // A hang-up without data: do not spin.
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            continue;
        }
        match (&*master).read(&mut buf) {
            Ok(n) if n > 0 => screen.lock().expect("screen lock").extend_from_slice(&buf[..n]),
            _ => {}
        }
    }
}
