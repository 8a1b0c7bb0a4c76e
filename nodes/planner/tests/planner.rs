//! The planner core at its boundaries: course files, dwell, loops, ids, ignored reports.

mod support;

use std::path::Path;

use omni_mecanum::config::{ConfigError, load, parse};
use omni_planner::{Course, Left, Planner, SettleEnd, SettleSigma, ToleranceSpec};
use omni_protocol::{GoalState, Pose2};
use support::status;

fn course_file(name: &str) -> Course {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/courses").join(name);
    load(&path).unwrap()
}

fn course(text: &str) -> Result<Course, ConfigError> {
    parse("course.toml", text)
}

#[test]
fn seed_courses_load_and_scale() {
    let sim = course_file("seed-sim.toml");
    assert_eq!(sim.waypoints.len(), 6);
    assert_eq!((sim.scale, sim.dwell_s, sim.loops), (1.0, 0.0, 1));
    assert_eq!(sim.tolerance, ToleranceSpec::SEED);
    let robot = course_file("seed-robot.toml");
    let goals = robot.goals();
    assert_eq!(goals.len(), 6);
    assert_eq!(robot.dwell_s, 1.0);
    // (-1, 1, -1.57) scaled by the seed's k = 0.8: headings are not scaled.
    assert_eq!(goals[3].0, Pose2::new(-0.8, 0.8, -1.57));
    assert_eq!(goals[3].1.xy_m, 0.2);
}

#[test]
fn every_shipped_course_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/courses");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    for name in &names {
        let course: Course = load(&dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
        assert!(!course.goals().is_empty(), "{name}");
    }
    for shipped in [
        "arena-octagon.toml",
        "arena-square.toml",
        "closed-loop.toml",
        "seed-robot.toml",
        "seed-sim.toml",
    ] {
        assert!(names.iter().any(|n| n == shipped), "{shipped} is not in configs/courses");
    }
    let closed = course_file("closed-loop.toml").goals();
    let poses: Vec<Pose2> = closed.iter().map(|(p, _)| *p).collect();
    let pi = std::f64::consts::PI;
    let expected = [
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(1.0, 0.0, 0.0),
        Pose2::new(1.0, 2.0, pi),
        Pose2::default(),
    ];
    assert_eq!(poses, expected);
}

#[test]
fn bad_courses_name_the_key_and_line() {
    let empty = course("waypoints = []\n").unwrap_err();
    assert_eq!(empty.to_string(), "course.toml:1: waypoints: the course has no waypoints");
    let nan = course("waypoints = [\n  [0, 0, 0],\n  [1, nan, 0],\n]\n").unwrap_err();
    assert_eq!(nan.to_string(), "course.toml:3: waypoints.1: y must be a finite number, got NaN");
    let unknown = course("waypoints = [[0, 0, 0]]\nscael = 2.0\n").unwrap_err();
    assert!(unknown.to_string().starts_with("course.toml:2:"), "{unknown}");
    assert!(unknown.to_string().contains("unknown field `scael`"), "{unknown}");
    let short = course("waypoints = [[0, 0]]\n").unwrap_err();
    assert!(short.to_string().starts_with("course.toml:1:"), "{short}");
    let scale = course("waypoints = [[0, 0, 0]]\nscale = -1\n").unwrap_err();
    assert_eq!(scale.to_string(), "course.toml:2: scale: must be a positive number, got -1");
    let tol = course("waypoints = [[0, 0, 0]]\n[tolerance]\nxy_m = 0\ntheta_rad = 0.1\n");
    assert_eq!(
        tol.unwrap_err().to_string(),
        "course.toml:3: tolerance.xy_m: must be a positive number, got 0"
    );
    let dwell = course("waypoints = [[0, 0, 0]]\ndwell_s = inf\n").unwrap_err();
    assert!(dwell.to_string().starts_with("course.toml:2: dwell_s:"), "{dwell}");
}

