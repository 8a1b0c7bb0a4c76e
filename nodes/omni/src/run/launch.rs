//! `omni launch FILE.toml`: start a set of `omni` processes, prefix their logs, wait until every
//! node is alive, and stop them all (SIGTERM, then SIGKILL after a grace period) on Ctrl-C, when
//! the process marked `until_exit` finishes, or when a required process dies.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use omni_mecanum::config::{self, Invalid, Validate};
use omni_protocol::RobotName;
use serde::Deserialize;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::Command;
use tokio::sync::mpsc;
use tracing::{error, info, warn};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The launch file (see configs/launch/).
    pub file: PathBuf,
    /// Override the robot name of the file.
    #[arg(long)]
    pub robot: Option<String>,
    /// Override the endpoint of the file (the router listens there, the nodes connect there).
    #[arg(long)]
    pub endpoint: Option<String>,
}

/// A launch file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    #[serde(default)]
    pub settings: Settings,
    #[serde(rename = "process")]
    pub processes: Vec<ProcessSpec>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    pub robot: String,
    pub endpoint: String,
    pub grace_s: f64,
    pub alive_timeout_s: f64,
    /// A Zenoh config (JSON5) given as `--zenoh` to every process but the router that has no
    /// `--zenoh` of its own, and used by the launcher's own session (`--connect` from
    /// `endpoint` still applies on top of it).
    pub zenoh: Option<String>,
    /// The Zenoh user the launcher's own session (waiting for liveliness) authenticates as;
    /// default: $OMNI_ZENOH_USER. The password comes from $OMNI_ZENOH_CREDENTIALS. Each
    /// process names its own user with `--user` in its `args`.
    pub user: Option<String>,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            robot: "robot".into(),
            endpoint: omni_runtime::args::DEFAULT_ROUTER.into(),
            grace_s: 3.0,
            alive_timeout_s: 15.0,
            zenoh: None,
            user: None,
        }
    }
}

/// One process: an `omni` subcommand and its arguments.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Prefix of its log lines; for nodes, also the liveliness name to wait for.
    pub name: String,
    /// `omni` arguments, subcommand first. `--robot` and `--connect` (or `--listen` for the
    /// router) are added from `[settings]` unless given here.
    pub args: Vec<String>,
    /// Seconds to wait before starting it.
    #[serde(default)]
    pub delay_s: f64,
    /// If it dies (exits unsuccessfully), stop everything and fail naming it.
    #[serde(default = "yes")]
    pub required: bool,
    /// When it exits successfully the launch is over (the planner, at the end of the course).
    #[serde(default)]
    pub until_exit: bool,
}

fn yes() -> bool {
    true
}

/// The subcommands that are nodes: they declare `alive/<subcommand>`.
const NODES: [&str; 5] = ["planner", "controller", "estimator", "simulator", "motor-bridge"];

impl Validate for LaunchFile {
    fn validate(&self) -> Result<(), Invalid> {
        RobotName::new(&self.settings.robot)
            .map_err(|e| Invalid::new("settings.robot", e.to_string()))?;
        if !(self.settings.grace_s.is_finite() && self.settings.grace_s >= 0.0) {
            return Err(Invalid::new("settings.grace_s", "must be >= 0"));
        }
        if self.processes.is_empty() {
            return Err(Invalid::new("process", "a launch file needs at least one [[process]]"));
        }
        for (i, p) in self.processes.iter().enumerate() {
            if p.args.is_empty() {
                return Err(Invalid::new(format!("process.{i}.args"), "needs a subcommand"));
            }
            if !(p.delay_s.is_finite() && p.delay_s >= 0.0) {
                return Err(Invalid::new(format!("process.{i}.delay_s"), "must be >= 0"));
            }
        }
        Ok(())
    }
}

impl LaunchFile {
    pub fn load(path: &Path) -> Result<LaunchFile, config::ConfigError> {
        config::load(path)
    }

    /// Sets `--flag value` in the arguments of the process named `name` (replacing it when
    /// present, appending otherwise).
    pub fn set_arg(&mut self, name: &str, flag: &str, value: &str) -> Result<()> {
        let p = self
            .processes
            .iter_mut()
            .find(|p| p.name == name)
            .ok_or_else(|| anyhow!("the launch file has no process named {name:?}"))?;
        match p.args.iter().position(|a| a == flag) {
            Some(i) if i + 1 < p.args.len() => p.args[i + 1] = value.to_owned(),
            _ => p.args.extend([flag.to_owned(), value.to_owned()]),
        }
        Ok(())
    }

