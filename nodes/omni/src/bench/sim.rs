//! `omni bench sim`: the lockstep's steps per second against the seed's own simulation
//! algorithm ([`omni_lockstep::seed::RobotSimulator`], the seed report's Python transcribed), as
//! a ratio, on the seed's course (the built-in `configs/courses/seed-sim.toml`) and the ideal
//! plant.
//!
//! Three sides, each driving the course `--loops` times per run from the origin:
//! * the lockstep (`omni_lockstep::Lockstep`, as `omni simulate --loops N` builds it) with the
//!   seed's law (`configs/controller/seed.toml`): the same control law as the seed, so the same
//!   course step for step;
//! * the lockstep with the default controller (`configs/controller/default.toml`): what
//!   `omni simulate` runs;
//! * the seed's `RobotSimulator`: `move_to` (one law step, then 100 Euler sub-steps) until the
//!   arrival test passes, waypoint after waypoint.
//!
//! A step is one lockstep tick (planner, controller, safety gate, drive mapping, plant,
//! estimator) or one seed `move_to` call: each is one 50 ms control period. Both are Rust
//! compiled alike, so the ratio is the algorithms' cost, not Python's against Rust's.
//!
//! Each side runs once untimed (the warm-up, and the counts every timed run must repeat: all
//! three are deterministic), then `--runs` timed runs, interleaved (lockstep seed law, seed,
//! lockstep default law, again ...) so the machine's noise hits all alike. The ratio is the
//! median over runs of each run's lockstep steps/s over the seed's in the same round.
//!
//! The course check: the lockstep in seed mode and the seed visit the same waypoints, and per
//! visit their step counts agree within [`STEP_TOLERANCE`], as the lockstep's test
//! `seed_mode_reproduces_the_seeds_own_simulation` asserts (on the ideal plant they are equal);
//! the default law reaches every waypoint. A failed check prints the figures, then fails the
//! command.

use std::hint::black_box;
use std::time::Instant;

use anyhow::{Result, bail, ensure};
use omni_controller::ControllerParams;
use omni_estimator::FilterConfig;
use omni_lockstep::seed::RobotSimulator;
use omni_lockstep::{Localization, Lockstep, Setup};
use omni_protocol::Pose2;
use serde::Serialize;

use crate::configs;

/// The seed's control law, built in (`omni simulate --controller configs/controller/seed.toml`).
pub const SEED_CONTROLLER: (&str, &str) =
    ("configs/controller/seed.toml", include_str!("../../../../configs/controller/seed.toml"));

/// Loops per run by default: in a release build on a loaded 2-core machine, a run takes
/// 0.15-0.3 s for the lockstep and 0.4-0.6 s for the seed.
pub const DEFAULT_LOOPS: u32 = 600;
/// Timed runs of each side by default.
pub const DEFAULT_RUNS: u32 = 7;
/// Per waypoint visit, how many steps the lockstep in seed mode may differ from the seed (it
/// drives integer duties through the drive mapping; `tests/lockstep.rs` allows the same).
pub const STEP_TOLERANCE: u64 = 2;
/// Simulated seconds allowed per goal before the lockstep's run is cut off (`omni simulate`'s).
const MAX_TIME_PER_GOAL_S: f64 = 120.0;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Loops of the seed's course per run (each side drives it this many times).
    #[arg(long, value_name = "N", default_value_t = DEFAULT_LOOPS,
        value_parser = clap::value_parser!(u32).range(1..))]
    pub loops: u32,
    /// Timed runs of each side, interleaved.
    #[arg(long, value_name = "R", default_value_t = DEFAULT_RUNS,
        value_parser = clap::value_parser!(u32).range(1..))]
    pub runs: u32,
    /// One JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

// ---------------------------------------------------------------------------------------------
// The pure part: the setup, the drives (counts, not times), the figures from given times.

/// What every run drives.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The lockstep with the seed's law.
    pub seed_law: Setup,
    /// The lockstep with the default controller.
    pub default_law: Setup,
    /// The course's waypoints (scaled), once: the seed drives them `loops` times.
    pub points: Vec<Pose2>,
    pub loops: u32,
    /// The lockstep's step limit (120 simulated seconds per goal).
    pub max_steps: u64,
}