#[test]
fn a_waypoint_may_carry_its_own_tolerance() {
    let c = course(
        "waypoints = [\n  [1, 0, 0],\n  { pose = [2, 0, 0.5], tolerance = { xy_m = 0.01, theta_rad = 0.02 } },\n]\n",
    )
    .unwrap();
    let goals = c.goals();
    assert_eq!(goals[0].1.xy_m, 0.2, "the course's default: the seed's");
    assert_eq!((goals[1].1.xy_m, goals[1].1.theta_rad), (0.01, 0.02));
    assert_eq!(goals[1].0, Pose2::new(2.0, 0.0, 0.5));
    let bad =
        course("waypoints = [{ pose = [1, 0, 0], tolerance = { xy_m = -1, theta_rad = 1 } }]\n");
    assert!(bad.unwrap_err().to_string().contains("waypoints.0.tolerance.xy_m"));
    let typo = course("waypoints = [{ pos = [1, 0, 0] }]\n").unwrap_err();
    assert!(typo.to_string().contains("unknown field `pos`"), "{typo}");
}

#[test]
fn advances_on_reached_and_finishes_on_the_last() {
    let c = course("waypoints = [[1, 0, 0], [2, 0, 0]]\n").unwrap();
    let mut p = Planner::new(&c);
    assert_eq!(p.total_goals(), Some(2));
    let out = p.step(0.0);
    let first = out.goal.unwrap();
    assert!(out.changed && !out.done && !first.last);
    assert_eq!((first.id, out.index, out.count), (1, 0, 2));
    // Re-stepping without news changes nothing.
    assert!(!p.step(0.05).changed);
    p.on_status(&status(first.id, GoalState::Active), 0.1);
    assert!(!p.step(0.1).changed);
    p.on_status(&status(first.id, GoalState::Reached), 0.15);
    let out = p.step(0.15);
    let second = out.goal.unwrap();
    assert!(out.changed && second.last && second.id == 2 && out.index == 1);
    // A late report on the old goal does not skip the new one.
    p.on_status(&status(first.id, GoalState::Reached), 0.2);
    assert!(!p.step(0.2).changed);
    p.on_status(&status(second.id, GoalState::Reached), 0.3);
    let out = p.step(0.3);
    assert!(out.done && !out.changed);
    assert_eq!(out.goal.unwrap().id, second.id, "the last goal is kept");
}

#[test]
fn holds_the_reached_goal_through_the_dwell() {
    let c = course("waypoints = [[1, 0, 0], [2, 0, 0]]\ndwell_s = 1.0\n").unwrap();
    let mut p = Planner::new(&c);
    let first = p.step(0.0).goal.unwrap();
    let dt = 0.05;
    let reached_tick = 47;
    p.on_status(&status(first.id, GoalState::Reached), reached_tick as f64 * dt);
    // 20 ticks of 0.05 s = 1 s: the goal changes on the 20th tick after, not before (the time
    // is computed as tick * dt, as the lockstep simulator does, with its round-off).
    for tick in reached_tick..reached_tick + 20 {
        let out = p.step(tick as f64 * dt);
        assert!(!out.changed, "tick {tick}");
        assert_eq!(out.goal.unwrap().id, first.id);
    }
    let out = p.step((reached_tick + 20) as f64 * dt);
    assert!(out.changed && out.goal.unwrap().id == first.id + 1);
}

#[test]
fn settle_holds_every_goal_the_last_one_too_and_waits_out_a_drive_back() {
    let c = course("waypoints = [[1, 0, 0], [2, 0, 0]]\nsettle_s = 1.0\n").unwrap();
    let mut p = Planner::new(&c);
    let first = p.step(0.0).goal.unwrap();
    p.on_status(&status(first.id, GoalState::Reached), 1.0);
    // A landmark correction sends the controller back to the goal at 1.5 s; at 2.0 s the
    // settle is over but the robot is still on its way: the goal is held.
    p.on_status(&status(first.id, GoalState::Active), 1.5);
    let out = p.step(2.0);
    assert!(!out.changed && out.goal.unwrap().id == first.id);
    // Reached again at 2.2 s: the settle counts from the first arrival, so it moves on now.
    p.on_status(&status(first.id, GoalState::Reached), 2.2);
    let out = p.step(2.2);
    assert!(out.changed && !out.done);
    let last = out.goal.unwrap();
    assert!(last.last);
    // The last goal is held too: not done at its first Reached, done a settle later.
    p.on_status(&status(last.id, GoalState::Reached), 3.0);
    assert!(!p.step(3.0).done && !p.step(3.95).done);
    let out = p.step(4.0);
    assert!(out.done && !out.changed);
    // Without settle_s, the last goal's first Reached ends the course (the seed).
    let c = course("waypoints = [[1, 0, 0]]\n").unwrap();
    let mut p = Planner::new(&c);
    let only = p.step(0.0).goal.unwrap();
    p.on_status(&status(only.id, GoalState::Reached), 1.0);
    assert!(p.step(1.0).done);
    let bad = course("waypoints = [[0, 0, 0]]\nsettle_s = -1\n").unwrap_err();
    assert!(bad.to_string().starts_with("course.toml:2: settle_s: must be a number >= 0"), "{bad}");
}

