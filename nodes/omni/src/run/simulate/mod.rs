//! `omni simulate`: the whole stack in one process on a virtual clock (see [`omni_lockstep`]),
//! run over a course until it is done, then a summary: a table (one row per waypoint: goal,
//! steps, estimate, truth, errors), or with `--json` one JSON object. Optionally the per-step
//! trajectory as CSV and a plot in the style of the seed's Figure 2.
//!
//! Every config has a built-in default (the files shipped in `configs/`), so the binary runs
//! anywhere: course `configs/courses/seed-sim.toml`, controller `configs/controller/default.toml`,
//! robot `configs/robot.toml`, plant `configs/plants/ideal.toml`.

mod output;
mod trajectory;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use omni_controller::ControllerParams;
use omni_mecanum::RobotConfig;
use omni_planner::Course;
use omni_protocol::Pose2;
use omni_simulator::PlantConfig;

use crate::BadInput;
use crate::configs::{self, load_with_origin};
use crate::node::CameraKind;
use crate::plot::{self, TrajectoryPlot, TrajectorySample};
use crate::run::StackFiles;
use omni_estimator::{FilterConfig, SlamConfig};
use omni_landmarks::LandmarkMap;
use omni_lockstep::{Localization, Lockstep, Setup};
use output::print_table;
pub use output::{Counts, json_summary, print_json, print_waypoints, write_json};
use trajectory::{TrajectoryRow, trajectory_writer};

/// Simulated seconds allowed per goal before a run is declared stuck.
const MAX_TIME_PER_GOAL_S: f64 = 120.0;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub files: StackFiles,
    /// Robot model [default: the built-in configs/robot.toml].
    #[arg(long, value_name = "FILE")]
    pub robot_config: Option<PathBuf>,
    /// Lockstep period, seconds [default: the controller's dt_s].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub dt: Option<f64>,
    /// Run the course this many times (overrides the course's `loops`).
    #[arg(long, value_name = "N")]
    pub loops: Option<u32>,
    /// Print one JSON object instead of the table. `steps` (per waypoint, in the table too)
    /// counts control ticks of dt_s spent driving there; the top-level `steps` every tick run.
    #[arg(long)]
    pub json: bool,
    /// Write every step as CSV.
    #[arg(long, value_name = "FILE.csv")]
    pub trajectory: Option<PathBuf>,
    /// Draw the trajectory (SVG or PNG by extension), as the seed's Figure 2.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Give up after this many simulated seconds [default: 120 s per goal].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub max_time: Option<f64>,
    /// With `--slam`: write the map built to this file (it loads with `--map`).
    #[arg(long, value_name = "FILE.toml", requires = "slam")]
    pub write_map: Option<PathBuf>,
    /// With --map: `detections`, the camera is a model of a tag detector; `rendered`, its
    /// frames are rendered from the true pose and the real detector finds the tags in them
    /// (`omni tags`' detector alone, on the virtual clock; each image costs milliseconds).
    #[arg(long, value_enum, default_value_t = CameraKind::Detections, requires = "map")]
    pub camera: CameraKind,
}

fn bad(msg: String) -> anyhow::Error {
    BadInput(msg).into()
}

/// The inputs of a run, checked, and where they came from.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub setup: Setup,
    pub max_steps: u64,
    pub course_origin: String,
    pub controller_origin: String,
    pub plant_origin: String,
}

/// Loads and checks everything `args` names (errors are exit code 2).
pub fn prepare(args: &Args) -> anyhow::Result<Prepared> {
    let (mut course, course_origin): (Course, _) =
        load_with_origin(args.files.course.as_deref(), configs::COURSE)?;
    let (mut controller, controller_origin): (ControllerParams, _) =
        load_with_origin(args.files.controller.as_deref(), configs::CONTROLLER)?;
    let (robot, robot_origin): (RobotConfig, _) =
        load_with_origin(args.robot_config.as_deref(), configs::ROBOT)?;
    let (mut plant, plant_origin): (PlantConfig, _) =
        load_with_origin(args.files.plant.as_deref(), configs::PLANT)?;
    if let Some(seed) = args.files.seed {
        plant.seed = seed;
    }
    let (filter, _): (FilterConfig, _) =
        load_with_origin(args.files.ekf.as_deref(), configs::ESTIMATOR)?;
    let localization = localization(&args.files, filter.slam)?;

    if let Some(dt) = args.dt {
        if !(dt.is_finite() && dt > 0.0 && dt <= 1.0) {
            return Err(bad(format!("--dt: must be a period in seconds, 0 < dt <= 1, got {dt}")));
        }
        controller.dt_s = dt;
    }
    if let Some(loops) = args.loops {
        if loops == 0 {
            return Err(bad("--loops: must be at least 1 (0 would run forever)".into()));
        }
        course.loops = loops;
    } else if course.loops == 0 {
        return Err(bad(format!(
            "{course_origin}: loops = 0 repeats the course forever; give --loops N to simulate N loops"
        )));
    }
    // The controller must never ask for what the safety gate refuses as absurd.
    let safety = robot.safety;
    if controller.limits.v_max_m_s > safety.max_speed_m_s {
        return Err(bad(format!(
            "{controller_origin}: limits.v_max_m_s = {} exceeds safety.max_speed_m_s = {} of {robot_origin}",
            controller.limits.v_max_m_s, safety.max_speed_m_s
        )));
    }
    if controller.limits.w_max_rad_s > safety.max_wz_rad_s {
        return Err(bad(format!(
            "{controller_origin}: limits.w_max_rad_s = {} exceeds safety.max_wz_rad_s = {} of {robot_origin}",
            controller.limits.w_max_rad_s, safety.max_wz_rad_s
        )));
    }
    let dt_s = controller.dt_s;
    let goals = course.waypoints.len() as f64 * f64::from(course.loops);
    let max_time_s = match args.max_time {
        Some(t) if t.is_finite() && t > 0.0 => t,
        Some(t) => return Err(bad(format!("--max-time: must be a positive number, got {t}"))),
        None => MAX_TIME_PER_GOAL_S * goals,
    };
    let max_steps = (max_time_s / dt_s).ceil().min(u64::MAX as f64) as u64;
    Ok(Prepared {
        setup: Setup {
            robot,
            controller,
            course,
            plant,
            dt_s,
            initial: configs::parse_pose(&args.files.initial_pose)?,
            localization,
            ekf: filter.ekf,
        },
        max_steps,
        course_origin,
        controller_origin,
        plant_origin,
    })
}

