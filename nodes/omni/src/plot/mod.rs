//! `omni plot`: the seed's Figure 2 (trajectory as dots, heading arrows, waypoints as stars)
//! and, with `--wheels`, the four wheels' duties and speeds against time.
//!
//! Input is an MCAP recording (`state/pose`, `sim/truth`, `plan/goal`, `state/wheels`) or the
//! CSV of `omni simulate --trajectory` ([`inputs`]); output is SVG or PNG, chosen by the output
//! file's extension ([`render`]). This file holds the pictures' data and the command line.
//!
//! With a landmark map (`omni simulate --map`, `omni demo --map`) the trajectory has optional
//! layers ([`layers`]): the landmarks (and SLAM's estimates of them), the camera's field of
//! view at a few poses, and 2-sigma ellipses of the estimate's position covariance.

use std::path::PathBuf;

use omni_landmarks::{CameraMount, Landmark};
use omni_protocol::Pose2;

use crate::BadInput;

mod geometry;
pub mod inputs;
pub mod layers;
pub mod render;
#[cfg(test)]
mod tests;
mod trajectory;
mod wheels;

pub use inputs::{CSV_HEADER, PlotExtractor, read_csv, read_mcap};
pub(crate) use render::register_font;
pub use render::{ImageFormat, write_trajectory, write_wheels};

/// One step of a run: where the estimator thinks the robot is, and where it really is (sim).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySample {
    pub t_s: f64,
    pub estimate: Pose2,
    pub truth: Option<Pose2>,
    /// The estimate's covariance (`PoseEstimate.covariance`: xx, xy, xtheta, yy, ytheta,
    /// thetatheta); `None`: no ellipse here (a run without landmarks, a CSV).
    pub covariance: Option<[f64; 6]>,
}

/// Everything the seed's Figure 2 shows, and the optional layers of a run with landmarks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrajectoryPlot {
    pub title: String,
    pub samples: Vec<TrajectorySample>,
    pub waypoints: Vec<Pose2>,
    /// The landmarks on the walls; empty: none drawn.
    pub landmarks: Vec<LandmarkMark>,
    /// The camera whose field of view is drawn at a few poses; `None`: none drawn.
    pub camera: Option<CameraView>,
}

/// A landmark on the walls, and where SLAM put it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkMark {
    pub truth: Landmark,
    /// SLAM's estimate of its position, metres; `None` with a known map, or never mapped.
    pub estimate: Option<[f64; 2]>,
}

/// What the camera can see: where it sits on the robot, its field of view (radians) and the
/// detector's maximum range (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraView {
    pub mount: CameraMount,
    pub fov_rad: f64,
    pub max_range_m: f64,
}

/// One instant of the four wheels, order fl, fr, rl, rr.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelSample {
    pub t_s: f64,
    /// MegaPi duty, -255..=255.
    pub duty: [f64; 4],
    /// Wheel speed, rad/s; `None` when the source does not carry it (the simulate CSV).
    pub omega: Option<[f64; 4]>,
}

/// What `--wheels` draws.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WheelPlot {
    pub title: String,
    pub samples: Vec<WheelSample>,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A recording (`.mcap`) or `omni simulate --trajectory` output (`.csv`).
    pub input: PathBuf,
    /// The picture to write: `.svg` or `.png`.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Plot the four wheels' duties and speeds against time instead of the trajectory.
    #[arg(long)]
    pub wheels: bool,
    /// The robot to plot, when the recording has several.
    #[arg(long)]
    pub robot: Option<String>,
    /// Draw this course's waypoints (a CSV has none; a recording has its `plan/goal`s).
    #[arg(long, value_name = "FILE")]
    pub course: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    ImageFormat::from_path(&args.output)?;
    let ext = args.input.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let (trajectory, wheels) = match ext.as_deref() {
        Some("csv") => read_csv(&args.input)?,
        Some("mcap") => read_mcap(&args.input, args.robot.as_deref())?,
        _ => {
            return Err(BadInput(format!(
                "{}: input must be a .mcap recording or a .csv trajectory",
                args.input.display()
            ))
            .into());
        }
    };
    let mut trajectory = trajectory;
    if let Some(path) = &args.course {
        let course = crate::configs::course(Some(path))?;
        let planner = omni_planner::Planner::new(&course);
        trajectory.waypoints = planner.goals().iter().map(|(pose, _)| *pose).collect();
    }
    if args.wheels {
        write_wheels(&args.output, &wheels)?;
        eprintln!("wrote {} ({} wheel samples)", args.output.display(), wheels.samples.len());
    } else {
        write_trajectory(&args.output, &trajectory)?;
        eprintln!(
            "wrote {} ({} poses, {} waypoints)",
            args.output.display(),
            trajectory.samples.len(),
            trajectory.waypoints.len()
        );
    }
    Ok(())
}
