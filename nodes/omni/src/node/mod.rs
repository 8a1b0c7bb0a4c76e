//! The node subcommands: each loads its configs, starts its node, and hands over to the node
//! crate's Zenoh shell.

pub mod camera;
pub mod megapi_emulator;
pub mod motor_bridge;
pub mod tags;

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use omni_runtime::{CommonArgs, Node, ZenohArgs};
use tracing::info;

use crate::{BadInput, configs};

#[derive(Debug, clap::Args)]
pub struct PlannerArgs {
    /// The course (default: the built-in configs/courses/seed-sim.toml).
    #[arg(long, value_name = "FILE")]
    pub course: Option<PathBuf>,
    /// Run the course this many times (0 = forever), overriding the file.
    #[arg(long)]
    pub loops: Option<u32>,
    /// Start the course only once these nodes are alive (comma-separated).
    #[arg(long, value_name = "NODE,...", value_delimiter = ',')]
    pub wait_for: Vec<String>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Exits 0 when the course is done (which ends an `omni launch`).
pub fn run_planner(args: PlannerArgs) -> Result<()> {
    omni_runtime::logging::init();
    let mut course = configs::course(args.course.as_deref())?;
    if let Some(loops) = args.loops {
        course.loops = loops;
    }
    let wait_for = args.wait_for;
    serve("planner", &args.common, |node| async move {
        if !wait_for.is_empty() {
            let names: Vec<&str> = wait_for.iter().map(String::as_str).collect();
            info!("waiting for {} before starting the course", names.join(", "));
            tokio::select! {
                r = node.wait_for(&names, std::time::Duration::from_secs(3600)) => r?,
                _ = omni_runtime::shutdown_signal() => return Ok(node),
            }
        }
        omni_planner::shell::run(&node, &course).await.map(|_| node)
    })
}

#[derive(Debug, clap::Args)]
pub struct ControllerArgs {
    /// Controller parameters (default: the built-in configs/controller/default.toml).
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// The robot, for the slowest motion its drive makes (calibrated dead zones): the controller
    /// never stops tighter than that (default: the built-in configs/robot.toml).
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run_controller(args: ControllerArgs) -> Result<()> {
    omni_runtime::logging::init();
    let params = configs::controller(args.controller.as_deref())?;
    let slowest = configs::robot(args.robot_config.as_deref())?.drive_model().slowest();
    serve("controller", &args.common, |node| async move {
        omni_controller::shell::run(&node, params, slowest).await.map(|()| node)
    })
}

#[derive(Debug, clap::Args)]
pub struct EstimatorArgs {
    /// The robot (default: the built-in configs/robot.toml).
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// Where the robot starts when no pose was published before: x,y,theta (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", default_value = "0,0,0", allow_hyphen_values = true)]
    pub initial_pose: String,
    /// Start at the origin (or at X,Y,THETA: `--reset=X,Y,THETA`, the `=` because a value may
    /// start with a minus) on purpose, not from the last published pose.
    #[arg(long, value_name = "X,Y,THETA", num_args = 0..=1, require_equals = true,
          default_missing_value = "0,0,0")]
    pub reset: Option<String>,
    /// Localize against the landmarks of this map (configs/maps/*.toml) with an EKF, fusing
    /// sense/landmarks; the camera's mounting is robot.toml's [camera].
    #[arg(long, value_name = "FILE", conflicts_with = "slam")]
    pub map: Option<PathBuf>,
    /// EKF-SLAM: map the landmarks as they are first seen (no map at the start).
    #[arg(long)]
    pub slam: bool,
    /// With --slam: write the map built to this file when the estimator stops (it loads with
    /// --map).
    #[arg(long, value_name = "FILE.toml", requires = "slam")]
    pub write_map: Option<PathBuf>,
    /// The filter's numbers, `[ekf]` and `[slam]` (with --map or --slam) [default: the
    /// built-in configs/estimator/default.toml].
    #[arg(long, value_name = "FILE")]
    pub ekf: Option<PathBuf>,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Resumes from the last published `state/pose` unless `--reset` says where to start.
pub fn run_estimator(args: EstimatorArgs) -> Result<()> {
    use omni_estimator::shell::Start;
    omni_runtime::logging::init();
    let robot = configs::robot(args.robot_config.as_deref())?;
    let fallback = configs::parse_pose(&args.initial_pose)?;
    let start = match &args.reset {
        Some(pose) => Start::Reset(configs::parse_pose(pose)?),
        None => Start::Resume { deadline: Start::RESUME_DEADLINE, fallback },
    };
    let mount = robot.camera.as_ref().map_or(omni_landmarks::CameraMount::CENTRE, Into::into);
    let filter: omni_estimator::FilterConfig =
        configs::load_or(args.ekf.as_deref(), configs::ESTIMATOR)?;
    let mut estimator = omni_estimator::Estimator::new(robot.geometry, fallback)
        .with_ekf(filter.ekf)
        .with_motor_lag(robot.drive.motor_lag());
    if let Some(path) = &args.map {
        let map: omni_landmarks::LandmarkMap = omni_mecanum::config::load(path)?;
        info!("localizing against {} landmarks of {}", map.len(), path.display());
        estimator = estimator.with_landmarks(&map, mount);
    } else if args.slam {
        info!("EKF-SLAM: mapping the landmarks as they are first seen");
        estimator = estimator.with_slam(filter.slam, mount);
    }
    let write_map = args.write_map.clone();
    serve("estimator", &args.common, |node| async move {
        let mut estimator = estimator;
        let result = omni_estimator::shell::run(&node, &mut estimator, start).await;
        if let (Some(path), Some(slam)) = (&write_map, estimator.slam_mut()) {
            slam.flush();
            let map = slam.map();
            std::fs::write(path, map.to_toml())
                .with_context(|| format!("writing the map to {}", path.display()))?;
            info!("wrote {} landmarks to {}", map.len(), path.display());
        }
        result.map(|()| node)
    })
}

#[derive(Debug, clap::Args)]
pub struct SimulatorArgs {
    /// The robot as the drive mapping knows it (default: the built-in configs/robot.toml).
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// The simulated plant (default: the built-in configs/plants/ideal.toml).
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// Plant steps per second (wall time).
    #[arg(long, default_value_t = 50.0)]
    pub rate_hz: f64,
    /// Steps per second while the wheels are stopped and no command is obeyed.
    #[arg(long, default_value_t = 5.0)]
    pub idle_rate_hz: f64,
    /// Where the robot starts: x,y,theta (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", default_value = "0,0,0", allow_hyphen_values = true)]
    pub initial_pose: String,
    /// A landmark map (configs/maps/*.toml): the simulated camera (robot.toml's and the plant
    /// file's [camera]) sees its tags and publishes sense/landmarks. Without it, no camera.
    #[arg(long, value_name = "FILE")]
    pub map: Option<PathBuf>,
    /// The plant's noise seed (the camera's too) [default: the plant file's `seed`].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// With --map: `detections` models a tag detector and publishes sense/landmarks;
    /// `rendered` draws the camera's frames pixel for pixel and publishes them on
    /// sense/image, for `omni tags` to detect.
    #[arg(long, value_enum, default_value_t = CameraKind::Detections, requires = "map")]
    pub camera: CameraKind,
    #[command(flatten)]
    pub common: CommonArgs,
}

/// What the simulated camera gives (`omni simulator --camera`, `omni demo --camera`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraKind {
    /// A model of a detector's output: sense/landmarks.
    Detections,
    /// The frames: sense/image.
    Rendered,
}

