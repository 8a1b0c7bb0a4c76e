//! Running a launch: start each process (logs prefixed with its name), wait until every node
//! is alive, supervise, and stop them all (in reverse launch order, the router last: SIGTERM,
//! then SIGKILL after the grace period).

use std::path::PathBuf;
use std::process::Stdio;
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use omni_protocol::RobotName;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::Command;
use tokio::sync::mpsc;
use tracing::{error, info, warn};

use super::LaunchFile;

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
    let exe = match &file.settings.exe {
        Some(exe) => PathBuf::from(exe),
        None => std::env::current_exe().context("cannot find the omni executable")?,
    };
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
        let mut child = cmd.spawn().with_context(|| {
            format!("cannot start {}: {} {}", spec.name, exe.display(), args.join(" "))
        })?;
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
        let nodes = self.file.node_names();
        if nodes.is_empty() {
            return Ok(());
        }
        let args = omni_runtime::ZenohArgs {
            zenoh: self.file.settings.zenoh.as_ref().map(PathBuf::from),
            connect: vec![self.file.settings.endpoint.clone()],
            user: self.file.settings.user.clone(),
            ..Default::default()
        };
        let session = omni_runtime::session::open(&args).await?;
        let timeout = Duration::from_secs_f64(self.file.settings.alive_timeout_s);
        let wait = async {
            for (robot, names) in &nodes {
                let robot = RobotName::new(robot)?;
                let names: Vec<&str> = names.iter().map(String::as_str).collect();
                omni_runtime::liveliness::wait_for(&session, &robot, &names, timeout).await?;
            }
            anyhow::Ok(())
        };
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
        let names: Vec<String> =
            nodes.iter().map(|(robot, names)| format!("{robot}: {}", names.join(", "))).collect();
        info!("all nodes alive: {}", names.join("; "));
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

    /// Stops the children one at a time in reverse launch order, the routers last: a node
    /// stops before what it was started after (the motor bridge before the board emulator it
    /// writes its last zeros to; every node before the router it closes its session through).
    /// Each gets SIGTERM, and SIGKILL if it is still there after the grace period.
    pub async fn stop_all(&mut self) {
        let grace = Duration::from_secs_f64(self.file.settings.grace_s);
        let mut order: Vec<usize> = (0..self.procs.len()).rev().collect();
        order.sort_by_key(|&i| self.procs[i].name == "router");
        for i in order {
            if self.procs[i].exited {
                continue;
            }
            signal(self.procs[i].pid, libc::SIGTERM);
            let deadline = tokio::time::Instant::now() + grace;
            while !self.procs[i].exited {
                match tokio::time::timeout_at(deadline, self.exits.recv()).await {
                    Ok(Some((j, _))) => self.procs[j].exited = true,
                    Ok(None) => break,
                    Err(_) => {
                        warn!(process = %self.procs[i].name, "did not stop within {grace:?}: SIGKILL");
                        signal(self.procs[i].pid, libc::SIGKILL);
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
