//! `omni bench`: the performance figures of BENCHMARKS.md from one command, each printing a
//! table (or `--json`) and, where a ratio is the honest figure on a shared machine, measuring
//! Omni beside raw Zenoh in the same run.
//!
//! * `hop`: one hop, a twist to its frames on the pty, through the real bridge
//!   ([`omni_motor_bridge::link_bench`], also `cargo bench -p omni-motor-bridge --bench link`).
//! * [`deadman`]: how late the bridge's deadman zeroes the motors.
//! * [`nodes`]: each node process's memory and CPU, parked and driving.
//! * `tags`: seeing the tags, accuracy and cost ([`omni_tags::bench`]).
//! * [`sim`]: lockstep steps per second against the seed's own simulation algorithm.
//! * [`chain`]: the control loop across processes (`loop`), and a fleet of them on one router
//!   (`fleet`), against raw Zenoh relays of the same sizes through the same router.

pub mod chain;
pub mod deadman;
pub mod nodes;
pub mod sim;
pub mod stats;

use anyhow::Result;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// One hop: a twist's put to its frames on the MegaPi emulator's pty through the real
    /// bridge, against a raw Zenoh ping of the same size between the same processes; then the
    /// link's pacing under a 2 kHz flood.
    Hop(HopArgs),
    /// The whole control loop across processes: a wheel state out of the motor bridge, a pose
    /// out of the estimator, a twist out of the controller; against a raw Zenoh relay.
    Loop(chain::LoopArgs),
    /// N robots' loops on one router: per-robot loop latency, messages/s, router CPU and RSS,
    /// lost samples, for each N.
    Fleet(chain::FleetArgs),
    /// How late the motor bridge's deadman zeroes the motors after the commands stop.
    Deadman(deadman::Args),
    /// What each node process costs, parked and driving: resident memory and CPU.
    Nodes(nodes::Args),
    /// Lockstep steps per second against the seed's own simulation algorithm.
    Sim(sim::Args),
    /// Seeing the tags: the rendered grid's accuracy, and a 640 x 480 frame's cost (rendering,
    /// detecting) on one core (`omni_tags::bench`, also `cargo bench -p omni-tags`).
    Tags,
    /// (internal) A raw Zenoh relay for `loop` and `fleet`: every sample on one key put again on
    /// another, resized.
    #[command(hide = true)]
    Relay(chain::RelayArgs),
}

#[derive(Debug, clap::Args)]
pub struct HopArgs {
    /// One JSON object of the figures on stdout (the report's lines on stderr).
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        Command::Hop(a) => omni_motor_bridge::link_bench::run(&["bench", "hop"], a.json),
        Command::Loop(a) => chain::run_loop(a),
        Command::Fleet(a) => chain::run_fleet(a),
        Command::Deadman(a) => deadman::run(a),
        Command::Nodes(a) => nodes::run(a),
        Command::Sim(a) => sim::run(a),
        Command::Tags => omni_tags::bench::run().map_err(|e| anyhow::anyhow!("{e}")),
        Command::Relay(a) => chain::run_relay(a),
    }
}
