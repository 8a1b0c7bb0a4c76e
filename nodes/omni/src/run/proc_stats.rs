//! What a process costs, from Linux's `/proc`: resident memory (now and peak) and CPU time, and
//! a table of both for a set of processes measured over an idle interval (`omni demo --stats`).

use std::time::Duration;

/// Resident memory of a process, kB (`/proc/PID/status`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Memory {
    /// `VmRSS`: resident now.
    pub rss_kb: u64,
    /// `VmHWM`: the peak resident so far.
    pub peak_kb: u64,
}

/// Parses the text of `/proc/PID/status`.
pub fn parse_status(status: &str) -> Option<Memory> {
    let field = |name: &str| {
        status.lines().find(|l| l.starts_with(name))?.split_whitespace().nth(1)?.parse::<u64>().ok()
    };
    Some(Memory { rss_kb: field("VmRSS:")?, peak_kb: field("VmHWM:")? })
}

/// User + system CPU time in clock ticks, from the text of `/proc/PID/stat`.
pub fn parse_stat(stat: &str) -> Option<u64> {
    // Fields after the command name (which may contain spaces and parentheses) start after the
    // last ')': state is the first of them, utime the 12th, stime the 13th.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// The memory of process `pid`, if it is alive and readable.
pub fn memory(pid: u32) -> Option<Memory> {
    parse_status(&std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?)
}

/// The CPU time process `pid` has used, clock ticks.
pub fn cpu_ticks(pid: u32) -> Option<u64> {
    parse_stat(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)
}

/// Clock ticks per second (the unit of [`cpu_ticks`]).
pub fn ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64
}

/// One process measured over an interval.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessStats {
    pub name: String,
    pub pid: u32,
    /// At the end of the interval; `None` if it could not be read.
    pub memory: Option<Memory>,
    /// CPU used over the interval as a share of one core, percent.
    pub cpu_percent: Option<f64>,
}

/// Measures every `(name, pid)` over `interval_s` seconds (slept through).
pub async fn measure(pids: &[(String, u32)], interval_s: f64) -> Vec<ProcessStats> {
    let before: Vec<Option<u64>> = pids.iter().map(|(_, pid)| cpu_ticks(*pid)).collect();
    tokio::time::sleep(Duration::from_secs_f64(interval_s)).await;
    let hz = ticks_per_s();
    pids.iter()
        .zip(before)
        .map(|((name, pid), before)| ProcessStats {
            name: name.clone(),
            pid: *pid,
            memory: memory(*pid),
            cpu_percent: match (before, cpu_ticks(*pid)) {
                (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 / hz / interval_s * 100.0),
                _ => None,
            },
        })
        .collect()
}

/// The table `omni demo --stats` prints: one row per process, memory in MB.
pub fn table(stats: &[ProcessStats], cpu_label: &str) -> String {
    let mut out = format!(
        "{:<12} {:>8} {:>12} {:>12} {:>10}\n",
        "process", "pid", "rss MB", "peak MB", cpu_label
    );
    for s in stats {
        let m = s.memory.unwrap_or(Memory { rss_kb: 0, peak_kb: 0 });
        let cpu = s.cpu_percent.map_or_else(|| "-".to_owned(), |c| format!("{c:.2} %"));
        out += &format!(
            "{:<12} {:>8} {:>12.1} {:>12.1} {cpu:>10}\n",
            s.name,
            s.pid,
            m.rss_kb as f64 / 1024.0,
            m.peak_kb as f64 / 1024.0
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_proc_text() {
        let status = "Name:\tomni\nVmPeak:\t  9000 kB\nVmHWM:\t    8000 kB\nVmRSS:\t    7000 kB\n";
        assert_eq!(parse_status(status), Some(Memory { rss_kb: 7000, peak_kb: 8000 }));
        assert_eq!(parse_status("Name:\tomni\n"), None);
        // A command name with spaces and a ')' in it.
        let stat = "42 (omni (x) y) S 1 42 42 0 -1 4194304 100 0 0 0 17 5 0 0 20 0 1 0";
        assert_eq!(parse_stat(stat), Some(22));
        assert_eq!(parse_stat("42 (omni) S 1"), None);
    }

    #[test]
    fn reads_this_process() {
        let me = std::process::id();
        let m = memory(me).unwrap();
        assert!(m.rss_kb > 0 && m.peak_kb >= m.rss_kb);
        assert!(cpu_ticks(me).is_some());
        assert!(memory(u32::MAX).is_none());
        let rows = [ProcessStats {
            name: "me".into(),
            pid: me,
            memory: Some(Memory { rss_kb: 2048, peak_kb: 4096 }),
            cpu_percent: Some(0.25),
        }];
        let t = table(&rows, "idle CPU");
        assert!(t.starts_with("process"), "{t}");
        assert!(t.contains("2.0") && t.contains("4.0") && t.contains("0.25 %"), "{t}");
    }
}
