//! The node subcommands: each loads its configs, starts its node, and hands over to the node
//! crate's Zenoh shell.

use anyhow::Result;
use omni_runtime::ZenohArgs;
use tracing::info;

#[derive(Debug, clap::Args)]
pub struct PlannerArgs {}

pub fn run_planner(_args: PlannerArgs) -> Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct ControllerArgs {}

pub fn run_controller(_args: ControllerArgs) -> Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct EstimatorArgs {}

pub fn run_estimator(_args: EstimatorArgs) -> Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct SimulatorArgs {}

pub fn run_simulator(_args: SimulatorArgs) -> Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct RouterArgs {
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// `omni router`: zenoh itself in router mode, listening on `--listen` (default
/// tcp/127.0.0.1:7447), until SIGINT/SIGTERM.
pub fn run_router(args: RouterArgs) -> Result<()> {
    omni_runtime::logging::init();
    let mut zenoh = args.zenoh;
    if zenoh.zenoh.is_none() {
        zenoh.mode = Some(omni_runtime::Mode::Router);
    }
    omni_runtime::block_on(async move {
        let session = omni_runtime::session::open(&zenoh).await?;
        info!(listen = ?zenoh.listen, "router up");
        let why = omni_runtime::shutdown_signal().await;
        info!(why, "router stopping");
        let _ = session.close().await;
        Ok(())
    })?
}