    /// The full argument list of a process, with the shared settings added.
    pub fn command_line(&self, p: &ProcessSpec) -> Vec<String> {
        let mut args = p.args.clone();
        let has = |f: &str| p.args.iter().any(|a| a == f);
        let sub = p.args[0].as_str();
        if sub == "router" {
            if !has("--listen") {
                args.extend(["--listen".into(), self.settings.endpoint.clone()]);
            }
        } else {
            if !has("--robot") {
                args.extend(["--robot".into(), self.settings.robot.clone()]);
            }
            if !has("--connect") && !has("--zenoh") {
                args.extend(["--connect".into(), self.settings.endpoint.clone()]);
            }
            if let Some(zenoh) = self.settings.zenoh.as_ref().filter(|_| !has("--zenoh")) {
                args.extend(["--zenoh".into(), zenoh.clone()]);
            }
        }
        args
    }
}

/// How a launch ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// The `until_exit` process finished successfully.
    Done,
    /// Ctrl-C / SIGTERM.
    Interrupted,
    /// The caller's own future finished first.
    Stopped,
}

struct Running {
    name: String,
    required: bool,
    until_exit: bool,
    pid: u32,
    exited: bool,
}

type Exit = (usize, std::process::ExitStatus);

/// The children of a started launch.
pub struct Launched {
    file: LaunchFile,
    procs: Vec<Running>,
    exits: mpsc::UnboundedReceiver<Exit>,
}