/// What `--map` and `--slam` ask for.
pub fn localization(files: &StackFiles, slam: SlamConfig) -> anyhow::Result<Localization> {
    let Some(path) = &files.map else { return Ok(Localization::DeadReckoning) };
    let map: LandmarkMap = omni_mecanum::config::load(path)?;
    if map.is_empty() {
        return Err(bad(format!(
            "{}: no [[landmark]]: nothing to close the loop on",
            path.display()
        )));
    }
    Ok(if files.slam { Localization::Slam { walls: map, slam } } else { Localization::Map(map) })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let prepared = prepare(&args)?;
    let mut csv = match &args.trajectory {
        Some(path) => {
            let file = File::create(path)
                .map_err(|e| bad(format!("{}: cannot create: {e}", path.display())))?;
            let w =
                trajectory_writer(file).with_context(|| format!("writing {}", path.display()))?;
            Some(w)
        }
        None => None,
    };
    let mut samples: Vec<TrajectorySample> = Vec::new();
    let mut csv_error: Option<csv::Error> = None;
    let want_plot = args.plot.is_some();

    let mut sim = Lockstep::new(&prepared.setup);
    if args.camera == CameraKind::Rendered {
        sim = sim
            .with_rendered_camera(&prepared.setup, omni_tags::DetectorOptions::default())
            .context("the tag detector")?;
    }
    let mut rendered = None;
    let waypoints: Vec<Pose2> = sim.planner().goals().iter().map(|(p, _)| *p).collect();
    let mut slam_map = None;
    let started = Instant::now();
    let outcome = sim.run_then(
        prepared.max_steps,
        |sim| {
            slam_map = sim.estimator_mut().slam_mut().map(|s| s.map());
            rendered = sim.rendered_images();
        },
        |row| {
            if let Some(w) = csv.as_mut()
                && csv_error.is_none()
                && let Err(e) = w.serialize(TrajectoryRow::from(row))
            {
                csv_error = Some(e);
            }
            if want_plot {
                samples.push(TrajectorySample {
                    t_s: row.t_s,
                    estimate: row.estimate,
                    truth: Some(row.truth),
                    covariance: Some(row.covariance),
                });
            }
        },
    );
    let wall_time_s = started.elapsed().as_secs_f64();

    if let (Some(path), Some(w)) = (&args.trajectory, csv.as_mut()) {
        if let Some(e) = csv_error {
            return Err(e).with_context(|| format!("writing {}", path.display()));
        }
        w.flush().with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.plot {
        // A built-in course's origin is `<built-in configs/...>`: title it by the file name.
        let origin = prepared.course_origin.trim_start_matches("<built-in ").trim_end_matches('>');
        let name = Path::new(origin)
            .file_name()
            .map_or_else(|| origin.to_owned(), |n| n.to_string_lossy().into_owned());
        let title = format!("omni simulate: {name}");
        let mut picture = TrajectoryPlot { title, samples, waypoints, ..Default::default() };
        plot::layers::add_lockstep_layers(&mut picture, &prepared.setup, &outcome.landmarks);
        plot::write_trajectory(path, &picture)?;
    }

    if let (Some(path), Some(map)) = (&args.write_map, &slam_map) {
        std::fs::write(path, map.to_toml())
            .map_err(|e| bad(format!("{}: cannot write the map: {e}", path.display())))?;
    }
    if args.json {
        let mut summary = json_summary(&outcome, wall_time_s, Counts::Ticks);
        if let Some((images, found)) = rendered {
            summary["rendered_camera"] =
                serde_json::json!({ "images": images, "tags_found": found });
        }
        write_json(&summary)?;
    } else {
        print_table(&prepared, &outcome, wall_time_s);
        if let Some((images, found)) = rendered {
            println!("rendered camera: {images} images looked at, {found} tags found in them");
        }
    }
    if !outcome.completed {
        anyhow::bail!(
            "the course did not finish within {:.1} s of simulated time ({} steps): {} of {} goals reached",
            outcome.sim_time_s,
            outcome.steps,
            outcome.waypoints.iter().filter(|w| w.reached).count(),
            prepared.setup.course.waypoints.len() as u64 * u64::from(prepared.setup.course.loops),
        );
    }
    Ok(())
}
