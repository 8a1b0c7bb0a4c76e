//! `omni bench deadman`: how late the motor bridge's deadman zeroes the motors, measured many
//! times on a real bridge process (the figure the tests leave to a benchmark: a shared machine
//! is noisy). A router, `omni motor-bridge` on the MegaPi emulator's pty in this process (frames
//! timestamped as they arrive), and a Zenoh node here driving as `teleop` at 50 Hz. Each round
//! drives for 0.3 s, then the twists stop with no goodbye (a dead publisher), and two figures
//! are taken:
//! * **board:** from the last nonzero frame on the wire to all four ports told zero, less
//!   `command_timeout_s` (the pty's kernel hop to the emulator included);
//! * **bridge:** its own log line, how long after its deadline its zero write returned.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context as _, Result, anyhow};
use omni_megapi::emulator::{Emulator, MotorRecord};
use omni_protocol::{Header, RobotName, SourceName, Twist2, TwistCmd};
use omni_runtime::{CommonArgs, Node, ZenohArgs};
use serde_json::json;

use super::chain::{free_port, sim_launch};
use super::stats::Percentiles;
use crate::run::launch::{self, ProcessSpec};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Deadman firings to measure.
    #[arg(long, default_value_t = 60)]
    pub rounds: u32,
    /// One JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// From the last nonzero frame to the frame that leaves every port at zero.
pub fn deadman_gap(records: &[MotorRecord]) -> Option<Duration> {
    let last = records.iter().rposition(|m| m.duty != 0)?;
    let mut seen = BTreeMap::new();
    records[last + 1..].iter().find_map(|r| {
        seen.insert(r.port, r.duty);
        (seen.len() == 4 && seen.values().all(|&d| d == 0))
            .then(|| r.at.duration_since(records[last].at))
    })
}

