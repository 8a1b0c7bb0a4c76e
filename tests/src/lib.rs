//! Test support for end-to-end tests: the real `omni` binary, real processes, real Zenoh on
//! loopback.
//!
//! * [`omni_bin`] builds the binary once per test run (a test in another package gets no
//!   `CARGO_BIN_EXE_omni`), with the same cargo, profile and feature selection as the tests.
//! * [`Stack`] picks a free port and a unique robot name, starts a router, and spawns nodes as
//!   children that are killed on every path (drop), with their logs kept in files and printed
//!   when a test fails.
//! * [`eventually`] (and [`until`], async) polls a condition with a deadline instead of
//!   sleeping.
//! * A child that dies of a crash signal is reported with its core's backtrace ([`crash`]).
//! * [`terminal::Terminal`] is a pty for interactive commands ([`spawn_on_terminal`]).
//! * [`skip`]: a test that cannot run here says so visibly, and fails under CI.
//! * [`mcap_read::stream`] reads a recording back, whole or cut short.
//! * [`foxglove::connect`]: a Foxglove WebSocket client's connection to `omni view`.

pub mod crash;
pub mod foxglove;
pub mod mcap_read;
pub mod skip;
pub mod terminal;

pub use skip::skip;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

pub use omni_protocol::RobotName;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ sits in the workspace").to_owned()
}

/// The path of a freshly built `omni` binary (built once per process).
pub fn omni_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        // The same selection as `cargo test --workspace` (every package, with its tests): the
        // same feature unification, so under that command this is a no-op instead of a second
        // build of Zenoh with other features.
        let mut build = Command::new(cargo);
        // `cargo test` gives this process the test package's CARGO_PKG_*, CARGO_MANIFEST_* and
        // OUT_DIR. Build scripts (ring's) declare `rerun-if-env-changed` on those names, so a
        // cargo that inherits them rebuilds ring, rustls and Zenoh, and the next `cargo test`
        // rebuilds them back: strip them so this build sees the environment the outer one saw.
        for (name, _) in std::env::vars_os() {
            if name.to_str().is_some_and(is_per_crate_cargo_var) {
                build.env_remove(name);
            }
        }
        let out = build
            .args(["build", "--workspace", "--bins", "--tests", "--examples", "--profile"])
            .arg(test_profile())
            .arg("--message-format=json-render-diagnostics")
            .current_dir(workspace())
            .stderr(Stdio::inherit())
            .output()
            .expect("cannot run cargo to build omni");
        assert!(out.status.success(), "building omni failed");
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter(|v| v["reason"] == "compiler-artifact" && v["target"]["name"] == "omni")
            .filter(|v| v["profile"]["test"] == false && v["target"]["kind"][0] == "bin")
            .find_map(|v| v["executable"].as_str().map(PathBuf::from))
            .expect("cargo reported no omni executable")
    })
}

/// The cargo profile this test binary was built in, read off its path
/// (`target/<dir>/deps/<test>`; the `dev` profile's directory is `debug`).
fn test_profile() -> String {
    let exe = std::env::current_exe().expect("the test binary has a path");
    let dir = exe.parent().and_then(Path::parent).and_then(Path::file_name);
    match dir.and_then(|d| d.to_str()) {
        Some("debug") | None => "dev".to_owned(),
        Some(other) => other.to_owned(),
    }
}

/// The variables cargo sets for one crate's build or test run (not the user's settings such as
/// `CARGO_HOME`, `CARGO_TARGET_DIR` or `CARGO_PROFILE_*`).
fn is_per_crate_cargo_var(name: &str) -> bool {
    const PREFIXES: [&str; 4] = ["CARGO_PKG_", "CARGO_MANIFEST_", "CARGO_BIN_", "CARGO_CRATE_"];
    const NAMES: [&str; 4] =
        ["OUT_DIR", "CARGO_PRIMARY_PACKAGE", "CARGO_TARGET_TMPDIR", "CARGO_RUSTC_CURRENT_DIR"];
    PREFIXES.iter().any(|p| name.starts_with(p)) || NAMES.contains(&name)
}

/// A TCP port nobody listens on right now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("cannot find a free port")
}