/// A pose covariance with `sigma_m` on both axes and `sigma_rad` on the heading.
fn covariance(sigma_m: f64, sigma_rad: f64) -> [f64; 6] {
    [sigma_m * sigma_m, 0.0, 0.0, sigma_m * sigma_m, 0.0, sigma_rad * sigma_rad]
}

const SURE: &str = "waypoints = [[1, 0, 0], [2, 0, 0]]\nsettle_s = 1.0\n\
                    settle_sigma = { xy_m = 0.005, theta_rad = 0.005 }\nsettle_max_s = 4.0\n";

#[test]
fn settle_sigma_holds_until_the_landmarks_have_pinned_the_estimate_down() {
    let mut p = Planner::new(&course(SURE).unwrap());
    let first = p.step(0.0).goal.unwrap();
    p.on_pose(&covariance(0.02, 0.02));
    p.on_status(&status(first.id, GoalState::Reached), 1.0);
    // Past settle_s, the detections are still averaging the estimate down: held.
    p.on_pose(&covariance(0.008, 0.004));
    assert!(!p.step(2.5).changed);
    // Sure enough on the position but not yet on the heading: held.
    p.on_pose(&covariance(0.004, 0.006));
    assert!(!p.step(2.8).changed);
    p.on_pose(&covariance(0.004, 0.004));
    let out = p.step(3.0);
    assert!(out.changed && out.goal.unwrap().id == first.id + 1);
    let sure = SettleEnd::Sure { xy_m: 0.004, theta_rad: 0.004 };
    assert_eq!(out.left, Some(Left { index: 0, look: false, held_s: 2.0, end: sure }));
    assert_eq!(sure.to_string(), "the estimate sure to 4.0 mm / 0.23 deg");
    // Not sooner than settle_s however sure: the drive back has that long to happen.
    let last = out.goal.unwrap();
    p.on_status(&status(last.id, GoalState::Reached), 3.0);
    assert!(!p.step(3.5).done);
    assert!(p.step(4.0).done);
}

#[test]
fn settle_sigma_moves_on_when_nothing_corrects_the_estimate_and_at_settle_max_s() {
    // The SURE course's first goal reached at 1 s with the estimate at `sigma` (if heard).
    let reached = |sigma: Option<(f64, f64)>| {
        let mut p = Planner::new(&course(SURE).unwrap());
        let first = p.step(0.0).goal.unwrap();
        if let Some((xy, theta)) = sigma {
            p.on_pose(&covariance(xy, theta));
        }
        p.on_status(&status(first.id, GoalState::Reached), 1.0);
        p
    };
    // Dead reckoning (no tag in view): the estimate gets no surer at the stop, so holding on
    // would not help: the settle ends with settle_s.
    let mut p = reached(Some((0.03, 0.02)));
    p.on_pose(&covariance(0.031, 0.021));
    assert!(!p.step(1.9).changed);
    assert_eq!(p.step(2.0).left.map(|l| l.end), Some(SettleEnd::NoSurer));
    // Getting surer, but too slowly: settle_max_s (4 s after the arrival) ends it.
    let mut p = reached(Some((0.03, 0.02)));
    p.on_pose(&covariance(0.02, 0.01));
    assert!(!p.step(4.9).changed);
    assert_eq!(p.step(5.0).left.map(|l| l.end), Some(SettleEnd::MaxTime));
    // No estimate heard at all: settle_max_s too.
    let mut p = reached(None);
    assert!(!p.step(4.9).changed && p.step(5.0).changed);
}

