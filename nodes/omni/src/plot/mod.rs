//! `omni plot`: the seed's Figure 2 (trajectory as dots, heading arrows, waypoints as stars)
//! and, with `--wheels`, the four wheels' duties and speeds against time.
//!
//! Input is an MCAP recording (`state/pose`, `sim/truth`, `plan/goal`, `state/wheels`) or the
//! CSV of `omni simulate --trajectory` ([`inputs`]); output is SVG or PNG, chosen by the output
//! file's extension ([`render`]). This file holds the pictures' data and the command line.

use std::path::PathBuf;

use omni_protocol::Pose2;

use crate::BadInput;

pub mod inputs;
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
}

/// Everything the seed's Figure 2 shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrajectoryPlot {
    pub title: String,
    pub samples: Vec<TrajectorySample>,
    pub waypoints: Vec<Pose2>,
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