/// The built-in course, robot and ideal plant, `loops` times, with each law.
pub fn plan(loops: u32) -> Result<Plan> {
    ensure!(loops >= 1, "loops: at least 1");
    let mut course = configs::course(None)?;
    course.loops = loops;
    let seed: ControllerParams = configs::load_or(None, SEED_CONTROLLER)?;
    let default = configs::controller(None)?;
    let filter: FilterConfig = configs::load_or(None, configs::ESTIMATOR)?;
    let setup = |controller: ControllerParams| -> Result<Setup> {
        Ok(Setup {
            robot: configs::robot(None)?,
            dt_s: controller.dt_s,
            controller,
            course: course.clone(),
            plant: configs::plant(None)?,
            initial: Pose2::default(),
            localization: Localization::DeadReckoning,
            ekf: filter.ekf,
        })
    };
    let (seed_law, default_law) = (setup(seed)?, setup(default)?);
    let points: Vec<Pose2> = course.goals().iter().map(|(p, _)| *p).collect();
    let goals = points.len() as f64 * f64::from(loops);
    let dt_s = seed_law.dt_s.min(default_law.dt_s);
    let max_steps = (MAX_TIME_PER_GOAL_S * goals / dt_s).ceil() as u64;
    Ok(Plan { seed_law, default_law, points, loops, max_steps })
}

/// One side's drive of the course: what it counted, the same on every run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Drive {
    /// Steps run: lockstep ticks, or the seed's `move_to` calls.
    pub steps: u64,
    /// Per waypoint visit in order, the steps spent driving to it (the lockstep's
    /// `WaypointResult::steps`, the seed's `move_to` calls until its arrival test passed).
    #[serde(skip)]
    pub waypoint_steps: Vec<u64>,
    /// Waypoint visits reached.
    pub reached: usize,
    /// The course finished (not cut off by the step limit, or the seed's give-up).
    pub completed: bool,
    /// Twists the safety gate refused (the seed has none).
    pub refused: u64,
}

/// The lockstep over `setup`'s course (as `omni simulate` runs it, nothing recorded per tick).
pub fn drive_lockstep(setup: &Setup, max_steps: u64) -> Drive {
    let outcome = Lockstep::new(setup).run(max_steps, |_| {});
    let visits = outcome.waypoints.iter().filter(|w| !w.look);
    Drive {
        steps: outcome.steps,
        waypoint_steps: visits.clone().map(|w| w.steps).collect(),
        reached: visits.filter(|w| w.reached).count(),
        completed: outcome.completed,
        refused: outcome.refused.unwrap_or(0),
    }
}

/// The seed's `RobotSimulator` from the origin over `points`, `loops` times (each loop from
/// where the last ended, as the lockstep's course loops).
pub fn drive_seed(points: &[Pose2], loops: u32) -> Drive {
    let mut sim = RobotSimulator::new();
    let mut arrivals = Vec::with_capacity(points.len() * loops as usize);
    let completed = (0..loops).all(|_| sim.visualize_simulation_into(points, &mut arrivals));
    let waypoint_steps: Vec<u64> = arrivals.iter().map(|(steps, _)| *steps).collect();
    Drive {
        steps: waypoint_steps.iter().sum(),
        reached: waypoint_steps.len(),
        waypoint_steps,
        completed,
        refused: 0,
    }
}

/// Whether the lockstep in seed mode drove the seed's course.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct CourseCheck {
    /// Waypoint visits: the lockstep's, the seed's.
    pub visits: usize,
    pub seed_visits: usize,
    /// Visits whose step counts are equal.
    pub equal: usize,
    /// The largest difference of a visit's step counts.
    pub max_diff: u64,
    /// Same visits, all reached by both, each within [`STEP_TOLERANCE`], nothing refused.
    pub ok: bool,
}

pub fn same_course(lockstep: &Drive, seed: &Drive) -> CourseCheck {
    let pairs = || lockstep.waypoint_steps.iter().zip(&seed.waypoint_steps);
    let max_diff = pairs().map(|(a, b)| a.abs_diff(*b)).max().unwrap_or(0);
    let visits = lockstep.waypoint_steps.len();
    let seed_visits = seed.waypoint_steps.len();
    CourseCheck {
        visits,
        seed_visits,
        equal: pairs().filter(|(a, b)| a == b).count(),
        max_diff,
        ok: visits == seed_visits
            && visits > 0
            && lockstep.completed
            && seed.completed
            && lockstep.reached == visits
            && lockstep.refused == 0
            && max_diff <= STEP_TOLERANCE,
    }
}

