//! Real-time scheduling for the threads that keep time on the MegaPi link: the bridge's
//! deadman and pacing timer, and the emulator's board. On a loaded machine (a build beside the
//! tests; a camera pipeline on the robot) a normal thread can wait tens of milliseconds for a
//! core, and the deadman's promise is command_timeout + 20 ms.

/// The SCHED_FIFO priority asked for: above every normal thread, below the kernel's own
/// real-time threads (50 and up).
pub const PRIORITY: i32 = 10;

/// Puts the calling thread under SCHED_FIFO at [`PRIORITY`]. Needs CAP_SYS_NICE or an
/// RLIMIT_RTPRIO of at least [`PRIORITY`] (the bridge's systemd unit sets `LimitRTPRIO`);
/// without either the thread stays as it was and the error says why. The threads that ask
/// sleep between events, so they cannot starve the machine.
pub fn make_this_thread_realtime() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: PRIORITY };
    // SAFETY: pthread_self() names the calling thread, which is alive; param is initialised.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 { Ok(()) } else { Err(std::io::Error::from_raw_os_error(rc)) }
}
