//! What `omni simulate` (and `omni demo`) print: the `--json` object, the per-waypoint table.

use std::io::Write;

use omni_lockstep::Outcome;
use omni_mecanum::wrap_angle;
use omni_protocol::Pose2;

use super::Prepared;

/// What the per-waypoint count in the table and the JSON counts, and under which name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Counts {
    /// `steps`: control ticks of `dt_s` spent driving to the waypoint (`omni simulate`, the
    /// seed's count of `move_to` calls); the total is every tick run.
    Ticks,
    /// `statuses`: status reports the controller sent while driving to it (`omni demo`: one
    /// per controller step, which runs on every pose, 50 per second with the simulator).
    Statuses,
}

impl Counts {
    pub fn name(self) -> &'static str {
        match self {
            Counts::Ticks => "steps",
            Counts::Statuses => "statuses",
        }
    }
}

fn triple(p: Pose2) -> [f64; 3] {
    [p.x, p.y, p.theta]
}

/// Position error (cm) and heading error (deg) of `a` against `b`.
fn errors(a: Pose2, b: Pose2) -> (f64, f64) {
    ((a.x - b.x).hypot(a.y - b.y) * 100.0, wrap_angle(a.theta - b.theta).to_degrees().abs())
}

/// The `--json` object (also printed by `omni demo --json`).
pub fn print_json(outcome: &Outcome, wall_time_s: f64, counts: Counts) -> anyhow::Result<()> {
    write_json(&json_summary(outcome, wall_time_s, counts))
}

/// One line of JSON on stdout.
pub fn write_json(summary: &serde_json::Value) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    serde_json::to_writer(&mut out, summary)?;
    writeln!(out)?;
    Ok(())
}

/// The run's summary, as `--json` prints it.
pub fn json_summary(outcome: &Outcome, wall_time_s: f64, counts: Counts) -> serde_json::Value {
    let waypoints: Vec<serde_json::Value> = outcome
        .waypoints
        .iter()
        .map(|w| {
            serde_json::json!({
                "goal": triple(w.goal),
                counts.name(): w.steps,
                "reached": w.reached,
                "estimate": triple(w.estimate),
                "truth": triple(w.truth),
                // Where it stood when the planner moved on (after a course's settle).
                "settled": {
                    "estimate": triple(w.settled_estimate),
                    "truth": triple(w.settled_truth),
                },
            })
        })
        .collect();
    let summary = serde_json::json!({
        "waypoints": waypoints,
        "final": {
            "estimate": triple(outcome.final_estimate),
            "truth": triple(outcome.final_truth),
        },
        counts.name(): outcome.steps,
        "sim_time_s": outcome.sim_time_s,
        "wall_time_s": wall_time_s,
    });
    let mut summary = summary;
    if let Some(d) = outcome.detections {
        let landmarks: Vec<serde_json::Value> = outcome
            .landmarks
            .iter()
            .map(|l| serde_json::json!({ "id": l.id, "estimate": l.estimate, "truth": l.truth }))
            .collect();
        summary["landmarks"] = landmarks.into();
        summary["detections_used"] = d.used.into();
        summary["detections_rejected"] = (d.rejected + d.unknown + d.too_late).into();
    }
    summary
}

fn fmt_pose(p: Pose2) -> String {
    format!("({:7.3}, {:7.3}, {:6.3})", p.x, p.y, p.theta)
}

pub(super) fn print_table(prepared: &Prepared, outcome: &Outcome, wall_time_s: f64) {
    println!(
        "course {}, controller {}, plant {}, dt {} s",
        prepared.course_origin,
        prepared.controller_origin,
        prepared.plant_origin,
        prepared.setup.dt_s
    );
    print_waypoints(outcome, Counts::Ticks);
    let reached = outcome.waypoints.iter().filter(|w| w.reached).count();
    println!(
        "{reached} of {} goals reached in {} steps: {:.2} s simulated in {:.3} s ({:.0} steps/s)",
        outcome.waypoints.len(),
        outcome.steps,
        outcome.sim_time_s,
        wall_time_s,
        outcome.steps as f64 / wall_time_s.max(1e-9),
    );
    if let Some(refused) = outcome.refused.filter(|&n| n > 0) {
        println!("{refused} twists refused by the safety gate");
    }
}

/// The per-waypoint table and the final line (also printed by `omni demo`).
pub fn print_waypoints(outcome: &Outcome, counts: Counts) {
    println!(
        "{:>5}  {:<26} {:>8}  {:<26} {:<26} {:>8} {:>8} {:>8} {:>8} {:>10} {:>11}",
        "#",
        "goal (x m, y m, th rad)",
        counts.name(),
        "estimate",
        "truth",
        "err cm",
        "err deg",
        "drift cm",
        "drift deg",
        "settled cm",
        "settled deg"
    );
    for (n, w) in outcome.waypoints.iter().enumerate() {
        // Error: where the robot really is against the goal; drift: truth against estimate;
        // settled: the error when the planner moved on (after a course's settle_s).
        let (e_cm, e_deg) = errors(w.truth, w.goal);
        let (d_cm, d_deg) = errors(w.truth, w.estimate);
        let (s_cm, s_deg) = errors(w.settled_truth, w.goal);
        let mark = if w.reached { "" } else { "  not reached" };
        println!(
            "{:>5}  {:<26} {:>8}  {:<26} {:<26} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>10.2} {:>11.2}{mark}",
            n + 1,
            fmt_pose(w.goal),
            w.steps,
            fmt_pose(w.estimate),
            fmt_pose(w.truth),
            e_cm,
            e_deg,
            d_cm,
            d_deg,
            s_cm,
            s_deg,
        );
    }
    let (d_cm, d_deg) = errors(outcome.final_truth, outcome.final_estimate);
    println!(
        "final: estimate {}  truth {}  drift {:.2} cm / {:.2} deg",
        fmt_pose(outcome.final_estimate),
        fmt_pose(outcome.final_truth),
        d_cm,
        d_deg
    );
}