/// A robot name no other test in any process uses.
pub fn unique_robot(prefix: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("{prefix}-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// Polls `f` every 10 ms until it holds; panics with `what` after `timeout`.
pub fn eventually(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !f() {
        assert!(Instant::now() < deadline, "timed out after {timeout:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// [`eventually`] for async tests: polls `f` every 20 ms without blocking the runtime (the
/// test's own Zenoh callbacks keep running); panics with `what` after `timeout`.
pub async fn until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + timeout;
    while !f() {
        assert!(tokio::time::Instant::now() < deadline, "timed out after {timeout:?}: {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// A child `omni` process, killed (SIGKILL) and reaped when dropped.
pub struct Proc {
    pub name: String,
    child: Child,
    log: PathBuf,
    /// The program the child runs in the end (for `ip netns exec NS omni`, omni), for gdb.
    exe: PathBuf,
    /// The `omni` arguments it was started with ([`spawn`] only), to start it again.
    args: Vec<String>,
}

impl Proc {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends a signal (e.g. `libc::SIGTERM`, `libc::SIGKILL`).
    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid has no memory-safety preconditions.
        unsafe {
            libc::kill(self.child.id() as i32, sig);
        }
    }

    /// `kill -9`, and reap.
    pub fn kill9(&mut self) {
        self.signal(libc::SIGKILL);
        let _ = self.child.wait();
    }

    /// Waits for the process to exit on its own; `None` on timeout.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// The process's combined output so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // How it ended, if it ended before we kill it (std keeps a reaped child's status).
        let ended = self.child.try_wait().ok().flatten();
        // The whole process group: a launcher's children go too.
        // SAFETY: kill(2) has no memory-safety preconditions.
        unsafe {
            libc::kill(-(self.child.id() as i32), libc::SIGKILL);
        }
        self.signal(libc::SIGKILL);
        let _ = self.child.wait();
        if let Some(report) = ended.as_ref().and_then(|status| {
            crash::report(&self.name, self.child.id(), status, &self.exe, &workspace())
        }) {
            // Shown with a failing test's output, and kept beside the logs either way.
            eprintln!("{report}");
            let _ = std::fs::write(self.log.with_extension("crash.txt"), &report);
        }
        if std::thread::panicking() {
            let log = self.log();
            let tail: Vec<&str> = log.lines().rev().take(40).collect();
            eprintln!("----- last lines of {} ({}) -----", self.name, self.log.display());
            for line in tail.iter().rev() {
                eprintln!("{line}");
            }
        }
    }
}

/// Spawns `omni ARGS...` with its output in a log file.
pub fn spawn(name: &str, args: &[&str], env: &[(&str, &str)]) -> Proc {
    let mut cmd = Command::new(omni_bin());
    cmd.args(args);
    let mut p = spawn_command(name, cmd, env);
    p.args = args.iter().map(|a| (*a).to_owned()).collect();
    p
}

/// Spawns any command (e.g. `ip netns exec NS omni ...`) as a [`Proc`]: its own process group,
/// output in a log file under `target/omni-tests`, no stdin, and no Zenoh credentials inherited
/// from whoever runs the tests.
pub fn spawn_command(name: &str, cmd: Command, env: &[(&str, &str)]) -> Proc {
    spawn_with_stdio(name, cmd, env, None)
}

/// Spawns `omni ARGS...` like [`spawn`], but with its stdin and stdout on `terminal`'s slave
/// side (its stderr, the logs, still goes to the log file).
pub fn spawn_on_terminal(name: &str, args: &[&str], terminal: &terminal::Terminal) -> Proc {
    let mut cmd = Command::new(omni_bin());
    cmd.args(args);
    let tty = terminal.slave();
    let stdio = (tty.try_clone().expect("dup the pty"), tty.try_clone().expect("dup the pty"));
    spawn_with_stdio(name, cmd, &[], Some((stdio.0.into(), stdio.1.into())))
}

fn spawn_with_stdio(
    name: &str,
    mut cmd: Command,
    env: &[(&str, &str)],
    stdio: Option<(Stdio, Stdio)>,
) -> Proc {
    let dir = workspace().join("target").join("omni-tests");
    std::fs::create_dir_all(&dir).expect("cannot create target/omni-tests");
    static N: AtomicU32 = AtomicU32::new(0);
    let log = dir.join(format!(
        "{}-{}-{name}.log",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let file = File::create(&log).expect("cannot create a log file");
    crash::allow_core_dumps();
    let omni = omni_bin().as_os_str();
    let exe = if cmd.get_program() == omni || cmd.get_args().any(|a| a == omni) {
        omni_bin().to_owned()
    } else {
        PathBuf::from(cmd.get_program())
    };
    let err = file.try_clone().expect("cannot clone the log file");
    // Its own process group, so dropping the Proc kills everything it started.
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let (stdin, stdout) = stdio.unwrap_or_else(|| (Stdio::null(), file.into()));
    cmd.current_dir(workspace())
        .stdin(stdin)
        .stdout(stdout)
        .stderr(err)
        .env("RUST_LOG", std::env::var("RUST_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()))
        // Bridges keep their e-stop latch under here (one directory per robot name), never in
        // the home of whoever runs the tests.
        .env("XDG_STATE_HOME", dir.join("state"))
        .env_remove("STATE_DIRECTORY")
        .env_remove(omni_runtime::session::USER_ENV)
        .env_remove(omni_runtime::session::CREDENTIALS_ENV);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let child = cmd.spawn().unwrap_or_else(|e| panic!("cannot spawn {name}: {e}"));
    Proc { name: name.to_owned(), child, log, exe, args: Vec::new() }
}

/// Runs `omni ARGS...` to completion, returning (exit code, stdout, stderr).
pub fn run(args: &[&str], timeout: Duration) -> (Option<i32>, String, String) {
    let mut child = Command::new(omni_bin())
        .args(args)
        .current_dir(workspace())
        .env("XDG_STATE_HOME", workspace().join("target").join("omni-tests").join("state"))
        .env_remove("STATE_DIRECTORY")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot spawn omni");
    let mut stdout = child.stdout.take().expect("piped stdout");
    let mut stderr = child.stderr.take().expect("piped stderr");
    let out = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut stdout, &mut s);
        s
    });
    let err = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut stderr, &mut s);
        s
    });
    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Ok(Some(status)) = child.try_wait() {
            break Some(status);
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let code = status.and_then(|s| s.code());
    (code, out.join().unwrap_or_default(), err.join().unwrap_or_default())
}

/// A router on a free port and a unique robot: everything a test needs to run nodes.
pub struct Stack {
    pub port: u16,
    pub robot: String,
    pub router: Proc,
    pub procs: Vec<Proc>,
}

impl Stack {
    pub fn new(prefix: &str) -> Stack {
        let port = free_port();
        let robot = unique_robot(prefix);
        let router = Self::spawn_router(port);
        Stack { port, robot, router, procs: Vec::new() }
    }

    fn spawn_router(port: u16) -> Proc {
        spawn("router", &["router", "--listen", &format!("tcp/127.0.0.1:{port}")], &[])
    }

    /// `kill -9` the router (a crash: its clients see the link drop).
    pub fn kill_router(&mut self) {
        self.router.kill9();
    }

    /// A new router on the same port (as a supervisor would restart it); the nodes reconnect.
    pub fn start_router(&mut self) {
        self.router = Self::spawn_router(self.port);
    }

    /// `kill -9` the newest node started as `name` (it stays in the stack, dead, with its log).
    pub fn kill9(&mut self, name: &str) {
        self.proc(name).unwrap_or_else(|| panic!("no {name} in the stack")).kill9();
    }

    /// Starts `name` again with the arguments (not the environment) its newest one had.
    pub fn respawn(&mut self, name: &str) -> &mut Proc {
        let args = self.proc(name).unwrap_or_else(|| panic!("no {name} in the stack")).args.clone();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        self.procs.push(spawn(name, &args, &[]));
        self.procs.last_mut().expect("just pushed")
    }

    pub fn endpoint(&self) -> String {
        format!("tcp/127.0.0.1:{}", self.port)
    }

    /// `--robot R --connect tcp/127.0.0.1:P`, to append to a node's arguments.
    pub fn common_args(&self) -> Vec<String> {
        vec!["--robot".into(), self.robot.clone(), "--connect".into(), self.endpoint()]
    }

    /// Spawns `omni <subcommand> ARGS... --robot R --connect ...` and keeps it in the stack.
    pub fn node(&mut self, subcommand: &str, args: &[&str]) -> &mut Proc {
        self.node_env(subcommand, args, &[])
    }

    pub fn node_env(&mut self, subcommand: &str, args: &[&str], env: &[(&str, &str)]) -> &mut Proc {
        let common = self.common_args();
        let mut all: Vec<&str> = vec![subcommand];
        all.extend_from_slice(args);
        all.extend(common.iter().map(String::as_str));
        let p = spawn(subcommand, &all, env);
        self.procs.push(p);
        self.procs.last_mut().expect("just pushed")
    }

    /// The running process of a node by subcommand name (the newest one).
    pub fn proc(&mut self, name: &str) -> Option<&mut Proc> {
        self.procs.iter_mut().rev().find(|p| p.name == name)
    }

    /// Zenoh client args for an in-test session on this stack.
    pub fn client_args(&self) -> omni_runtime::CommonArgs {
        omni_runtime::CommonArgs {
            robot: RobotName::new(&self.robot).expect("unique_robot names are valid"),
            zenoh: omni_runtime::ZenohArgs { connect: vec![self.endpoint()], ..Default::default() },
        }
    }
}
