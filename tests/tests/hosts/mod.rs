//! Hosts on one machine, each a network namespace with its own loopback, processes run inside
//! with `ip netns exec`. Nothing is added outside the namespaces, which are deleted on drop
//! (with the veths and bridges in them), on a panic too; namespaces left by a test process that
//! died without cleaning up (SIGKILL) are deleted by the next one.
//!
//! * [`TwoHosts`]: `robot` and `laptop` joined by a veth pair, robot 10.231.0.1/30, laptop
//!   10.231.0.2/30 (tests/tests/two_hosts.rs).
//! * [`Lab`]: a LAN, the lab host's namespace holding a Linux bridge (10.232.0.1/24 on it) with
//!   one veth to each other host, which gets 10.232.0.(11 + i)/24 (tests/tests/mesh.rs). One
//!   host's link is cut at the bridge, as an access point losing one station.
//!
//! Needs root and `ip` (iproute2); [`TwoHosts::new`] and [`Lab::new`] say why not otherwise.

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

/// Namespaces `omni-<label>-<pid>-<n>` (every one this module makes) left by test processes
/// that died without cleaning up (SIGKILL): their pid is gone.
fn remove_stale_namespaces() {
    let Ok(out) = Command::new("ip").args(["netns", "list"]).output() else { return };
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let name = line.split_whitespace().next().unwrap_or("");
        let Some(rest) = name.strip_prefix("omni-") else { continue };
        let parts: Vec<&str> = rest.split('-').collect();
        let [label, pid, n] = parts[..] else { continue };
        let label_ok = !label.is_empty()
            && label.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit());
        let (Ok(pid), Ok(_)) = (pid.parse::<i32>(), n.parse::<u32>()) else { continue };
        if !label_ok {
            continue;
        }
        // SAFETY: kill(pid, 0) only checks whether the process exists.
        let alive = unsafe { libc::kill(pid, 0) } == 0
            || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM);
        if !alive {
            let _ = ip(&["netns", "delete", name]);
        }
    }
}

/// Whether this machine can make namespaces: `Err(why)` when not (not root, no `ip`); the caller
/// skips, printing why. Removes stale namespaces first.
fn can_make_namespaces() -> Result<(), String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err("needs root (network namespaces)".into());
    }
    match Command::new("ip").arg("-V").output() {
        Ok(o) if o.status.success() => {}
        _ => return Err("needs `ip` (apt-get install iproute2)".into()),
    }
    remove_stale_namespaces();
    Ok(())
}

/// A fresh `omni-<label>-<pid>-<n>` for each label, `n` unique in this process.
fn namespace_names(labels: &[&str]) -> Vec<String> {
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let pid = std::process::id();
    labels.iter().map(|label| format!("omni-{label}-{pid}-{n}")).collect()
}

/// `program` inside namespace `ns`.
fn ns_command(ns: &str, program: &str) -> Command {
    let mut cmd = Command::new("ip");
    cmd.args(["netns", "exec", ns, program]);
    cmd
}

/// `omni ARGS...` inside namespace `ns`, output in a log file.
fn omni_in(ns: &str, name: &str, args: &[&str], env: &[(&str, &str)]) -> NsProc {
    let mut cmd = ns_command(ns, omni_bin().to_str().expect("utf-8 path"));
    cmd.args(args);
    spawn_command(name, cmd, env)
}

/// This test executable inside namespace `ns`, running its `probe` test with `OMNI_PROBE` =
/// `job` (see two_hosts.rs and mesh.rs).
fn probe_in(ns: &str, name: &str, job: &str) -> NsProc {
    let exe = std::env::current_exe().expect("the test executable");
    let mut cmd = ns_command(ns, exe.to_str().expect("utf-8 path"));
    cmd.args(["probe", "--exact", "--ignored", "--nocapture", "--test-threads=1"]);
    spawn_command(name, cmd, &[("OMNI_PROBE", job)])
}

impl TwoHosts {
    /// Creates both namespaces and the link; `Err(why)` when this machine cannot (not root, no
    /// `ip`, no namespace support): the caller skips, printing why.
    pub fn new() -> Result<TwoHosts, String> {
        can_make_namespaces()?;
        let names = namespace_names(&["r", "l"]);
        let hosts = TwoHosts { robot_ns: names[0].clone(), laptop_ns: names[1].clone() };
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
        omni_in(self.ns(host), name, args, env)
    }

    /// This test executable inside `host`, running its `probe` test with `OMNI_PROBE` = `job`
    /// (see two_hosts.rs).
    pub fn probe(&self, host: Host, name: &str, job: &str) -> NsProc {
        probe_in(self.ns(host), name, job)
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // The veth pair goes with its namespaces.
        let _ = ip(&["netns", "delete", &self.laptop_ns]);
        let _ = ip(&["netns", "delete", &self.robot_ns]);
    }
}

/// The lab's subnet, /24: the lab host is `.1`, the others `.11`, `.12`, ...
pub const LAB_NET: &str = "10.232.0";
/// The lab host's label (its namespace is `omni-lab-<pid>-<n>`).
pub const LAB: &str = "lab";
/// The bridge in the lab's namespace.
const BRIDGE: &str = "omnibr0";