/// The bridge's own figure from one of its log lines (`... motors zeroed X ms after the
/// deadline`), seconds.
pub fn lateness_s(line: &str) -> Option<f64> {
    let ms = line.split("motors zeroed ").nth(1)?.split(" ms after the deadline").next()?;
    ms.trim().parse::<f64>().ok().map(|ms| ms / 1e3)
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    if !(1..=10_000).contains(&args.rounds) {
        return Err(crate::BadInput(format!("--rounds {}: must be 1..=10000", args.rounds)).into());
    }
    let timeout_s = crate::configs::robot(None)?.safety.command_timeout_s;
    let emulator =
        Emulator::start(Default::default()).map_err(|e| anyhow!("the MegaPi emulator: {e}"))?;
    let robot = RobotName::new("bench-deadman")?;
    let dir = std::env::temp_dir().join(format!("omni-bench-deadman-{}", std::process::id()));
    let (pty, dir_s) = (emulator.path().display().to_string(), dir.display().to_string());
    let mut file = sim_launch()?;
    file.settings.robot = robot.to_string();
    file.settings.endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let spec = |name: &str, args: &[&str]| ProcessSpec {
        name: name.into(),
        args: args.iter().map(|a| (*a).to_owned()).collect(),
        delay_s: 0.0,
        required: true,
        until_exit: false,
    };
    file.processes = vec![
        spec("router", &["router"]),
        spec(
            "motor-bridge",
            &[
                "motor-bridge",
                "--port",
                &pty,
                "--settle-s",
                "0",
                "--keepalive-ms",
                "0",
                "--state-dir",
                &dir_s,
            ],
        ),
    ];
    let common = CommonArgs {
        robot: robot.clone(),
        zenoh: ZenohArgs { connect: vec![file.settings.endpoint.clone()], ..Default::default() },
    };
    let lateness: Arc<Mutex<Vec<f64>>> = Arc::default();
    let board = omni_runtime::block_on(async {
        let (logs, mut log_rx) = tokio::sync::mpsc::unbounded_channel::<String>();
        let heard = lateness.clone();
        tokio::spawn(async move {
            while let Some(line) = log_rx.recv().await {
                if let Some(s) = lateness_s(&line) {
                    heard.lock().unwrap_or_else(|e| e.into_inner()).push(s);
                } else if line.contains("ERROR") || line.contains("] error:") {
                    eprintln!("{line}");
                }
            }
        });
        let launched = launch::start(file, logs).await.context("starting the bridge")?;
        let node = Node::start("bench", &common).await?;
        let twists = node.source_publisher::<TwistCmd>(&SourceName::new("teleop")?).await?;
        let result: Arc<Mutex<Option<Result<Vec<f64>>>>> = Arc::default();
        let done = result.clone();
        let emu = &emulator;
        let measuring = async move {
            let rounds = async {
                let ready = tokio::task::block_in_place(|| {
                    emu.wait_for(Duration::from_secs(30), |r| r.len() >= 4)
                })
                .0;
                anyhow::ensure!(ready, "the bridge never zeroed the board at its start");
                let mut board_ms = Vec::new();
                for round in 0..args.rounds {
                    let from = emu.records().len();
                    let twist = Twist2::new(0.2, 0.0, 0.1 * f64::from(round % 3));
                    let mut tick = tokio::time::interval(Duration::from_millis(20));
                    for _ in 0..15 {
                        tick.tick().await;
                        twists.put(TwistCmd { header: Header::default(), twist }).await?;
                    }
                    // The publisher falls silent: the deadman's deadline runs from here.
                    let (ok, records) = tokio::task::block_in_place(|| {
                        emu.wait_for(Duration::from_secs(10), |r| {
                            r.len() > from && deadman_gap(&r[from..]).is_some()
                        })
                    });
                    anyhow::ensure!(ok, "round {round}: the deadman never zeroed the motors");
                    let gap = deadman_gap(&records[from..]).ok_or_else(|| anyhow!("no gap"))?;
                    board_ms.push(gap.as_secs_f64() - timeout_s);
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                Ok(board_ms)
            };
            let r = rounds.await;
            *done.lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
        };
        launched.supervise(measuring).await?;
        node.close("done").await;
        let taken = result.lock().unwrap_or_else(|e| e.into_inner()).take();
        taken.ok_or_else(|| anyhow!("the bridge stopped before the rounds ended"))?
    })??;
    let _ = std::fs::remove_dir_all(&dir);
    let bridge = lateness.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let over = |v: &[f64]| v.iter().filter(|&&s| s > 0.020).count();
    let (pb, pr) = (Percentiles::of_s(&board), Percentiles::of_s(&bridge));
    if args.json {
        let v = json!({"rounds": args.rounds, "command_timeout_s": timeout_s,
            "board": pb, "board_over_20ms": over(&board), "bridge": pr, "bridge_over_20ms": over(&bridge)});
        println!("{v}");
    } else {
        println!("deadman, {} rounds, command_timeout {:.0} ms", args.rounds, timeout_s * 1e3);
        println!("{:<52} {:>6}  p50 / p90 / p99 / max ms  over 20 ms", "after the deadline", "n");
        for (name, p, v) in [
            ("board (last command frame -> zeros, less the timeout)", pb, &board),
            ("bridge (its zero write, from its log)", pr, &bridge),
        ] {
            match p {
                Some(p) => println!("{name:<52} {:>6}  {}  {}", p.n, p.row(), over(v)),
                None => println!(
                    "{name:<52} {:>6}  -  (none logged: the bridge says it at info, RUST_LOG=info)",
                    0
                ),
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use super::*;

    #[test]
    fn the_gap_is_from_the_last_command_to_every_port_at_zero() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let r = |ms, port, duty| MotorRecord { at: at(ms), port, duty, opening: 1 };
        let records =
            [r(0, 3, 50), r(1, 2, 50), r(301, 3, 0), r(302, 2, 0), r(303, 11, 0), r(304, 10, 0)];
        assert_eq!(deadman_gap(&records), Some(Duration::from_millis(303)));
        assert_eq!(deadman_gap(&records[..5]), None, "a port not told zero yet");
        assert_eq!(
            lateness_s("deadman: ... motors zeroed 0.7 ms after the deadline"),
            Some(0.0007)
        );
        assert_eq!(lateness_s("deadman fired"), None);
    }
}
