//! Placeholder: being written.

#[derive(Debug, clap::Args)]
pub struct PlannerArgs {}

pub fn run_planner(_args: PlannerArgs) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct ControllerArgs {}

pub fn run_controller(_args: ControllerArgs) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct EstimatorArgs {}

pub fn run_estimator(_args: EstimatorArgs) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct SimulatorArgs {}

pub fn run_simulator(_args: SimulatorArgs) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}

#[derive(Debug, clap::Args)]
pub struct RouterArgs {}

pub fn run_router(_args: RouterArgs) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}
