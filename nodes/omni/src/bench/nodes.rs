//! `omni bench nodes`: what each node process of the simulated stack costs, parked and driving
//! (DESIGN.md's targets: under 20 MB resident, under 1 % of a core idle), measured over the same
//! window for every process (`run::proc_stats`, from /proc).
//!
//! The stack is `omni demo`'s (configs/launch/sim.toml) without its planner: a router, the
//! simulator, the estimator, the controller. Parked first (no goal: the wheels told nothing, the
//! simulator at its idle rate), then driving (a goal 1 km ahead, re-sent at 2 Hz, as in
//! `omni bench loop`).

use std::time::Duration;

use anyhow::{Result, anyhow};
use omni_protocol::RobotName;
use serde_json::json;

use super::chain::{drive_far, free_port, sim_launch, start};
use crate::run::proc_stats::{self, ProcessStats};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Measure each phase (parked, driving) this long, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// One JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    if !(args.seconds.is_finite() && (1.0..=600.0).contains(&args.seconds)) {
        return Err(crate::BadInput(format!("--seconds {}: must be 1..=600", args.seconds)).into());
    }
    let robot = RobotName::new("bench-nodes")?;
    let mut file = sim_launch()?;
    file.processes.retain(|p| p.name != "planner");
    file.settings.robot = robot.to_string();
    file.settings.endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let seconds = args.seconds;
    let (parked, driving) = omni_runtime::block_on(async move {
        let (launched, session) = start(file).await?;
        let pids = launched.pids();
        let result = std::sync::Arc::new(std::sync::Mutex::new(None));
        let done = result.clone();
        let measuring = async move {
            // Started and settled: the first seconds of a process are its start-up.
            tokio::time::sleep(Duration::from_secs(2)).await;
            let parked = proc_stats::measure(&pids, seconds).await;
            let drive = async {
                let mut resend = tokio::time::interval(Duration::from_millis(500));
                let end = tokio::time::Instant::now() + Duration::from_secs_f64(seconds + 2.0);
                while tokio::time::Instant::now() < end {
                    resend.tick().await;
                    drive_far(&session, std::slice::from_ref(&robot)).await;
                }
            };
            let stats = async {
                // The robot up to speed first.
                tokio::time::sleep(Duration::from_secs(2)).await;
                proc_stats::measure(&pids, seconds).await
            };
            let ((), driving) = tokio::join!(drive, stats);
            *done.lock().unwrap_or_else(|e| e.into_inner()) = Some((parked, driving));
            let _ = session.close().await;
        };
        launched.supervise(measuring).await?;
        let taken = result.lock().unwrap_or_else(|e| e.into_inner()).take();
        taken.ok_or_else(|| anyhow!("the stack stopped before it was measured"))
    })??;
    if args.json {
        let row = |s: &ProcessStats, d: Option<&ProcessStats>| {
            json!({"process": s.name, "rss_mb": s.memory.map(|m| m.rss_kb as f64 / 1024.0),
                "peak_mb": d.and_then(|d| d.memory).map(|m| m.peak_kb as f64 / 1024.0),
                "idle_cpu_percent": s.cpu_percent, "driving_cpu_percent": d.and_then(|d| d.cpu_percent)})
        };
        let rows: Vec<_> =
            parked.iter().map(|s| row(s, driving.iter().find(|d| d.name == s.name))).collect();
        println!("{}", json!({"seconds": args.seconds, "processes": rows}));
    } else {
        println!("each phase measured over {} s; CPU in percent of one core", args.seconds);
        println!(
            "{:<12} {:>10} {:>10} {:>12} {:>14}",
            "process", "rss MB", "peak MB", "parked CPU", "driving CPU"
        );
        for s in &parked {
            let d = driving.iter().find(|d| d.name == s.name);
            let mb =
                |kb: Option<u64>| kb.map_or("-".into(), |kb| format!("{:.1}", kb as f64 / 1024.0));
            let cpu = |c: Option<f64>| c.map_or("-".into(), |c| format!("{c:.2} %"));
            println!(
                "{:<12} {:>10} {:>10} {:>12} {:>14}",
                s.name,
                mb(d.and_then(|d| d.memory).map(|m| m.rss_kb)),
                mb(d.and_then(|d| d.memory).map(|m| m.peak_kb)),
                cpu(s.cpu_percent),
                cpu(d.and_then(|d| d.cpu_percent))
            );
        }
    }
    Ok(())
}
