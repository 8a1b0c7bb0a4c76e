//! `omni demo`: the whole stack in simulation on this machine. A router and every node as a
//! separate process (`configs/launch/sim.toml`), plus a recorder; the demo itself watches over
//! Zenoh like any other tool: one line per waypoint reached, a live status line, and at the end
//! the same table (or `--json` object) as `omni simulate`, a trajectory plot and an MCAP file.
//!
//! This module starts and stops the stack; [`watch`] follows the run (scored by the
//! `CourseTracker`), [`ui`] shows it, and `--stats` measures the nodes with
//! [`crate::run::proc_stats`].

pub mod fleet;
pub mod ui;
pub mod watch;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use omni_landmarks::LandmarkMap;
use omni_mecanum::config;
use omni_planner::Planner;
use omni_protocol::Pose2;
use omni_runtime::{CommonArgs, Node, ZenohArgs};
use tokio::sync::mpsc;

use crate::configs;
use crate::node::CameraKind;
use crate::plot::{self, CameraView, TrajectoryPlot};
use crate::run::launch::{self, LaunchFile, Outcome as LaunchOutcome};
use crate::run::{StackFiles, proc_stats, simulate};
use ui::Screen;
use watch::Watch;

/// The shipped launch file the demo runs.
pub const SIM_LAUNCH: &str = include_str!("../../../../../configs/launch/sim.toml");

/// The liveliness name the demo declares once it listens; the planner waits for it.
const WATCHER: &str = "demo";

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub files: StackFiles,
    /// The robot (default: the built-in configs/robot.toml).
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// Print one JSON object (the shape of `omni simulate --json`) instead of the table. Its
    /// count per waypoint (and in the table) is `statuses`: status reports the controller sent
    /// while driving there, one per controller step (it steps on every pose, 50 per second),
    /// not `omni simulate`'s `steps` (control ticks of dt_s).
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
    /// Robot name: every key is omni/<robot>/...
    #[arg(long, default_value = "robot", value_parser = parse_robot)]
    pub robot: omni_protocol::RobotName,
    /// The router's endpoint: the demo's router listens there and every node connects there.
    #[arg(long, default_value = omni_runtime::args::DEFAULT_ROUTER, value_name = "ENDPOINT")]
    pub connect: String,
    /// Show every node's log lines (default: warnings and errors only).
    #[arg(long, short)]
    pub verbose: bool,
    /// After the course, measure each node's memory and idle CPU for this many seconds.
    #[arg(long, value_name = "SECONDS")]
    pub stats: Option<f64>,
    /// Give up after this long, seconds.
    #[arg(long, default_value_t = 600.0)]
    pub timeout_s: f64,
    /// With --map: `detections`, the simulator models a tag detector; `rendered`, it renders
    /// the camera's frames on sense/image and `omni tags` detects the tags in them (the
    /// pixel chain the robot runs).
    #[arg(long, value_enum, default_value_t = CameraKind::Detections, requires = "map")]
    pub camera: CameraKind,
    /// Simulate this many robots on the one router, `robot1` .. `robotN` (`--robot` is then
    /// the names' prefix), each with its own nodes, each on the course shifted along y so that
    /// none overlap; one summary row per robot.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub robots: u16,
}