/// Median, least and most of a set of runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    /// `None` for no values (or a non-finite one).
    pub fn of(values: &[f64]) -> Option<Spread> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 };
        Some(Spread { median, min: v[0], max: v[n - 1] })
    }
}

/// The three sides, in the order each round runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    LockstepSeedLaw,
    Seed,
    LockstepDefaultLaw,
}

impl Side {
    pub const ALL: [Side; 3] = [Side::LockstepSeedLaw, Side::Seed, Side::LockstepDefaultLaw];

    /// The lockstep's controller file (built in).
    pub fn controller(self) -> Option<&'static str> {
        match self {
            Side::LockstepSeedLaw => Some(SEED_CONTROLLER.0),
            Side::Seed => None,
            Side::LockstepDefaultLaw => Some(configs::CONTROLLER.0),
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Side::LockstepSeedLaw => "lockstep, seed law (configs/controller/seed.toml)",
            Side::Seed => "seed's RobotSimulator (transcribed)",
            Side::LockstepDefaultLaw => "lockstep, default law (configs/controller/default.toml)",
        }
    }

    /// Drives the course once (what the shell times).
    pub fn drive(self, plan: &Plan) -> Drive {
        match self {
            Side::LockstepSeedLaw => drive_lockstep(&plan.seed_law, plan.max_steps),
            Side::Seed => drive_seed(&plan.points, plan.loops),
            Side::LockstepDefaultLaw => drive_lockstep(&plan.default_law, plan.max_steps),
        }
    }
}

/// One side's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SideReport {
    pub side: Side,
    pub controller: Option<&'static str>,
    #[serde(flatten)]
    pub drive: Drive,
    pub steps_per_s: Spread,
    /// Each timed run's wall time, seconds, in order.
    pub wall_s: Vec<f64>,
}

/// Everything `omni bench sim` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub course: &'static str,
    pub plant: &'static str,
    pub waypoints: usize,
    pub loops: u32,
    pub runs: usize,
    pub sides: Vec<SideReport>,
    /// Per round, the lockstep's steps/s over the seed's: with the seed's law, with the
    /// default law.
    pub ratio_seed_law: Spread,
    pub ratio_default_law: Spread,
    /// The lockstep in seed mode against the seed, visit by visit.
    pub same_course: CourseCheck,
    /// The default law reached every waypoint visit the seed did.
    pub default_law_completed: bool,
}

/// The figures from each side's drive and its timed runs' wall times (`wall_s[i]` of each side
/// from the same round `i`), in [`Side::ALL`]'s order.
pub fn report(plan: &Plan, drives: [Drive; 3], wall_s: [Vec<f64>; 3]) -> Result<Report> {
    let runs = wall_s[0].len();
    ensure!(runs > 0 && wall_s.iter().all(|w| w.len() == runs), "every side needs the same runs");
    ensure!(wall_s.iter().flatten().all(|t| *t > 0.0), "a run took no time");
    let sps =
        |i: usize| -> Vec<f64> { wall_s[i].iter().map(|t| drives[i].steps as f64 / t).collect() };
    let per_side: Vec<Vec<f64>> = (0..3).map(sps).collect();
    let ratio = |i: usize| {
        let r: Vec<f64> = per_side[i].iter().zip(&per_side[1]).map(|(a, s)| a / s).collect();
        Spread::of(&r).expect("runs > 0, finite")
    };
    let (ratio_seed_law, ratio_default_law) = (ratio(0), ratio(2));
    let same_course = same_course(&drives[0], &drives[1]);
    let d = &drives[2];
    let default_law_completed = d.completed
        && d.refused == 0
        && d.reached == d.waypoint_steps.len()
        && d.reached == drives[1].waypoint_steps.len();
    let sides = Side::ALL
        .iter()
        .zip(drives)
        .zip(wall_s)
        .zip(&per_side)
        .map(|(((side, drive), wall_s), sps)| SideReport {
            side: *side,
            controller: side.controller(),
            drive,
            steps_per_s: Spread::of(sps).expect("runs > 0, finite"),
            wall_s,
        })
        .collect();
    Ok(Report {
        course: configs::COURSE.0,
        plant: configs::PLANT.0,
        waypoints: plan.points.len(),
        loops: plan.loops,
        runs,
        sides,
        ratio_seed_law,
        ratio_default_law,
        same_course,
        default_law_completed,
    })
}