#[test]
fn settle_sigma_reads_the_longer_axis_and_bad_values_name_their_key() {
    // 2 cm along a diagonal, 1 mm across it: the longer axis counts, whatever its direction.
    let (a, b) = (0.02f64.powi(2), 0.001f64.powi(2));
    let (xy, theta) =
        SettleSigma::of(&[(a + b) / 2.0, (a - b) / 2.0, 0.0, (a + b) / 2.0, 0.0, 1e-4]);
    assert!((xy - 0.02).abs() < 1e-12 && (theta - 0.01).abs() < 1e-12);
    // Ground truth's zeros: as sure as can be.
    assert_eq!(SettleSigma::of(&[0.0; 6]), (0.0, 0.0));
    let sure = "settle_sigma = { xy_m = 0.005, theta_rad = 0.005 }\n";
    let text = format!("waypoints = [[0, 0, 0]]\n{sure}settle_s = 3\nsettle_max_s = 2\n");
    let bad = course(&text).unwrap_err().to_string();
    assert!(bad.contains("settle_max_s: must be a number >= settle_s (3), got 2"), "{bad}");
    // Without settle_sigma, settle_max_s is not read: a long settle_s stays valid.
    assert!(course("waypoints = [[0, 0, 0]]\nsettle_s = 30\n").is_ok());
    let text = "waypoints = [[0, 0, 0]]\nsettle_sigma = { xy_m = 0.005, theta_rad = -1 }\n";
    let bad = course(text).unwrap_err().to_string();
    assert!(bad.contains("settle_sigma.theta_rad: must be a positive number"), "{bad}");
}

#[test]
fn loops_issue_fresh_ids_and_only_the_final_goal_is_last() {
    let c = course("waypoints = [[1, 0, 0], [2, 0, 0], [3, 0, 0]]\nloops = 3\n").unwrap();
    let mut p = Planner::new(&c);
    assert_eq!(p.total_goals(), Some(9));
    let mut ids = Vec::new();
    let mut t = 0.0;
    while !p.step(t).done {
        let out = p.step(t);
        let g = out.goal.unwrap();
        if ids.last() != Some(&g.id) {
            ids.push(g.id);
            assert_eq!(g.last, ids.len() == 9, "goal {}", ids.len());
            assert_eq!(out.loop_index as usize, (ids.len() - 1) / 3);
            assert_eq!(g.pose.x, (out.index + 1) as f64);
        }
        p.on_status(&status(g.id, GoalState::Reached), t);
        t += 0.05;
    }
    assert_eq!(ids, (1..=9).collect::<Vec<u32>>());
}

#[test]
fn loops_zero_runs_forever() {
    let c = course("waypoints = [[1, 0, 0], [2, 0, 0]]\nloops = 0\n").unwrap();
    let mut p = Planner::new(&c);
    assert_eq!(p.total_goals(), None);
    for tick in 0..1000 {
        let out = p.step(tick as f64);
        assert!(!out.done);
        let g = out.goal.unwrap();
        assert!(!g.last);
        assert_eq!(g.id, tick + 1);
        p.on_status(&status(g.id, GoalState::Reached), tick as f64);
    }
}

#[test]
fn an_aborted_goal_is_reissued_under_a_new_id() {
    let c = course("waypoints = [[1, 0, 0], [2, 0, 0]]\n").unwrap();
    let mut p = Planner::new(&c);
    let first = p.step(0.0).goal.unwrap();
    p.on_status(&status(first.id, GoalState::Aborted), 0.1);
    let out = p.step(0.1);
    let retry = out.goal.unwrap();
    assert!(out.changed && out.index == 0);
    assert_eq!(retry.pose, first.pose);
    assert_ne!(retry.id, first.id);
    // The old id's reports no longer count.
    p.on_status(&status(first.id, GoalState::Reached), 0.2);
    assert!(!p.step(0.2).changed);
    p.on_status(&status(retry.id, GoalState::Reached), 0.3);
    assert_eq!(p.step(0.3).index, 1);
}