/// Starts every process of `file` (in order, honouring delays) and waits until the nodes are
/// alive. `log` receives every child log line, prefixed with the process name.
pub async fn start(file: LaunchFile, log: mpsc::UnboundedSender<String>) -> Result<Launched> {
    let exe = std::env::current_exe().context("cannot find the omni executable")?;
    let (exit_tx, exits) = mpsc::unbounded_channel();
    let mut launched = Launched { file: file.clone(), procs: Vec::new(), exits };
    for (i, spec) in file.processes.iter().enumerate() {
        if spec.delay_s > 0.0 {
            tokio::time::sleep(Duration::from_secs_f64(spec.delay_s)).await;
        }
        let args = file.command_line(spec);
        let mut cmd = Command::new(&exe);
        cmd.args(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .kill_on_drop(true);
        // SAFETY: prctl in the forked child before exec touches no memory of the parent. It
        // makes the child get SIGTERM if the launcher dies without stopping it (even kill -9).
        // The fork happens on the thread that awaits `start` (the main thread under
        // `block_on`), which lives as long as the launcher.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot start {}: omni {}", spec.name, args.join(" ")))?;
        let pid = child.id().unwrap_or(0);
        info!(process = %spec.name, pid, "launched: omni {}", args.join(" "));
        let out = child
            .stdout
            .take()
            .map(|s| Box::new(s) as Box<dyn tokio::io::AsyncRead + Unpin + Send>);
        let err = child
            .stderr
            .take()
            .map(|s| Box::new(s) as Box<dyn tokio::io::AsyncRead + Unpin + Send>);
        for stream in [out, err].into_iter().flatten() {
            let (name, log) = (spec.name.clone(), log.clone());
            tokio::spawn(async move {
                let mut lines = BufReader::new(stream).lines();
                while let Ok(Some(line)) = lines.next_line().await {
                    let _ = log.send(format!("[{name}] {line}"));
                }
            });
        }
        let tx = exit_tx.clone();
        tokio::spawn(async move {
            if let Ok(status) = child.wait().await {
                let _ = tx.send((i, status));
            }
        });
        launched.procs.push(Running {
            name: spec.name.clone(),
            required: spec.required,
            until_exit: spec.until_exit,
            pid,
            exited: false,
        });
    }
    if let Err(e) = launched.wait_alive().await {
        launched.stop_all().await;
        return Err(e);
    }
    Ok(launched)
}

impl Launched {
    /// PIDs by process name.
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.procs.iter().map(|p| (p.name.clone(), p.pid)).collect()
    }

    async fn wait_alive(&mut self) -> Result<()> {
        let nodes: Vec<String> = self
            .file
            .processes
            .iter()
            .filter(|p| NODES.contains(&p.args[0].as_str()))
            .map(|p| p.args[0].clone())
            .collect();
        if nodes.is_empty() {
            return Ok(());
        }
        let robot = RobotName::new(&self.file.settings.robot)?;
        let args = omni_runtime::ZenohArgs {
            zenoh: self.file.settings.zenoh.as_ref().map(PathBuf::from),
            connect: vec![self.file.settings.endpoint.clone()],
            user: self.file.settings.user.clone(),
            ..Default::default()
        };
        let session = omni_runtime::session::open(&args).await?;
        let timeout = Duration::from_secs_f64(self.file.settings.alive_timeout_s);
        let names: Vec<&str> = nodes.iter().map(String::as_str).collect();
        let wait = omni_runtime::liveliness::wait_for(&session, &robot, &names, timeout);
        tokio::pin!(wait);
        // A node that dies while we wait is reported as such, not as "not alive".
        let result = tokio::select! {
            r = &mut wait => r,
            Some((i, status)) = self.exits.recv() => {
                self.procs[i].exited = true;
                Err(anyhow!("{} exited during startup ({status})", self.procs[i].name))
            }
        };
        let _ = session.close().await;
        result?;
        info!("all nodes alive: {}", names.join(", "));
        Ok(())
    }

    /// Supervises until the `until_exit` process finishes, a signal arrives, `until` resolves,
    /// or a required process dies (an error naming it). Always stops every child.
    pub async fn supervise(
        mut self,
        until: impl std::future::Future<Output = ()>,
    ) -> Result<Outcome> {
        tokio::pin!(until);
        let result = loop {
            tokio::select! {
                sig = omni_runtime::shutdown_signal() => {
                    info!("{sig}: stopping every process");
                    break Ok(Outcome::Interrupted);
                }
                () = &mut until => break Ok(Outcome::Stopped),
                Some((i, status)) = self.exits.recv() => {
                    let p = &mut self.procs[i];
                    p.exited = true;
                    if p.until_exit && status.success() {
                        info!(process = %p.name, "finished: stopping the rest");
                        break Ok(Outcome::Done);
                    }
                    if p.required && !status.success() {
                        error!(process = %p.name, "required process died ({status})");
                        break Err(anyhow!("required process {} died ({status})", p.name));
                    }
                    warn!(process = %p.name, "process exited ({status})");
                }
            }
        };
        self.stop_all().await;
        result
    }

    /// SIGTERM every child, the router last (nodes zero their outputs and close their sessions
    /// through it), then SIGKILL whatever is left after the grace period.
    pub async fn stop_all(&mut self) {
        let grace = Duration::from_secs_f64(self.file.settings.grace_s);
        for routers in [false, true] {
            let group: Vec<usize> = (0..self.procs.len())
                .filter(|&i| !self.procs[i].exited && (self.procs[i].name == "router") == routers)
                .collect();
            for &i in &group {
                signal(self.procs[i].pid, libc::SIGTERM);
            }
            let deadline = tokio::time::Instant::now() + grace;
            while group.iter().any(|&i| !self.procs[i].exited) {
                match tokio::time::timeout_at(deadline, self.exits.recv()).await {
                    Ok(Some((i, _))) => self.procs[i].exited = true,
                    Ok(None) => break,
                    Err(_) => {
                        for &i in group.iter().filter(|&&i| !self.procs[i].exited) {
                            warn!(process = %self.procs[i].name, "did not stop within {grace:?}: SIGKILL");
                            signal(self.procs[i].pid, libc::SIGKILL);
                        }
                        break;
                    }
                }
            }
        }
    }
}

fn signal(pid: u32, sig: i32) {
    if pid != 0 {
        // SAFETY: kill(2) on our own child has no memory-safety preconditions.
        unsafe {
            libc::kill(pid as i32, sig);
        }
    }
}

