//! `omni demo`: the whole stack in simulation on this machine. A router and every node as a
//! separate process (`configs/launch/sim.toml`), plus a recorder; the demo itself watches over
//! Zenoh like any other tool: one line per waypoint reached, a live status line, and at the end
//! the same table (or `--json` object) as `omni simulate`, a trajectory plot and an MCAP file.

use std::collections::HashMap;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use omni_mecanum::config;
use omni_planner::Planner;
use omni_protocol::{Goal, GoalState, GoalStatus, Pose2, PoseEstimate, Topic, TwistCmd};
use omni_runtime::{CommonArgs, Node, ZenohArgs};
use tokio::sync::mpsc;

use crate::configs;
use crate::plot::{TrajectoryPlot, TrajectorySample};
use crate::run::launch::{self, LaunchFile, Outcome as LaunchOutcome};
use crate::run::simulate;
use omni_lockstep::{Outcome, WaypointResult};

/// The shipped launch file the demo runs.
pub const SIM_LAUNCH: &str = include_str!("../../../../configs/launch/sim.toml");

/// The liveliness name the demo declares once it listens; the planner waits for it.
const WATCHER: &str = "demo";

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The course (default: the built-in configs/courses/seed-sim.toml).
    #[arg(long, value_name = "FILE")]
    pub course: Option<PathBuf>,
    /// Controller parameters (default: the built-in configs/controller/default.toml).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// The simulated plant (default: the built-in configs/plants/ideal.toml).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// The robot (default: the built-in configs/robot.toml).
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// Print one JSON object (the shape of `omni simulate --json`) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Trajectory plot (.svg or .png).
    #[arg(long, value_name = "FILE", default_value = "omni-demo.svg")]
    pub plot: PathBuf,
    /// MCAP recording of every key of the robot.
    #[arg(long, value_name = "FILE", default_value = "omni-demo.mcap")]
    pub record: PathBuf,
    /// Do not record.
    #[arg(long)]
    pub no_record: bool,
    /// Robot name.
    #[arg(long, default_value = "robot")]
    pub robot: String,
    /// Where the router listens (the nodes connect there).
    #[arg(long, default_value = omni_runtime::args::DEFAULT_ROUTER)]
    pub endpoint: String,
    /// Show every node's log lines (default: warnings and errors only).
    #[arg(long, short)]
    pub verbose: bool,
    /// After the course, measure each node's memory and idle CPU for this many seconds.
    #[arg(long, value_name = "SECONDS")]
    pub stats: Option<f64>,
    /// Give up after this long.
    #[arg(long, default_value_t = 600.0)]
    pub timeout_s: f64,
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    let started = Instant::now();
    let course = configs::course(args.course.as_deref())?;
    // Load every file here first: a typo is one clear error, before any process starts.
    configs::controller(args.controller.as_deref())?;
    configs::plant(args.plant.as_deref())?;
    configs::robot(args.robot_config.as_deref())?;
    let goals = Planner::new(&course).goals().to_vec();
    let total = Planner::new(&course).total_goals();

    let mut file: LaunchFile = config::parse("<built-in configs/launch/sim.toml>", SIM_LAUNCH)?;
    file.settings.robot = args.robot.clone();
    file.settings.endpoint = args.endpoint.clone();
    let path = |p: &PathBuf| p.display().to_string();
    if let Some(p) = &args.course {
        file.set_arg("planner", "--course", &path(p))?;
    }
    if let Some(p) = &args.controller {
        file.set_arg("controller", "--controller", &path(p))?;
    }
    if let Some(p) = &args.plant {
        file.set_arg("simulator", "--plant", &path(p))?;
    }
    if let Some(p) = &args.robot_config {
        file.set_arg("simulator", "--robot-config", &path(p))?;
        file.set_arg("estimator", "--robot-config", &path(p))?;
    }
    if !args.no_record {
        // The recorder is one more process, started right after the router.
        file.processes.insert(
            1,
            launch::ProcessSpec {
                name: "record".into(),
                args: vec!["record".into(), "-o".into(), path(&args.record)],
                delay_s: 0.0,
                required: false,
                until_exit: false,
            },
        );
    }
    // The demo ends the launch itself once it has seen the last waypoint reached (and, with
    // --stats, measured the idle nodes); the planner exiting at the end is expected. The course
    // starts only once the demo is listening, so it sees every goal from the first.
    for p in file.processes.iter_mut().filter(|p| p.name == "planner") {
        p.until_exit = false;
    }
    file.set_arg("planner", "--wait-for", WATCHER)?;
    let common = CommonArgs {
        robot: omni_protocol::RobotName::new(&args.robot)?,
        zenoh: ZenohArgs { connect: vec![args.endpoint.clone()], ..Default::default() },
    };

    omni_runtime::block_on(async move {
        let logs = child_logs(args.verbose);
        let launched = launch::start(file, logs).await.context("starting the stack")?;
        let pids = launched.pids();
        let node = Node::start("demo-watch", &common).await?;
        let watch = Watch::new(goals, total, started);
        let (done_tx, mut done_rx) = mpsc::channel::<Watch>(1);
        let timeout = Duration::from_secs_f64(args.timeout_s);
        let stats_s = args.stats;
        let json = args.json;
        let watcher = async move {
            match watch.run(&node, json, timeout).await {
                Ok(watch) => {
                    if let Some(s) = stats_s {
                        print_stats(&pids, s).await;
                    }
                    let _ = done_tx.send(watch).await;
                }
                Err(e) => eprintln!("demo: {e:#}"),
            }
            node.close("done").await;
        };
        let outcome = launched.supervise(watcher).await?;
        let watch = done_rx.try_recv().ok();
        match (outcome, watch) {
            (LaunchOutcome::Interrupted, _) => anyhow::bail!("interrupted"),
            (_, Some(watch)) if watch.done => finish(&watch, &args, started),
            (_, Some(watch)) => {
                finish(&watch, &args, started)?;
                anyhow::bail!("the course did not finish within {:.0} s", args.timeout_s)
            }
            (_, None) => anyhow::bail!("the stack stopped before the course was done"),
        }
    })?
}