/// `1,234,567`.
fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// `1.23 M` / `456.7 k`.
fn rate(per_s: f64) -> String {
    if per_s >= 1e6 { format!("{:.2} M", per_s / 1e6) } else { format!("{:.1} k", per_s / 1e3) }
}

/// The table, as printed without `--json`.
pub fn table(r: &Report) -> String {
    let mut out = format!(
        "omni bench sim: {} ({} waypoints) x {} loops, {}; {} timed run(s) of each side, interleaved\n\n",
        r.course, r.waypoints, r.loops, r.plant, r.runs
    );
    out += "| side | steps/run | steps/s median | min | max | / seed (median, min-max) |\n";
    out += "|---|--:|--:|--:|--:|--:|\n";
    for s in &r.sides {
        let ratio = match s.side {
            Side::LockstepSeedLaw => Some(r.ratio_seed_law),
            Side::LockstepDefaultLaw => Some(r.ratio_default_law),
            Side::Seed => None,
        };
        let ratio = ratio.map_or_else(
            || "1".to_owned(),
            |q| format!("{:.2}x ({:.2}-{:.2})", q.median, q.min, q.max),
        );
        out += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            s.side.label(),
            thousands(s.drive.steps),
            rate(s.steps_per_s.median),
            rate(s.steps_per_s.min),
            rate(s.steps_per_s.max),
            ratio
        );
    }
    let c = &r.same_course;
    out += &format!(
        "\nsame course (seed law against the seed): {} visits against {}, step counts equal at {}, \
         at most {} apart (tolerance {STEP_TOLERANCE}): {}\n",
        c.visits,
        c.seed_visits,
        c.equal,
        c.max_diff,
        if c.ok { "ok" } else { "FAILED" }
    );
    out += &format!(
        "default law: every visit reached: {}\n",
        if r.default_law_completed { "ok" } else { "FAILED" }
    );
    out
}

// ---------------------------------------------------------------------------------------------
// The shell: the clock.

/// Drives each side once untimed, then `runs` timed rounds of all three.
pub fn measure(plan: &Plan, runs: u32) -> Result<Report> {
    ensure!(runs >= 1, "runs: at least 1");
    let drives = Side::ALL.map(|side| side.drive(plan));
    let mut wall_s: [Vec<f64>; 3] = Default::default();
    for _ in 0..runs {
        for (i, side) in Side::ALL.iter().enumerate() {
            let started = Instant::now();
            let drive = black_box(side.drive(black_box(plan)));
            wall_s[i].push(started.elapsed().as_secs_f64());
            if drive != drives[i] {
                bail!("{}: a run counted differently from the first", side.label());
            }
        }
    }
    report(plan, drives, wall_s)
}

