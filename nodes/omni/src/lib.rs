//! The `omni` binary's subcommands, as a library so tests and benchmarks can call them.
//!
//! Every node is a subcommand (`planner`, `controller`, `estimator`, `simulator`,
//! `motor-bridge`, `router`), plus the tools to run, watch, record and calibrate the robot.

pub mod calibrate;
pub mod configs;
pub mod demo;
pub mod drive;
pub mod echo;
pub mod emulator;
pub mod hz;
pub mod info;
pub mod launch;
pub mod live;
pub mod lockstep;
pub mod mcap_io;
pub mod motor_bridge;
pub mod nodes;
pub mod plot;
pub mod record;
pub mod replay;
pub mod simulate;
pub mod topics;

/// An error in what the user gave us (a file, a flag): `omni` exits with code 2 for these.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// Exit code 2 for bad input (a config file, a flag), 1 for anything else.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    let bad_input = err.chain().any(|e| {
        e.is::<BadInput>() || e.is::<omni_mecanum::config::ConfigError>() || e.is::<clap::Error>()
    });
    if bad_input { 2 } else { 1 }
}