/// Child log lines: all with --verbose, else warnings and errors.
fn child_logs(verbose: bool) -> mpsc::UnboundedSender<String> {
    let (tx, mut rx) = mpsc::unbounded_channel::<String>();
    tokio::spawn(async move {
        while let Some(line) = rx.recv().await {
            if verbose
                || line.contains("WARN")
                || line.contains("ERROR")
                || line.contains("] error:")
            {
                eprintln!("{line}");
            }
        }
    });
    tx
}

/// What the demo sees of the run.
struct Watch {
    goals: Vec<(Pose2, omni_protocol::Tolerance)>,
    total: Option<u64>,
    started: Instant,
    /// Goal id -> the waypoint visit it stands for.
    visits: HashMap<u32, WaypointResult>,
    order: Vec<u32>,
    next_index: usize,
    loop_index: u32,
    pose: Option<Pose2>,
    truth: Option<Pose2>,
    samples: Vec<TrajectorySample>,
    steps: u64,
    active: Option<u32>,
    first_motion_s: Option<f64>,
    done: bool,
}

impl Watch {
    fn new(
        goals: Vec<(Pose2, omni_protocol::Tolerance)>,
        total: Option<u64>,
        started: Instant,
    ) -> Self {
        Self {
            goals,
            total,
            started,
            visits: HashMap::new(),
            order: Vec::new(),
            next_index: 0,
            loop_index: 0,
            pose: None,
            truth: None,
            samples: Vec::new(),
            steps: 0,
            active: None,
            first_motion_s: None,
            done: false,
        }
    }

