//! Placeholder: being written.

use std::path::Path;

use omni_protocol::Pose2;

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

/// Writes the trajectory as SVG or PNG, chosen by the extension of `path`.
pub fn write_trajectory(_path: &Path, _plot: &TrajectoryPlot) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}