/// One host of a [`Lab`].
#[derive(Debug, Clone)]
pub struct LabHost {
    /// As the caller named it (`robot1`, `laptop`), or [`LAB`].
    pub label: String,
    pub ns: String,
    pub ip: String,
    /// Its link's end on the lab's bridge (in the lab's namespace); none for the lab itself.
    port: Option<String>,
}

/// A LAN of hosts around the lab host: a bridge in the lab's namespace and one veth pair to each
/// other host (`omni0` inside it, `omnip<i>` on the bridge). Every host reaches every other.
/// Deleted when dropped.
pub struct Lab {
    /// The lab first, then the others in the order given.
    hosts: Vec<LabHost>,
    /// The namespaces made so far (all of them once `new` returns), deleted on drop.
    made: Vec<String>,
}

impl Lab {
    /// The lab host and one host per label (lowercase letters and digits, not `lab`), linked
    /// to it; `Err(why)` when this machine cannot (not root, no `ip`, no namespaces or bridges):
    /// the caller skips, printing why.
    pub fn new(labels: &[&str]) -> Result<Lab, String> {
        assert!(labels.len() <= 200, "a /24 has room for 200 hosts here");
        can_make_namespaces()?;
        let mut all = vec![LAB];
        all.extend_from_slice(labels);
        let names = namespace_names(&all);
        let hosts: Vec<LabHost> = all
            .iter()
            .zip(&names)
            .enumerate()
            .map(|(i, (label, ns))| LabHost {
                label: (*label).to_owned(),
                ns: ns.clone(),
                ip: if i == 0 { format!("{LAB_NET}.1") } else { format!("{LAB_NET}.{}", 10 + i) },
                port: (i > 0).then(|| format!("omnip{i}")),
            })
            .collect();
        let mut lab = Lab { hosts: Vec::new(), made: Vec::new() };
        // From here on, Drop deletes whatever was made.
        for h in &hosts {
            ip(&["netns", "add", &h.ns])?;
            lab.made.push(h.ns.clone());
            ip(&["-n", &h.ns, "link", "set", "lo", "up"])?;
        }
        let lab_ns = hosts[0].ns.clone();
        ip(&["-n", &lab_ns, "link", "add", BRIDGE, "type", "bridge"])
            .map_err(|e| format!("needs Linux bridges (the `bridge` module): {e}"))?;
        ip(&["-n", &lab_ns, "addr", "add", &format!("{}/24", hosts[0].ip), "dev", BRIDGE])?;
        ip(&["-n", &lab_ns, "link", "set", BRIDGE, "up"])?;
        for h in &hosts[1..] {
            let port = h.port.as_deref().expect("a host has a port");
            // Both ends created directly inside their namespaces, as in TwoHosts.
            ip(&[
                "link", "add", port, "netns", &lab_ns, "type", "veth", "peer", "name", IFACE,
                "netns", &h.ns,
            ])?;
            ip(&["-n", &lab_ns, "link", "set", port, "master", BRIDGE])?;
            ip(&["-n", &lab_ns, "link", "set", port, "up"])?;
            ip(&["-n", &h.ns, "addr", "add", &format!("{}/24", h.ip), "dev", IFACE])?;
            ip(&["-n", &h.ns, "link", "set", IFACE, "up"])?;
        }
        lab.hosts = hosts;
        Ok(lab)
    }

    /// The host labelled `label` ([`LAB`] for the lab itself).
    pub fn host(&self, label: &str) -> &LabHost {
        self.hosts
            .iter()
            .find(|h| h.label == label)
            .unwrap_or_else(|| panic!("no host {label:?} in the lab"))
    }

    pub fn ns(&self, label: &str) -> &str {
        &self.host(label).ns
    }

    pub fn ip(&self, label: &str) -> &str {
        &self.host(label).ip
    }

    /// Takes `label`'s link down at the lab's bridge (an access point losing one station):
    /// nothing passes between it and any other host; its own address still works inside it.
    pub fn cut_link(&self, label: &str) {
        let port = self.host(label).port.as_deref().expect("the lab has no link of its own");
        ip(&["-n", &self.hosts[0].ns, "link", "set", port, "down"]).expect("link down");
    }

    /// Brings it back up (no spanning tree on the bridge: it forwards at once).
    pub fn restore_link(&self, label: &str) {
        let port = self.host(label).port.as_deref().expect("the lab has no link of its own");
        ip(&["-n", &self.hosts[0].ns, "link", "set", port, "up"]).expect("link up");
    }

    /// `omni ARGS...` inside `label`'s namespace, output in a log file.
    pub fn omni(&self, label: &str, name: &str, args: &[&str], env: &[(&str, &str)]) -> NsProc {
        omni_in(self.ns(label), name, args, env)
    }

    /// This test executable inside `label`'s namespace, running its `probe` test with
    /// `OMNI_PROBE` = `job` (see mesh.rs).
    pub fn probe(&self, label: &str, name: &str, job: &str) -> NsProc {
        probe_in(self.ns(label), name, job)
    }
}

impl Drop for Lab {
    fn drop(&mut self) {
        // Veths and the bridge go with their namespaces.
        for ns in self.made.iter().rev() {
            let _ = ip(&["netns", "delete", ns]);
        }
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