    async fn run(mut self, node: &Node, json: bool, timeout: Duration) -> Result<Watch> {
        let mut goals = node.subscriber::<Goal>().await?;
        let mut statuses = node.subscriber::<GoalStatus>().await?;
        let mut poses = node.subscriber::<PoseEstimate>().await?;
        let mut truths = node.subscriber_on::<PoseEstimate>(Topic::SimTruth).await?;
        let mut twists = node.latest::<TwistCmd>().await?;
        // Listening now: let the planner start the course.
        let ready = node.robot().alive_key(WATCHER)?;
        let _ready = node
            .session()
            .liveliness()
            .declare_token(ready)
            .await
            .map_err(|e| anyhow::anyhow!("cannot declare liveliness: {e}"))?;
        let tty = std::io::stdout().is_terminal() && !json;
        let mut refresh =
            tokio::time::interval(Duration::from_millis(if tty { 100 } else { 2000 }));
        let deadline = tokio::time::Instant::now() + timeout;
        while !self.done {
            tokio::select! {
                () = tokio::time::sleep_until(deadline) => break,
                Some(g) = goals.recv() => self.on_goal(&g.msg),
                Some(s) = statuses.recv() => {
                    if let Some(line) = self.on_status(&s.msg) && !json {
                        if tty { print!("\r\x1b[2K"); }
                        println!("{line}");
                    }
                }
                Some(p) = poses.recv() => {
                    self.pose = Some(p.msg.pose);
                    self.samples.push(TrajectorySample {
                        t_s: self.started.elapsed().as_secs_f64(),
                        estimate: p.msg.pose,
                        truth: self.truth,
                    });
                }
                Some(t) = truths.recv() => self.truth = Some(t.msg.pose),
                Some(t) = twists.changed(), if self.first_motion_s.is_none() => {
                    if !t.msg.twist.is_zero() {
                        let s = self.started.elapsed().as_secs_f64();
                        self.first_motion_s = Some(s);
                        if !json {
                            if tty { print!("\r\x1b[2K"); }
                            println!("first motion command {s:.2} s after start");
                        }
                    }
                }
                _ = refresh.tick(), if !json => {
                    let line = self.status_line();
                    if tty { print!("\r\x1b[2K{line}"); } else { println!("{line}"); }
                    let _ = std::io::stdout().flush();
                }
            }
        }
        if tty {
            print!("\r\x1b[2K");
        }
        Ok(self)
    }

    fn on_goal(&mut self, goal: &Goal) {
        if self.visits.contains_key(&goal.id) || self.goals.is_empty() {
            return;
        }
        // A new id is the next waypoint, or the same one again (re-issued after an e-stop).
        let n = self.goals.len();
        let index = if self.goals[self.next_index % n].0 == goal.pose {
            let i = self.next_index % n;
            self.next_index += 1;
            i
        } else {
            (self.next_index + n - 1) % n
        };
        if index == 0 && self.next_index > n {
            self.loop_index = ((self.next_index - 1) / n) as u32;
        }
        self.order.push(goal.id);
        self.visits.insert(
            goal.id,
            WaypointResult {
                index,
                loop_index: self.loop_index,
                goal_id: goal.id,
                goal: goal.pose,
                steps: 0,
                reached: false,
                estimate: self.pose.unwrap_or_default(),
                truth: self.truth.unwrap_or_default(),
            },
        );
        self.active = Some(goal.id);
    }

    /// Counts a controller step; returns a line to print when a waypoint is reached.
    fn on_status(&mut self, status: &GoalStatus) -> Option<String> {
        self.steps += 1;
        let (pose, truth) = (self.pose.unwrap_or_default(), self.truth.unwrap_or_default());
        let n = self.goals.len();
        let visit = self.visits.get_mut(&status.id)?;
        match status.state {
            GoalState::Active if status.hold.is_none() => visit.steps += 1,
            GoalState::Reached if !visit.reached => {
                visit.reached = true;
                visit.estimate = pose;
                visit.truth = truth;
                let reached = self.visits.values().filter(|v| v.reached).count() as u64;
                if self.total.is_some_and(|t| reached >= t) {
                    self.done = true;
                }
                let v = &self.visits[&status.id];
                return Some(format!(
                    "waypoint {}/{} reached at {:6.2} s: goal ({:.3}, {:.3}, {:.3})  estimate ({:.3}, {:.3}, {:.3})  error {:.2} cm {:.2} deg",
                    v.index + 1,
                    n,
                    self.started.elapsed().as_secs_f64(),
                    v.goal.x,
                    v.goal.y,
                    v.goal.theta,
                    pose.x,
                    pose.y,
                    pose.theta,
                    (truth.x - v.goal.x).hypot(truth.y - v.goal.y) * 100.0,
                    omni_mecanum::wrap_angle(truth.theta - v.goal.theta).to_degrees().abs(),
                ));
            }
            _ => {}
        }
        None
    }

