//! `omni`: the one binary. Every node and every tool is a subcommand; the code is in the
//! library (`lib.rs`), one room per kind of job.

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
    Demo(run::demo::Args),
    /// Start the processes of a launch file and supervise them.
    Launch(run::launch::Args),
    /// Planner -> controller -> drive -> plant -> estimator in lockstep on a virtual clock.
    Simulate(run::simulate::Args),

    /// Node: issues the course's waypoints as goals.
    Planner(node::PlannerArgs),
    /// Node: the go-to-pose law, pose + goal -> body twist.
    Controller(node::ControllerArgs),
    /// Node: dead reckoning, wheel states -> pose estimate.
    Estimator(node::EstimatorArgs),
    /// Node: the simulated robot, in place of the motor bridge.
    Simulator(node::SimulatorArgs),
    /// Node: the AprilTag detector, camera frames -> sense/landmarks.
    Tags(node::tags::Args),
    /// Node: owns the MegaPi serial port; the robot's safety layer.
    MotorBridge(node::motor_bridge::Args),
    /// A Zenoh router: the rendezvous the other nodes connect to.
    Router(node::RouterArgs),

    /// Jog the robot: publish a twist for a while, then zero.
    Drive(operate::drive::Args),
    /// Engage (or with --release, release) the e-stop.
    Estop(operate::estop::EstopArgs),
    /// Keyboard teleop: hold keys to move, e = e-stop; zero 0.25 s after the last key.
    Teleop(operate::teleop::Args),
    /// Runtime parameters of the running nodes: list, get, set (checked, logged, --write).
    Param(operate::param::Args),
    /// A MegaPi on a pseudo-terminal, for running the bridge without a board.
    MegapiEmulator(node::megapi_emulator::Args),

    /// Live nodes and keys, with types and rates.
    Topics(inspect::topics::Args),
    /// Print every sample on a key, decoded.
    Echo(inspect::echo::Args),
    /// Rate and jitter of keys, one line per key.
    Hz(inspect::hz::Args),
    /// The live robot in Foxglove: a WebSocket server for every key, the 3D scene, teleop.
    View(inspect::view::Args),
    /// Record keys to an MCAP file.
    Record(bag::record::Args),
    /// Re-publish an MCAP recording.
    Replay(bag::replay::Args),
    /// Summarise an MCAP recording.
    Info(bag::info::Args),
    /// Plot a trajectory (MCAP or CSV) to SVG or PNG.
    Plot(plot::Args),
    /// Performance: the control loop, a fleet, the simulator; Omni beside raw Zenoh.
    Bench(bench::Args),
    /// Fit wheel calibration and geometry from measurements; sweep wheels.
    Calibrate(calibrate::Args),
}

fn main() -> ExitCode {
    // SAFETY: the first statement of main: no thread has been started yet (some subcommands
    // start threads before their Zenoh runtime, e.g. the emulator's board thread).
    unsafe { omni_runtime::zenoh_runtime_env::install_lean() };
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => run::demo::run(a),
        Command::Launch(a) => run::launch::run(a),
        Command::Simulate(a) => run::simulate::run(a),
        Command::Planner(a) => node::run_planner(a),
        Command::Controller(a) => node::run_controller(a),
        Command::Estimator(a) => node::run_estimator(a),
        Command::Simulator(a) => node::run_simulator(a),
        Command::Tags(a) => node::tags::run(a),
        Command::MotorBridge(a) => node::motor_bridge::run(a),
        Command::Router(a) => node::run_router(a),
        Command::Drive(a) => operate::drive::run(a),
        Command::Estop(a) => operate::estop::run_estop(a),
        Command::Teleop(a) => operate::teleop::run(a),
        Command::Param(a) => operate::param::run(a),
        Command::MegapiEmulator(a) => node::megapi_emulator::run(a),
        Command::Topics(a) => inspect::topics::run(a),
        Command::Echo(a) => inspect::echo::run(a),
        Command::Hz(a) => inspect::hz::run(a),
        Command::View(a) => inspect::view::run(a),
        Command::Record(a) => bag::record::run(a),
        Command::Replay(a) => bag::replay::run(a),
        Command::Info(a) => bag::info::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Bench(a) => bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(exit_code(&err))
        }
    }
}