/// Prints child log lines to stderr as they come.
pub fn print_logs() -> mpsc::UnboundedSender<String> {
    let (tx, mut rx) = mpsc::unbounded_channel::<String>();
    tokio::spawn(async move {
        while let Some(line) = rx.recv().await {
            eprintln!("{line}");
        }
    });
    tx
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    let mut file = LaunchFile::load(&args.file)?;
    if let Some(robot) = args.robot {
        file.settings.robot = robot;
    }
    if let Some(endpoint) = args.endpoint {
        file.settings.endpoint = endpoint;
    }
    file.validate().map_err(|e| {
        crate::BadInput(format!("{}: {}: {}", args.file.display(), e.key, e.message))
    })?;
    omni_runtime::block_on(async move {
        let launched = start(file, print_logs()).await?;
        match launched.supervise(std::future::pending()).await? {
            Outcome::Done | Outcome::Interrupted | Outcome::Stopped => Ok(()),
        }
    })?
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_sim_launch_is_valid_and_gets_shared_settings() {
        let file = LaunchFile::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/launch/sim.toml"
        )))
        .unwrap();
        let router = &file.processes[0];
        assert_eq!(file.command_line(router), ["router", "--listen", "tcp/127.0.0.1:7447"]);
        let planner = file.processes.iter().find(|p| p.name == "planner").unwrap();
        assert!(planner.until_exit);
        let cl = file.command_line(planner);
        assert_eq!(&cl[cl.len() - 4..], ["--robot", "robot", "--connect", "tcp/127.0.0.1:7447"]);
    }

    #[test]
    fn settings_zenoh_goes_to_every_process_but_the_router() {
        let file: LaunchFile = config::parse(
            "t.toml",
            "[settings]\nendpoint = \"tcp/10.0.0.1:7447\"\nzenoh = \"laptop.json5\"\n\
             [[process]]\nname = \"router\"\nargs = [\"router\"]\n\
             [[process]]\nname = \"planner\"\nargs = [\"planner\", \"--user\", \"planner\"]\n\
             [[process]]\nname = \"drive\"\nargs = [\"drive\", \"--zenoh\", \"own.json5\"]\n",
        )
        .unwrap();
        assert_eq!(
            file.command_line(&file.processes[0]),
            ["router", "--listen", "tcp/10.0.0.1:7447"]
        );
        assert_eq!(
            file.command_line(&file.processes[1]),
            [
                "planner",
                "--user",
                "planner",
                "--robot",
                "robot",
                "--connect",
                "tcp/10.0.0.1:7447",
                "--zenoh",
                "laptop.json5"
            ]
        );
        assert_eq!(
            file.command_line(&file.processes[2]),
            ["drive", "--zenoh", "own.json5", "--robot", "robot"]
        );
    }

    #[test]
    fn shipped_deployment_launches_are_valid() {
        for name in ["robot.toml", "laptop.toml", "robot-tls.toml", "laptop-tls.toml"] {
            let path =
                Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/launch").join(name);
            let file = LaunchFile::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            file.validate().unwrap_or_else(|e| panic!("{name}: {}: {}", e.key, e.message));
            let zenoh = file.settings.zenoh.as_deref().unwrap_or_else(|| panic!("{name}: zenoh"));
            let zenoh = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(zenoh);
            assert!(zenoh.exists(), "{name}: {} does not exist", zenoh.display());
            for p in file.processes.iter().filter(|p| p.args[0] != "router") {
                assert!(p.args.iter().any(|a| a == "--user"), "{name}: {} has no --user", p.name);
            }
        }
    }

    #[test]
    fn set_arg_replaces_or_appends() {
        let mut file: LaunchFile = config::parse(
            "t.toml",
            "[[process]]\nname = \"planner\"\nargs = [\"planner\", \"--course\", \"a.toml\"]\n",
        )
        .unwrap();
        file.set_arg("planner", "--course", "b.toml").unwrap();
        file.set_arg("planner", "--loops", "2").unwrap();
        assert_eq!(file.processes[0].args, ["planner", "--course", "b.toml", "--loops", "2"]);
        assert!(file.set_arg("nobody", "--x", "1").is_err());
    }

    #[test]
    fn empty_launch_is_refused_with_its_line() {
        let err = config::parse::<LaunchFile>("t.toml", "process = []\n").unwrap_err().to_string();
        assert!(err.contains("t.toml:1: process"), "{err}");
    }
}