fn parse_robot(s: &str) -> Result<omni_protocol::RobotName, String> {
    omni_protocol::RobotName::new(s).map_err(|e| e.to_string())
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    let started = Instant::now();
    let course = configs::course(args.files.course.as_deref())?;
    // Load every file here first: a typo is one clear error, before any process starts.
    configs::controller(args.files.controller.as_deref())?;
    let plant = configs::plant(args.files.plant.as_deref())?;
    let robot = configs::robot(args.robot_config.as_deref())?;
    let waypoints: Vec<_> = Planner::new(&course).goals().iter().map(|g| g.0).collect();

    let mut file: LaunchFile = config::parse("<built-in configs/launch/sim.toml>", SIM_LAUNCH)?;
    file.settings.robot = args.robot.to_string();
    file.settings.endpoint = args.connect.clone();
    let path = |p: &PathBuf| p.display().to_string();
    if let Some(p) = &args.files.course {
        file.set_arg("planner", "--course", &path(p))?;
    }
    if let Some(p) = &args.files.controller {
        file.set_arg("controller", "--controller", &path(p))?;
    }
    if let Some(p) = &args.files.plant {
        file.set_arg("simulator", "--plant", &path(p))?;
    }
    if let Some(p) = &args.robot_config {
        file.set_arg("simulator", "--robot-config", &path(p))?;
        file.set_arg("estimator", "--robot-config", &path(p))?;
        file.set_arg("controller", "--robot-config", &path(p))?;
    }
    if let Some(p) = &args.files.ekf {
        // Checked here too, for the same reason as the map below.
        let _: omni_estimator::FilterConfig = omni_mecanum::config::load(p)?;
        file.set_arg("estimator", "--ekf", &path(p))?;
    }
    let mut map: Option<(LandmarkMap, CameraView)> = None;
    if let Some(p) = &args.files.map {
        // Load it here too: a bad map is one clear error before any process starts.
        let walls = simulate::localization(&args.files, Default::default())?.walls().cloned();
        map = walls.map(|w| (w, plot::layers::camera_view(&robot, &plant)));
        file.set_arg("simulator", "--map", &path(p))?;
        if args.camera == CameraKind::Rendered {
            file.set_arg("simulator", "--camera", "rendered")?;
            let mut tags = vec!["tags".to_owned(), "--map".to_owned(), path(p)];
            if let Some(r) = &args.robot_config {
                tags.extend(["--robot-config".to_owned(), path(r)]);
            }
            let at = file.processes.iter().position(|p| p.name == "simulator").map_or(1, |i| i + 1);
            file.processes.insert(
                at,
                launch::ProcessSpec {
                    name: "tags".into(),
                    args: tags,
                    delay_s: 0.0,
                    required: true,
                    until_exit: false,
                },
            );
        }
        if args.files.slam {
            file.set_flag("estimator", "--slam")?;
        } else {
            file.set_arg("estimator", "--map", &path(p))?;
        }
    }
    if let Some(seed) = args.files.seed {
        file.set_arg("simulator", "--seed", &seed.to_string())?;
    }
    // Checked here: a typo is one clear error before any process starts.
    if configs::parse_pose(&args.files.initial_pose)? != Pose2::default() {
        file.set_arg("simulator", "--initial-pose", &args.files.initial_pose)?;
        file.set_arg("estimator", "--initial-pose", &args.files.initial_pose)?;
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
    // The demo ends the launch itself once it has seen the last waypoint reached and the planner
    // leave (after the last waypoint's settle; and, with --stats, once it has measured the idle
    // nodes); the planner exiting at the end is expected. The course starts only once the demo
    // is listening, so it sees every goal from the first.
    for p in file.processes.iter_mut().filter(|p| p.name == "planner") {
        p.until_exit = false;
    }
    file.set_arg("planner", "--wait-for", WATCHER)?;
    if args.robots > 1 {
        return run_fleet(file, &course, &args, map.as_ref(), started);
    }
    let common = CommonArgs {
        robot: args.robot.clone(),
        zenoh: ZenohArgs { connect: vec![args.connect.clone()], ..Default::default() },
    };

    omni_runtime::block_on(async move {
        let logs = child_logs(args.verbose);
        let launched = launch::start(file, logs).await.context("starting the stack")?;
        let pids = launched.pids();
        let node = Node::start("demo-watch", &common).await?;
        let watch = Watch::new(&course, started);
        let (done_tx, mut done_rx) = mpsc::channel::<Watch>(1);
        let timeout = Duration::from_secs_f64(args.timeout_s);
        let stats_s = args.stats;
        let screen = Screen::for_stdout(args.json);
        let watcher = async move {
            match watch.run(&node, WATCHER, screen, timeout).await {
                Ok(watch) => {
                    if let Some(s) = stats_s {
                        let stats = proc_stats::measure(&pids, s).await;
                        print!("{}", proc_stats::table(&stats, "idle CPU"));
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
            (_, Some(watch)) if watch.done() => {
                finish(&watch, &waypoints, map.as_ref(), &args, started)
            }
            (_, Some(watch)) => {
                finish(&watch, &waypoints, map.as_ref(), &args, started)?;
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

/// `map`: the landmarks on the walls and the camera, for the plot's layers (SLAM's estimates
/// are not drawn: the demo does not see them).
fn finish(
    watch: &Watch,
    waypoints: &[Pose2],
    map: Option<&(LandmarkMap, CameraView)>,
    args: &Args,
    started: Instant,
) -> Result<()> {
    let outcome = watch.outcome();
    let wall_time_s = started.elapsed().as_secs_f64();
    let mut plot = TrajectoryPlot {
        title: "omni demo".into(),
        samples: watch.samples.clone(),
        waypoints: waypoints.to_vec(),
        ..Default::default()
    };
    plot::layers::add_map_layers(&mut plot, map.map(|(w, c)| (w, *c)), None);
    crate::plot::write_trajectory(&args.plot, &plot)
        .with_context(|| format!("writing the plot {}", args.plot.display()))?;
    if args.json {
        simulate::print_json(&outcome, wall_time_s, simulate::Counts::Statuses)?;
    } else {
        simulate::print_waypoints(&outcome, simulate::Counts::Statuses);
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

/// `--robots N` ([`fleet`]): the single robot's launch grown to N robots and watched, each by
/// its own [`Watch`].
fn run_fleet(
    template: LaunchFile,
    course: &omni_planner::Course,
    args: &Args,
    map: Option<&(LandmarkMap, CameraView)>,
    started: Instant,
) -> Result<()> {
    let robots = fleet::names(&args.robot, usize::from(args.robots)).map_err(|e| {
        crate::BadInput(format!("--robot {} --robots {}: {e}", args.robot, args.robots))
    })?;
    let spacing = fleet::spacing_m(course);
    let initial = configs::parse_pose(&args.files.initial_pose)?;
    let dir = std::env::temp_dir().join(format!("omni-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut courses = Vec::new();
    for (i, robot) in robots.iter().enumerate() {
        let shifted = fleet::shifted(course, i as f64 * spacing);
        let path = dir.join(format!("course-{robot}.toml"));
        std::fs::write(&path, toml::to_string(&shifted)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        courses.push((shifted, path));
    }
    let mut file = fleet::expand(&template, &robots, |i, name| {
        let pose = fleet::start_pose(initial, i, spacing);
        let pose = format!("{},{},{}", pose.x, pose.y, pose.theta);
        match name {
            "planner" => vec![("--course".into(), courses[i].1.display().to_string())],
            "simulator" | "estimator" => vec![("--initial-pose".into(), pose)],
            _ => Vec::new(),
        }
    });
    file.settings.robot = robots[0].to_string();
    for p in file.processes.iter_mut().filter(|p| p.name == "record") {
        p.args.push("omni/**".into());
    }
    let common = |robot: &omni_protocol::RobotName| CommonArgs {
        robot: robot.clone(),
        zenoh: ZenohArgs { connect: vec![args.connect.clone()], ..Default::default() },
    };
    let timeout = Duration::from_secs_f64(args.timeout_s);
    let result = omni_runtime::block_on(async {
        let launched =
            launch::start(file, child_logs(args.verbose)).await.context("starting the stack")?;
        let (done_tx, mut done_rx) = mpsc::channel(robots.len());
        let mut watchers = Vec::new();
        let json = args.json;
        for (robot, (shifted, _)) in robots.iter().zip(&courses) {
            let node = Node::start("demo-watch", &common(robot)).await?;
            let (watch, done_tx, robot) =
                (Watch::new(shifted, started), done_tx.clone(), robot.clone());
            watchers.push(tokio::spawn(async move {
                match watch.run(&node, WATCHER, ui::Screen::Quiet, timeout).await {
                    Ok(watch) => {
                        if !json {
                            println!(
                                "{robot}: {}",
                                if watch.done() { "course done" } else { "course not done" }
                            );
                        }
                        let _ = done_tx.send((robot, watch)).await;
                    }
                    Err(e) => eprintln!("demo: {robot}: {e:#}"),
                }
                node.close("done").await;
            }));
        }
        drop(done_tx);
        let all_watched = async move {
            for w in watchers {
                let _ = w.await;
            }
        };
        let outcome = launched.supervise(all_watched).await?;
        let mut watches = Vec::new();
        while let Ok(w) = done_rx.try_recv() {
            watches.push(w);
        }
        watches.sort_by(|a, b| {
            a.0.as_str().len().cmp(&b.0.as_str().len()).then(a.0.as_str().cmp(b.0.as_str()))
        });
        if matches!(outcome, LaunchOutcome::Interrupted) {
            anyhow::bail!("interrupted");
        }
        finish_fleet(&watches, robots.len(), map, args, started)
    });
    let _ = std::fs::remove_dir_all(&dir);
    result?
}

fn finish_fleet(
    watches: &[(omni_protocol::RobotName, Watch)],
    robots: usize,
    map: Option<&(LandmarkMap, CameraView)>,
    args: &Args,
    started: Instant,
) -> Result<()> {
    let wall_time_s = started.elapsed().as_secs_f64();
    let mut plot =
        TrajectoryPlot { title: format!("omni demo: {robots} robots"), ..Default::default() };
    for (_, watch) in watches {
        plot.samples.extend(watch.samples.iter().cloned());
        let outcome = watch.outcome();
        plot.waypoints.extend(outcome.waypoints.iter().filter(|w| !w.look).map(|w| w.goal));
    }
    plot::layers::add_map_layers(&mut plot, map.map(|(w, c)| (w, *c)), None);
    crate::plot::write_trajectory(&args.plot, &plot)
        .with_context(|| format!("writing the plot {}", args.plot.display()))?;
    if args.json {
        let each: Vec<serde_json::Value> = watches
            .iter()
            .map(|(robot, w)| {
                let mut v =
                    simulate::json_summary(&w.outcome(), wall_time_s, simulate::Counts::Statuses);
                v["robot"] = robot.as_str().into();
                v
            })
            .collect();
        simulate::write_json(&serde_json::json!({"robots": each, "wall_time_s": wall_time_s}))?;
    } else {
        for row in fleet::summary_rows(watches) {
            println!("{row}");
        }
        println!("wall time {wall_time_s:.1} s");
        println!("plot: {}", args.plot.display());
        if !args.no_record {
            println!("recording: {} (omni info {0})", args.record.display());
        }
    }
    let done = watches.iter().filter(|(_, w)| w.done()).count();
    if watches.len() < robots || done < robots {
        anyhow::bail!(
            "{} of {robots} robots finished their course within {:.0} s",
            done,
            args.timeout_s
        );
    }
    Ok(())
}
