//! The `omni` binary's subcommands, as a library so tests and benchmarks can call them.
//!
//! Every node is a subcommand (`planner`, `controller`, `estimator`, `simulator`,
//! `motor-bridge`, `router`), plus the tools to run, watch, record and calibrate the robot.
//! One room per job:
//! * [`node`]: the node subcommands (each hands over to its node crate's Zenoh shell);
//! * [`run`]: running the stack: `launch`, `demo`, `simulate`;
//! * [`inspect`]: looking at a live stack: `topics`, `echo`, `hz`;
//! * [`bag`]: recordings: `record`, `replay`, `info` (the format lives in `omni-bag`);
//! * [`plot`]: trajectory pictures from recordings and CSV;
//! * [`calibrate`]: fitting the wheel model and the geometry, and the duty sweep;
//! * [`operate`]: commanding the robot by hand: `drive`, `estop`, `teleop`.

pub mod bag;
pub mod bench;
pub mod calibrate;
pub mod configs;
pub mod inspect;
pub mod node;
pub mod operate;
pub mod plot;
pub mod run;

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

/// Parses `omni <extra...>` into one subcommand's flags, for the subcommands' unit tests.
#[cfg(test)]
pub(crate) fn parse_flags<A: clap::Args>(extra: &[&str]) -> A {
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli<A: clap::Args> {
        #[command(flatten)]
        args: A,
    }

    let argv = std::iter::once("omni").chain(extra.iter().copied());
    Cli::<A>::try_parse_from(argv).expect("test flags parse").args
}
