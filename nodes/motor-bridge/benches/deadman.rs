//! How late the bridge's deadman zeroes the motors, measured many times on a real bridge
//! process: the figure the tests leave to a benchmark (a shared machine is noisy), to run with
//! whatever load beside it the claim is about.
//!
//!     cargo bench -p omni-motor-bridge --bench deadman            (OMNI_BENCH_N=200 for more)
//!
//! The rig is the tests' own: a router, `omni motor-bridge` on the MegaPi emulator's pty in
//! this process (frames timestamped as they arrive, the emulator's thread at SCHED_FIFO), and
//! a Zenoh node here publishing twists at 50 Hz. Each round drives for 0.3 s, then the twists
//! stop with no goodbye (a dead publisher), and two figures are taken:
//! * **board:** from the last nonzero frame on the wire to all four ports told zero, minus
//!   command_timeout (this includes the pty's kernel hop to the emulator);
//! * **bridge:** the bridge's own log line, how long after its deadline its zero write returned.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Duration;

use common::*;
use omni_mecanum::RobotConfig;
use omni_protocol::Twist2;

fn main() {
    let rounds: usize =
        std::env::var("OMNI_BENCH_N").ok().and_then(|n| n.parse().ok()).unwrap_or(60);
    let timeout_s = RobotConfig::seed().safety.command_timeout_s;
    let mut rig = Rig::new("bench-deadman", &["--keepalive-ms", "0"]);
    let mut board_ms = Vec::with_capacity(rounds);
    for round in 0..rounds {
        let from = rig.emu().records().len();
        rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.1 * (round % 3) as f64)));
        let (ok, _) = rig.emu().wait_for(TIMEOUT, |r| r.len() >= from + 4 * 15);
        assert!(ok, "round {round}: the bridge did not follow the twists");
        rig.zenoh.drive(None);
        let (ok, records) =
            rig.emu().wait_for(TIMEOUT, |r| r.len() > from && deadman_gap(&r[from..]).is_some());
        assert!(ok, "round {round}: the deadman never zeroed the motors");
        let gap = deadman_gap(&records[from..]).expect("waited for");
        board_ms.push((gap.as_secs_f64() - timeout_s) * 1e3);
        // Parked a moment, so the next round starts from zero.
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut bridge_ms: Vec<f64> =
        deadman_lateness_s(&rig.bridge().log()).into_iter().map(|s| s * 1e3).collect();
    println!(
        "deadman, {rounds} rounds, command_timeout {:.0} ms, load {}",
        timeout_s * 1e3,
        std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim()
    );
    println!("| after the deadline | p50 | p95 | p99 | max | over 20 ms |");
    println!("|---|---|---|---|---|---|");
    for (name, v) in [
        ("board (last command frame -> zeros, minus timeout)", &mut board_ms),
        ("bridge (its zero write)", &mut bridge_ms),
    ] {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| {
            v.get(((v.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN)
        };
        let over = v.iter().filter(|&&x| x > 20.0).count();
        println!(
            "| {name} | {:.2} ms | {:.2} ms | {:.2} ms | {:.2} ms | {over} of {} |",
            q(0.5),
            q(0.95),
            q(0.99),
            q(1.0),
            v.len()
        );
    }
}