/// A waypoint with a `look_theta` is two goals: its position facing the look (held like any
/// waypoint until the estimate is sure), then the waypoint itself; the course's other
/// waypoints are one goal each, and the last goal is the last waypoint, never a look.
#[test]
fn a_waypoint_that_looks_first_is_two_goals() {
    let c = course(
        "waypoints = [\n  { pose = [1, 0, 0], look_theta = -0.5 },\n  [2, 0, 0],\n  \
         { pose = [3, 1, 1.5], look_theta = 3.0 },\n]\nsettle_s = 1.0\n\
         settle_sigma = { xy_m = 0.01, theta_rad = 0.01 }\n",
    )
    .unwrap();
    let mut p = Planner::new(&c);
    assert_eq!(p.total_goals(), Some(5));
    assert_eq!(p.goals().len(), 3, "the waypoints, without their looks");
    let mut issued = Vec::new();
    let mut lefts = Vec::new();
    let sure = [1e-6, 0.0, 0.0, 1e-6, 0.0, 1e-6];
    let mut now = 0.0;
    while !p.is_done() {
        let out = p.step(now);
        if let Some(left) = out.left {
            lefts.push((left.index, left.look));
        }
        if out.done {
            break;
        }
        let g = out.goal.unwrap();
        if out.changed {
            issued.push((out.index, out.look, g.pose, g.last));
        }
        p.on_pose(&sure);
        p.on_status(&status(g.id, GoalState::Reached), now);
        now += 0.05;
        assert!(now < 100.0);
    }
    assert_eq!(
        issued,
        [
            (0, true, Pose2::new(1.0, 0.0, -0.5), false),
            (0, false, Pose2::new(1.0, 0.0, 0.0), false),
            (1, false, Pose2::new(2.0, 0.0, 0.0), false),
            (2, true, Pose2::new(3.0, 1.0, 3.0), false),
            (2, false, Pose2::new(3.0, 1.0, 1.5), true),
        ]
    );
    assert_eq!(lefts, [(0, true), (0, false), (1, false), (2, true), (2, false)]);
    // Held for the settle like a waypoint: the look is left 1 s after its arrival at the
    // earliest, not at its first `Reached`.
    let mut p = Planner::new(&c);
    let look = p.step(0.0).goal.unwrap();
    p.on_pose(&sure);
    p.on_status(&status(look.id, GoalState::Reached), 0.0);
    assert!(!p.step(0.95).changed, "the look is held");
    let out = p.step(1.0);
    assert!(out.changed && !out.look && out.goal.unwrap().pose.theta == 0.0);
    // Round trip, and a look that is not a number is refused where it is.
    let again: Course = course(&toml::to_string(&c).unwrap()).unwrap();
    assert_eq!(again, c);
    let bad = course("waypoints = [{ pose = [1, 0, 0], look_theta = nan }]\n").unwrap_err();
    assert!(bad.to_string().contains("waypoints.0.look_theta"), "{bad}");
}

/// A waypoint's own `settle_s` holds it that long, and only it; the others keep the course's.
/// Past `settle_max_s` (with `settle_sigma`), or not a number, it is refused where it is.
#[test]
fn a_waypoints_own_settle_holds_it_and_only_it() {
    let c = course(
        "waypoints = [{ pose = [0, 0, 0], settle_s = 3.0 }, [1, 0, 0], [2, 0, 0]]\nsettle_s = 0.5\n",
    )
    .unwrap();
    let mut p = Planner::new(&c);
    let mut held = Vec::new();
    let mut now = 0.0;
    while !p.is_done() {
        let out = p.step(now);
        if let Some(left) = out.left {
            held.push((left.index, (left.held_s * 100.0).round() / 100.0));
        }
        if out.done {
            break;
        }
        p.on_status(&status(out.goal.unwrap().id, GoalState::Reached), now);
        now += 0.05;
        assert!(now < 100.0);
    }
    assert_eq!(held, [(0, 3.0), (1, 0.5), (2, 0.5)]);
    let again: Course = course(&toml::to_string(&c).unwrap()).unwrap();
    assert_eq!(again, c);
    for (text, key) in [
        ("waypoints = [{ pose = [1, 0, 0], settle_s = -1 }]\n", "waypoints.0.settle_s"),
        (
            "waypoints = [[0, 0, 0], { pose = [1, 0, 0], settle_s = 9 }]\nsettle_s = 1\n\
             settle_sigma = { xy_m = 0.01, theta_rad = 0.01 }\nsettle_max_s = 8\n",
            "waypoints.1.settle_s",
        ),
    ] {
        let err = course(text).unwrap_err().to_string();
        assert!(err.contains(key), "{text}: {err}");
    }
}
