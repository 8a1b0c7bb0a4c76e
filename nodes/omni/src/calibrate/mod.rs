//! `omni calibrate`: fit the wheels' dead-zone model and the robot's geometry from
//! measurements, and drive wheels one at a time to take those measurements.
//!
//! * `wheels FILE.csv [--plot OUT.svg] [--json] [--write ROBOT.toml]`: per wheel, seed eq. (1)
//!   (gain and dead zone) and the affine alternative, by least squares ([`wheels`]).
//! * `geometry FILE.csv [--json]`: r and lx + ly from wheel speeds and body motion, seed eq. (2)
//!   ([`geometry`]).
//! * `sweep --wheel W --duties 20,40,...,200 [--seconds 3]`: hold each duty through the bridge,
//!   then print a CSV template to fill in ([`sweep`]).
//!
//! The fits themselves are pure functions in `omni_mecanum::fit`.

pub mod csv;
pub mod figure;
pub mod geometry;
pub mod robot_toml;
pub mod sweep;
pub mod wheels;

/// `omni calibrate ...`
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Fit each wheel's gain and dead zone (seed eq. 1) from measured speeds; plot; write
    /// robot.toml.
    Wheels(wheels::WheelsArgs),
    /// Fit the wheel radius r and lx + ly (seed eq. 2) from wheel speeds and body motion.
    Geometry(geometry::GeometryArgs),
    /// Drive one wheel at a time through the bridge (`--allow-calibration`) so its
    /// revolutions can be counted; prints a CSV template to fill in.
    Sweep(sweep::SweepArgs),
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Wheels(a) => wheels::run(a),
        Command::Geometry(a) => geometry::run(a),
        Command::Sweep(a) => sweep::run(a),
    }
}
