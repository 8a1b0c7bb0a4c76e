//! The evidence a crashed child leaves: which signal killed it and, when the kernel wrote a
//! core dump, the backtrace of every thread (`gdb -batch`). Cores land where
//! `/proc/sys/kernel/core_pattern` says; `.ci/run` points it into `target/omni-tests/cores/`
//! and raises the core size limit, and [`allow_core_dumps`] raises it for the test process's
//! own children.

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus};

/// Signals that mean the process crashed, not that someone stopped it (the tests themselves
/// send SIGKILL, SIGTERM, SIGINT and SIGHUP).
const CRASH_SIGNALS: [(i32, &str); 7] = [
    (libc::SIGSEGV, "SIGSEGV"),
    (libc::SIGBUS, "SIGBUS"),
    (libc::SIGILL, "SIGILL"),
    (libc::SIGFPE, "SIGFPE"),
    (libc::SIGABRT, "SIGABRT"),
    (libc::SIGTRAP, "SIGTRAP"),
    (libc::SIGSYS, "SIGSYS"),
];

/// The crash signal's name, if `status` is a death by one.
pub fn crash_signal(status: &ExitStatus) -> Option<&'static str> {
    let sig = status.signal()?;
    CRASH_SIGNALS.iter().find(|(s, _)| *s == sig).map(|(_, name)| *name)
}

/// Raises this process's soft core-size limit to its hard limit, once, so that children
/// (which inherit it) can leave a core. Nothing happens where the hard limit is 0.
pub fn allow_core_dumps() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
        // SAFETY: getrlimit/setrlimit only read and write the struct we pass.
        unsafe {
            if libc::getrlimit(libc::RLIMIT_CORE, &mut lim) == 0 && lim.rlim_cur < lim.rlim_max {
                lim.rlim_cur = lim.rlim_max;
                libc::setrlimit(libc::RLIMIT_CORE, &lim);
            }
        }
    });
}

/// Where the kernel puts the core of process `pid` (run in `cwd`), if it wrote one.
pub fn find_core(pid: u32, cwd: &Path) -> Result<PathBuf, String> {
    let pattern = std::fs::read_to_string("/proc/sys/kernel/core_pattern")
        .map_err(|e| format!("cannot read /proc/sys/kernel/core_pattern: {e}"))?;
    let pattern = pattern.trim();
    if let Some(handler) = pattern.strip_prefix('|') {
        return Err(format!("cores go to a program ({handler}): try `coredumpctl gdb {pid}`"));
    }
    let uses_pid =
        std::fs::read_to_string("/proc/sys/kernel/core_uses_pid").is_ok_and(|s| s.trim() == "1");
    let mut name = pattern.to_owned();
    if !name.contains("%p") && uses_pid {
        name.push_str(".%p");
    }
    let full = if name.starts_with('/') { PathBuf::from(&name) } else { cwd.join(&name) };
    let dir = full.parent().map(Path::to_owned).unwrap_or_else(|| cwd.to_owned());
    let file = full.file_name().and_then(|f| f.to_str()).unwrap_or("core").to_owned();
    let glob = file.replace("%p", &pid.to_string());
    let entries =
        std::fs::read_dir(&dir).map_err(|e| format!("no core: {}: {e}", dir.display()))?;
    entries
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| p.file_name().and_then(|f| f.to_str()).is_some_and(|f| matches(&glob, f)))
        .ok_or_else(|| {
            format!(
                "no core dump of pid {pid} matching {} (core_pattern {pattern:?}; `ulimit -c` is {})",
                dir.join(&glob).display(),
                core_limit()
            )
        })
}

/// `%`-specifiers other than `%p` (the executable, time, host...) match anything.
fn matches(glob: &str, name: &str) -> bool {
    let mut parts = glob.split('%');
    let first = parts.next().unwrap_or("");
    let Some(mut rest) = name.strip_prefix(first) else { return false };
    for part in parts {
        // Each part starts with the one-letter specifier; the text after it is literal.
        let literal = part.get(1..).unwrap_or("");
        if literal.is_empty() {
            return true;
        }
        match rest.find(literal) {
            Some(at) => rest = &rest[at + literal.len()..],
            None => return false,
        }
    }
    rest.is_empty()
}

fn core_limit() -> String {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit only writes the struct we pass.
    if unsafe { libc::getrlimit(libc::RLIMIT_CORE, &mut lim) } != 0 {
        return "unknown".into();
    }
    if lim.rlim_cur == libc::RLIM_INFINITY { "unlimited".into() } else { lim.rlim_cur.to_string() }
}

/// Every thread's backtrace from a core, by gdb; or why there is none.
pub fn backtrace(exe: &Path, core: &Path) -> String {
    let out = Command::new("gdb")
        .args(["-batch", "-nx", "-ex", "info threads", "-ex", "thread apply all bt"])
        .arg(exe)
        .arg(core)
        .output();
    match out {
        Ok(o) => String::from_utf8_lossy(&o.stdout).into_owned(),
        Err(e) => format!("cannot run gdb ({e}); the core is {}", core.display()),
    }
}

/// The report for a child that died of `status`: `None` unless it crashed.
pub fn report(name: &str, pid: u32, status: &ExitStatus, exe: &Path, cwd: &Path) -> Option<String> {
    let signal = crash_signal(status)?;
    let mut text = format!(
        "===== {name} (pid {pid}) died of {signal}{} =====\n",
        if status.core_dumped() { ", core dumped" } else { "" }
    );
    match find_core(pid, cwd) {
        Ok(core) => {
            text.push_str(&format!("core: {}\n", core.display()));
            text.push_str(&backtrace(exe, &core));
        }
        Err(why) => text.push_str(&format!("{why}\n")),
    }
    Some(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn core_names_match_the_kernel_pattern() {
        assert!(matches("core.%e.1234", "core.omni.1234"));
        assert!(matches("core.%e.1234.%t", "core.omni.1234.1765740000"));
        assert!(!matches("core.%e.1234", "core.omni.12345"));
        assert!(matches("core", "core"));
        assert!(!matches("core.1234", "core.4321"));
    }

    #[test]
    fn a_segfault_is_a_crash_and_a_kill_is_not() {
        assert_eq!(crash_signal(&ExitStatus::from_raw(libc::SIGSEGV)), Some("SIGSEGV"));
        assert_eq!(crash_signal(&ExitStatus::from_raw(libc::SIGKILL)), None);
        assert_eq!(crash_signal(&ExitStatus::from_raw(0)), None);
    }
}
