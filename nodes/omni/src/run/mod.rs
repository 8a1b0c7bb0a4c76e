//! Running the stack: a launch file's processes, the demo, the lockstep simulation.

pub mod demo;
pub mod launch;
pub mod proc_stats;
pub mod simulate;

use std::path::PathBuf;

/// The config files `omni simulate` and `omni demo` both take; each defaults to the shipped one.
#[derive(Debug, Clone, clap::Args)]
pub struct StackFiles {
    /// Course file [default: the built-in configs/courses/seed-sim.toml].
    #[arg(long, value_name = "FILE")]
    pub course: Option<PathBuf>,
    /// Controller parameters [default: the built-in configs/controller/default.toml].
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Plant: how the simulated robot differs from the model [default: the built-in
    /// configs/plants/ideal.toml].
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
    /// Landmarks on the walls (configs/maps/*.toml): the simulated camera sees them and the
    /// estimator's EKF localizes against them (closed loop).
    #[arg(long, value_name = "FILE")]
    pub map: Option<PathBuf>,
    /// EKF-SLAM: the estimator starts with no map and builds it (the camera sees `--map`'s
    /// landmarks).
    #[arg(long, requires = "map")]
    pub slam: bool,
    /// The plant's noise seed (the camera's too) [default: the plant file's `seed`].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// The estimator's filter numbers, `[ekf]` and `[slam]` (used with `--map` or `--slam`)
    /// [default: the built-in configs/estimator/default.toml].
    #[arg(long, value_name = "FILE")]
    pub ekf: Option<PathBuf>,
    /// Where the robot starts (estimate and truth): x,y,theta (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", default_value = "0,0,0", allow_hyphen_values = true)]
    pub initial_pose: String,
}