pub fn run_simulator(args: SimulatorArgs) -> Result<()> {
    omni_runtime::logging::init();
    let robot = configs::robot(args.robot_config.as_deref())?;
    let mut plant = configs::plant(args.plant.as_deref())?;
    if let Some(seed) = args.seed {
        plant.seed = seed;
    }
    let initial = configs::parse_pose(&args.initial_pose)?;
    if !(args.rate_hz.is_finite() && (1.0..=1000.0).contains(&args.rate_hz)) {
        return Err(BadInput(format!("--rate-hz {}: must be 1..=1000", args.rate_hz)).into());
    }
    let mut core = omni_simulator::SimulatorCore::new(&robot, &plant, initial);
    let mut rendered = None;
    if let Some(path) = &args.map
        && args.camera == CameraKind::Rendered
    {
        let map: omni_landmarks::LandmarkMap = omni_mecanum::config::load(path)?;
        let (renderer, clock) = omni_simulator::Renderer::for_robot(&robot, &plant, &map);
        let c = renderer.camera();
        info!(
            "rendered camera: {} landmarks of {}, {} x {} px (fx {:.1} px), {} Hz on sense/image",
            map.len(),
            path.display(),
            c.width_px,
            c.height_px,
            c.fx_px,
            plant.camera.unwrap_or_default().rate_hz
        );
        rendered = Some((renderer, clock));
    } else if let Some(path) = &args.map {
        let map: omni_landmarks::LandmarkMap = omni_mecanum::config::load(path)?;
        let camera = omni_simulator::SimCamera::for_robot(&robot, &plant, &map);
        let c = camera.config();
        info!(
            "camera: {} landmarks of {}, {} Hz, {} s latency, {}-{} m, fov {:.0} deg{}",
            map.len(),
            path.display(),
            c.rate_hz,
            c.latency_s,
            c.min_range_m,
            c.max_range_m,
            camera.fov_rad().to_degrees(),
            if robot.camera.is_none() { " (no [camera] in robot.toml: on the centre)" } else { "" }
        );
        core = core.with_camera(camera);
    }
    if !(args.idle_rate_hz.is_finite() && args.idle_rate_hz >= 1.0) {
        return Err(BadInput(format!("--idle-rate-hz {}: must be >= 1", args.idle_rate_hz)).into());
    }
    let (rate_hz, idle_rate_hz) = (args.rate_hz, args.idle_rate_hz);
    serve("simulator", &args.common, |node| async move {
        omni_simulator::shell::run(&node, core, rate_hz, idle_rate_hz, rendered)
            .await
            .map(|()| node)
    })
}

/// Starts node `name`, runs its shell until it returns, closes the session.
fn serve<F, Fut>(name: &str, common: &CommonArgs, shell: F) -> Result<()>
where
    F: FnOnce(Node) -> Fut,
    Fut: std::future::Future<Output = Result<Node>>,
{
    omni_runtime::block_on(async move {
        let node = Node::start(name, common).await?;
        let node = shell(node).await?;
        node.close("done").await;
        Ok(())
    })?
}

#[derive(Debug, clap::Args)]
pub struct RouterArgs {
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// `omni router`: zenoh itself in router mode, listening on `--listen` (default
/// tcp/127.0.0.1:7447), until a stop signal.
pub fn run_router(args: RouterArgs) -> Result<()> {
    omni_runtime::logging::init();
    let mut zenoh = args.zenoh;
    if zenoh.zenoh.is_none() {
        zenoh.mode = Some(omni_runtime::Mode::Router);
    }
    omni_runtime::block_on(async move {
        let session = omni_runtime::session::open(&zenoh).await?;
        info!(listen = ?zenoh.listen, "router up");
        let why = omni_runtime::shutdown_signal().await;
        info!(why, "router stopping");
        let _ = session.close().await;
        Ok(())
    })?
}
