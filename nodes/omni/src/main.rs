use std::process::ExitCode;

use clap::{Parser, Subcommand};
use omni::*;

/// Omni: drive a four-mecanum-wheel robot through a course of waypoints, as independent
/// processes talking over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "omni", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The whole stack in simulation: router + every node as separate processes.
    Demo(demo::Args),
    /// Start the processes of a launch file and supervise them.
    Launch(launch::Args),
    /// Planner -> controller -> drive -> plant -> estimator in lockstep on a virtual clock.
    Simulate(simulate::Args),

    /// Node: issues the course's waypoints as goals.
    Planner(nodes::PlannerArgs),
    /// Node: the go-to-pose law, pose + goal -> body twist.
    Controller(nodes::ControllerArgs),
    /// Node: dead reckoning, wheel states -> pose estimate.
    Estimator(nodes::EstimatorArgs),
    /// Node: the simulated robot, in place of the motor bridge.
    Simulator(nodes::SimulatorArgs),
    /// Node: owns the MegaPi serial port; the robot's safety layer.
    MotorBridge(motor_bridge::Args),
    /// A Zenoh router: the rendezvous the other nodes connect to.
    Router(nodes::RouterArgs),

    /// Jog the robot: publish a twist for a while, then zero.
    Drive(drive::Args),
    /// Engage (or with --release, release) the e-stop.
    Estop(drive::EstopArgs),
    /// A MegaPi on a pseudo-terminal, for running the bridge without a board.
    MegapiEmulator(emulator::Args),

    /// Live nodes and keys, with types and rates.
    Topics(topics::Args),
    /// Print every sample on a key, decoded.
    Echo(echo::Args),
    /// Rate and jitter of a key.
    Hz(hz::Args),
    /// Record keys to an MCAP file.
    Record(record::Args),
    /// Re-publish an MCAP recording.
    Replay(replay::Args),
    /// Summarise an MCAP recording.
    Info(info::Args),
    /// Plot a trajectory (MCAP or CSV) to SVG or PNG.
    Plot(plot::Args),
    /// Fit wheel calibration and geometry from measurements; sweep wheels.
    Calibrate(calibrate::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Launch(a) => launch::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Planner(a) => nodes::run_planner(a),
        Command::Controller(a) => nodes::run_controller(a),
        Command::Estimator(a) => nodes::run_estimator(a),
        Command::Simulator(a) => nodes::run_simulator(a),
        Command::MotorBridge(a) => motor_bridge::run(a),
        Command::Router(a) => nodes::run_router(a),
        Command::Drive(a) => drive::run(a),
        Command::Estop(a) => drive::run_estop(a),
        Command::MegapiEmulator(a) => emulator::run(a),
        Command::Topics(a) => topics::run(a),
        Command::Echo(a) => echo::run(a),
        Command::Hz(a) => hz::run(a),
        Command::Record(a) => record::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Info(a) => info::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Calibrate(a) => calibrate::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(exit_code(&err))
        }
    }
}