    fn status_line(&self) -> String {
        let n = self.goals.len();
        let visit = self.active.and_then(|id| self.visits.get(&id));
        let p = self.pose.unwrap_or_default();
        match visit {
            Some(v) => format!(
                "waypoint {}/{}  pose ({:6.3}, {:6.3}, {:6.3})  distance {:.3} m",
                v.index + 1,
                n,
                p.x,
                p.y,
                p.theta,
                (v.goal.x - p.x).hypot(v.goal.y - p.y)
            ),
            None => "waiting for the first goal".to_owned(),
        }
    }

    fn outcome(&self) -> Outcome {
        Outcome {
            waypoints: self.order.iter().filter_map(|id| self.visits.get(id).copied()).collect(),
            final_estimate: self.pose.unwrap_or_default(),
            final_truth: self.truth.unwrap_or_default(),
            steps: self.steps,
            sim_time_s: self.samples.last().map_or(0.0, |s| s.t_s),
            completed: self.done,
            refused: 0,
        }
    }
}

fn finish(watch: &Watch, args: &Args, started: Instant) -> Result<()> {
    let outcome = watch.outcome();
    let wall_time_s = started.elapsed().as_secs_f64();
    let plot = TrajectoryPlot {
        title: "omni demo".into(),
        samples: watch.samples.clone(),
        waypoints: watch.goals.iter().map(|g| g.0).collect(),
    };
    crate::plot::write_trajectory(&args.plot, &plot)
        .with_context(|| format!("writing the plot {}", args.plot.display()))?;
    if args.json {
        simulate::print_json(&outcome, wall_time_s)?;
    } else {
        simulate::print_waypoints(&outcome);
        println!("wall time {wall_time_s:.1} s");
        if let Some(s) = watch.first_motion_s {
            println!("first motion command {s:.2} s after start");
        }
        println!("plot: {}", args.plot.display());
        if !args.no_record {
            println!("recording: {} (omni info {0})", args.record.display());
        }
    }
    Ok(())
}

/// Resident memory (now and peak) and CPU while idle of every child, from /proc.
async fn print_stats(pids: &[(String, u32)], idle_s: f64) {
    let before: Vec<Option<u64>> = pids.iter().map(|(_, pid)| cpu_ticks(*pid)).collect();
    tokio::time::sleep(Duration::from_secs_f64(idle_s)).await;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    println!(
        "{:<12} {:>8} {:>12} {:>12} {:>10}",
        "process", "pid", "rss MB", "peak MB", "idle CPU"
    );
    for ((name, pid), before) in pids.iter().zip(before) {
        let (rss, peak) = memory_kb(*pid).unwrap_or((0, 0));
        let cpu = match (before, cpu_ticks(*pid)) {
            (Some(a), Some(b)) => format!("{:.2} %", (b - a) as f64 / hz / idle_s * 100.0),
            _ => "-".into(),
        };
        println!(
            "{name:<12} {pid:>8} {:>12.1} {:>12.1} {cpu:>10}",
            rss as f64 / 1024.0,
            peak as f64 / 1024.0
        );
    }
}

fn memory_kb(pid: u32) -> Option<(u64, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| {
        status.lines().find(|l| l.starts_with(name))?.split_whitespace().nth(1)?.parse::<u64>().ok()
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may contain spaces) start after the last ')'.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}
