//! `omni launch FILE.toml`: start a set of `omni` processes, prefix their logs, wait until every
//! node is alive, and stop them all (SIGTERM, then SIGKILL after a grace period) on Ctrl-C, when
//! the process marked `until_exit` finishes, or when a required process dies.
//!
//! [`file`] reads the launch file; [`supervise`] runs it.

pub mod file;
pub mod supervise;

use std::path::PathBuf;

use anyhow::Result;
use omni_mecanum::config::Validate;

pub use file::{LaunchFile, ProcessSpec, Settings};
pub use supervise::{Launched, Outcome, print_logs, start};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The launch file (see configs/launch/).
    pub file: PathBuf,
    /// Override the robot name of the file.
    #[arg(long)]
    pub robot: Option<String>,
    /// Override the `endpoint` of the file (the router listens there, the nodes connect there).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// Override the executable every process runs (default: this omni): another build of
    /// omni, or a wrapper running one under an emulator.
    #[arg(long)]
    pub exe: Option<String>,
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    let mut file = LaunchFile::load(&args.file)?;
    if let Some(robot) = args.robot {
        file.settings.robot = robot;
    }
    if let Some(endpoint) = args.connect {
        file.settings.endpoint = endpoint;
    }
    if let Some(exe) = args.exe {
        file.settings.exe = Some(exe);
    }
    file.validate().map_err(|e| {
        crate::BadInput(format!("{}: {}: {}", args.file.display(), e.key, e.message))
    })?;
    omni_runtime::block_on(async move {
        let launched = start(file, print_logs()).await?;
        match launched.supervise(std::future::pending()).await? {
            Outcome::Done | Outcome::Interrupted | Outcome::Stopped => Ok(()),
        }
    })?
}
