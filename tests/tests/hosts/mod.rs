//! Two "hosts" on one machine: network namespaces `robot` and `laptop` joined by a veth pair,
//! robot 10.231.0.1/30, laptop 10.231.0.2/30, each with its own loopback. Nothing else: no
//! address or route is added outside the two namespaces, which are deleted on drop (with their
//! veth ends). Processes run inside with `ip netns exec`.
//!
//! Needs root and `ip` (iproute2); [`TwoHosts::new`] says why not otherwise.

#![allow(dead_code)] // each test file uses its own part

use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};

use omni_tests::{Proc, omni_bin, spawn_command};

pub const ROBOT_IP: &str = "10.231.0.1";
pub const LAPTOP_IP: &str = "10.231.0.2";
/// The veth end inside each namespace.
const IFACE: &str = "omni0";

/// Which side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Host {
    Robot,
    Laptop,
}

/// The two namespaces; deleted when dropped.
pub struct TwoHosts {
    pub robot_ns: String,
    pub laptop_ns: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

/// Namespaces `omni-{r,l}-<pid>-<n>` left by test processes that died without cleaning up
/// (SIGKILL): their pid is gone.
fn remove_stale_namespaces() {
    let Ok(out) = Command::new("ip").args(["netns", "list"]).output() else { return };
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let name = line.split_whitespace().next().unwrap_or("");
        let Some(rest) = name.strip_prefix("omni-r-").or_else(|| name.strip_prefix("omni-l-"))
        else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<i32>().ok()) else {
            continue;
        };
        // SAFETY: kill(pid, 0) only checks whether the process exists.
        let alive = unsafe { libc::kill(pid, 0) } == 0
            || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM);
        if !alive {
            let _ = ip(&["netns", "delete", name]);
        }
    }
}

impl TwoHosts {
    /// Creates both namespaces and the link; `Err(why)` when this machine cannot (not root, no
    /// `ip`, no namespace support): the caller skips, printing why.
    pub fn new() -> Result<TwoHosts, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("needs root (network namespaces)".into());
        }
        match Command::new("ip").arg("-V").output() {
            Ok(o) if o.status.success() => {}
            _ => return Err("needs `ip` (apt-get install iproute2)".into()),
        }
        remove_stale_namespaces();
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let hosts = TwoHosts {
            robot_ns: format!("omni-r-{pid}-{n}"),
            laptop_ns: format!("omni-l-{pid}-{n}"),
        };
        // From here on, Drop deletes whatever was made.
        ip(&["netns", "add", &hosts.robot_ns])?;
        ip(&["netns", "add", &hosts.laptop_ns])?;
        // Both ends are created directly inside their namespaces: nothing appears, even
        // briefly, in the machine's own namespace, and parallel tests never collide on a name.
        ip(&[
            "link",
            "add",
            IFACE,
            "netns",
            &hosts.robot_ns,
            "type",
            "veth",
            "peer",
            "name",
            IFACE,
            "netns",
            &hosts.laptop_ns,
        ])?;
        for (ns, addr) in [(&hosts.robot_ns, ROBOT_IP), (&hosts.laptop_ns, LAPTOP_IP)] {
            ip(&["-n", ns, "addr", "add", &format!("{addr}/30"), "dev", IFACE])?;
            ip(&["-n", ns, "link", "set", IFACE, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    pub fn ns(&self, host: Host) -> &str {
        match host {
            Host::Robot => &self.robot_ns,
            Host::Laptop => &self.laptop_ns,
        }
    }

    /// Takes the laptop's end of the link down (as a Wi-Fi drop would): nothing passes.
    pub fn cut_link(&self) {
        ip(&["-n", &self.laptop_ns, "link", "set", IFACE, "down"]).expect("link down");
    }

    /// Brings it back up (the address stays; the kernel restores the route).
    pub fn restore_link(&self) {
        ip(&["-n", &self.laptop_ns, "link", "set", IFACE, "up"]).expect("link up");
    }

    /// `omni ARGS...` inside `host`, output in a log file.
    pub fn omni(&self, host: Host, name: &str, args: &[&str], env: &[(&str, &str)]) -> NsProc {
        let mut cmd = self.command(host, omni_bin().to_str().expect("utf-8 path"));
        cmd.args(args);
        spawn_command(name, cmd, env)
    }

    /// This test executable inside `host`, running its `probe` test with `OMNI_PROBE` = `job`
    /// (see two_hosts.rs).
    pub fn probe(&self, host: Host, name: &str, job: &str) -> NsProc {
        let exe = std::env::current_exe().expect("the test executable");
        let mut cmd = self.command(host, exe.to_str().expect("utf-8 path"));
        cmd.args(["probe", "--exact", "--ignored", "--nocapture", "--test-threads=1"]);
        spawn_command(name, cmd, &[("OMNI_PROBE", job)])
    }

    fn command(&self, host: Host, program: &str) -> Command {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", self.ns(host), program]);
        cmd
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // The veth pair goes with its namespaces.
        let _ = ip(&["netns", "delete", &self.laptop_ns]);
        let _ = ip(&["netns", "delete", &self.robot_ns]);
    }
}

/// A child in a namespace: the harness's [`Proc`], killed with its whole process group.
pub type NsProc = Proc;

/// The lines a probe printed (`PROBE ...`, possibly after libtest's `test probe ... `).
pub trait ProbeLines {
    fn probe_lines(&self) -> Vec<String>;
}

impl ProbeLines for Proc {
    fn probe_lines(&self) -> Vec<String> {
        self.log()
            .lines()
            .filter_map(|l| l.split_once("PROBE "))
            .map(|(_, r)| r.to_owned())
            .collect()
    }
}