pub fn run(args: Args) -> Result<()> {
    let plan = plan(args.loops)?;
    let report = measure(&plan, args.runs)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", table(&report));
    }
    if !report.same_course.ok {
        bail!(
            "the lockstep in seed mode did not drive the seed's course: {:?}",
            report.same_course
        );
    }
    if !report.default_law_completed {
        bail!("the default controller did not reach every waypoint");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_parse() {
        let a: Args = crate::parse_flags(&[]);
        assert_eq!((a.loops, a.runs, a.json), (DEFAULT_LOOPS, DEFAULT_RUNS, false));
        let a: Args = crate::parse_flags(&["--loops", "3", "--runs", "2", "--json"]);
        assert_eq!((a.loops, a.runs, a.json), (3, 2, true));
    }

    #[test]
    fn both_sides_drive_the_seeds_course_alike() {
        let plan = plan(2).unwrap();
        assert_eq!(plan.points.len(), 6);
        assert_eq!(plan.seed_law.course.loops, 2);
        let [lockstep, seed, default] = Side::ALL.map(|s| s.drive(&plan));
        for d in [&lockstep, &seed, &default] {
            assert_eq!(d.waypoint_steps.len(), 12, "{d:?}");
            assert!(d.completed && d.reached == 12 && d.refused == 0, "{d:?}");
        }
        // A tick per control step, plus the ticks the goal changes cost.
        assert!(lockstep.steps >= lockstep.waypoint_steps.iter().sum::<u64>());
        assert_eq!(seed.steps, seed.waypoint_steps.iter().sum::<u64>());
        let check = same_course(&lockstep, &seed);
        assert!(check.ok, "{check:?}");
        assert_eq!((check.visits, check.seed_visits), (12, 12));
        // The second loop drives the first one's waypoints again.
        assert_eq!(drive_seed(&plan.points, 1).waypoint_steps, seed.waypoint_steps[..6]);
        // Pure: the same drive every time.
        assert_eq!(Side::LockstepSeedLaw.drive(&plan), lockstep);
    }

    #[test]
    fn a_different_course_fails_the_check() {
        let plan = plan(1).unwrap();
        let lockstep = drive_lockstep(&plan.seed_law, plan.max_steps);
        let mut seed = drive_seed(&plan.points, 1);
        assert!(same_course(&lockstep, &seed).ok);
        seed.waypoint_steps[3] += STEP_TOLERANCE + 10;
        let c = same_course(&lockstep, &seed);
        assert!(!c.ok && c.max_diff > STEP_TOLERANCE, "{c:?}");
        let shorter = drive_seed(&plan.points[..5], 1);
        assert!(!same_course(&lockstep, &shorter).ok);
    }

    #[test]
    fn the_report_is_the_drives_over_the_given_times() {
        let plan = plan(1).unwrap();
        let drives = Side::ALL.map(|s| s.drive(&plan));
        let steps = drives.each_ref().map(|d| d.steps as f64);
        // Three rounds: the lockstep (seed law) 2x, 4x, 3x the seed's rate.
        let wall_s = [
            vec![steps[0] / 2e6, steps[0] / 4e6, steps[0] / 3e6],
            vec![steps[1] / 1e6, steps[1] / 1e6, steps[1] / 1e6],
            vec![steps[2] / 1e6, steps[2] / 5e5, steps[2] / 2e6],
        ];
        let r = report(&plan, drives.clone(), wall_s).unwrap();
        assert_eq!((r.runs, r.loops, r.waypoints, r.sides.len()), (3, 1, 6, 3));
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9 * b.abs().max(1.0);
        let (q, d) = (r.ratio_seed_law, r.ratio_default_law);
        assert!(close(q.median, 3.0) && close(q.min, 2.0) && close(q.max, 4.0), "{q:?}");
        assert!(close(d.median, 1.0) && close(d.min, 0.5) && close(d.max, 2.0), "{d:?}");
        assert!(close(r.sides[1].steps_per_s.median, 1e6));
        assert_eq!(r.sides.iter().map(|s| s.side).collect::<Vec<_>>(), Side::ALL);
        assert!(r.same_course.ok && r.default_law_completed);

        let table = table(&r);
        assert!(table.contains("| lockstep, seed law") && table.contains("3.00x (2.00-4.00)"));
        assert!(table.contains(": ok") && !table.contains("FAILED"), "{table}");
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["sides"][0]["side"], "lockstep_seed_law");
        assert_eq!(json["sides"][0]["controller"], "configs/controller/seed.toml");
        assert!(json["sides"][1]["controller"].is_null());
        assert_eq!(json["sides"][1]["steps"], drives[1].steps);
        assert_eq!(json["sides"][2]["wall_s"].as_array().unwrap().len(), 3);
        assert!(json["ratio_seed_law"]["median"].is_f64());
        assert_eq!(json["same_course"]["ok"], true);

        let uneven = [vec![1.0], vec![1.0, 1.0], vec![1.0]];
        assert!(report(&plan, drives, uneven).is_err());
    }

    #[test]
    fn measure_times_every_side_every_round() {
        let plan = plan(1).unwrap();
        let r = measure(&plan, 2).unwrap();
        assert!(r.sides.iter().all(|s| s.wall_s.len() == 2 && s.steps_per_s.min > 0.0));
        assert!(r.same_course.ok && r.default_law_completed);
    }

    #[test]
    fn spreads_and_numbers() {
        let s = Spread::of(&[3.0, 1.0, 2.0]).unwrap();
        assert_eq!((s.median, s.min, s.max), (2.0, 1.0, 3.0));
        assert_eq!(Spread::of(&[4.0, 1.0]).unwrap().median, 2.5);
        assert!(Spread::of(&[]).is_none() && Spread::of(&[f64::NAN]).is_none());
        assert_eq!(thousands(1_234_567), "1,234,567");
        assert_eq!(thousands(12), "12");
        assert_eq!(rate(2_345_678.0), "2.35 M");
        assert_eq!(rate(456_700.0), "456.7 k");
    }
}
