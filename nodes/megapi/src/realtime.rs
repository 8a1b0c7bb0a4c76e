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

/// The nice value the motor bridge asks for: its Zenoh threads (which receive the commands the
/// deadman is timed from) get the CPU ahead of a build or a camera pipeline at nice 0.
pub const BRIDGE_NICE: i32 = -10;

/// Sets the calling thread's nice value; threads it starts afterwards inherit it, so call it
/// before starting any (Linux keeps nice per thread). Needs CAP_SYS_NICE to go below 0 (the
/// systemd unit sets `Nice=` itself).
pub fn set_nice(nice: i32) -> std::io::Result<()> {
    // SAFETY: setpriority only reads its integer arguments; who = 0 is the calling thread.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) };
    if rc == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
}
