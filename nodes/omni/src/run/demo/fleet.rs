//! `omni demo --robots N`: N simulated robots on one router, `robot1` .. `robotN`, each with
//! its own simulator, estimator, controller and planner processes, each on the course shifted
//! along y so that no two courses overlap; one summary row per robot, every trajectory in one
//! plot, every robot in one recording.
//!
//! The pure parts are here ([`expand`], [`shifted`], [`spacing_m`], [`summary_rows`]); the
//! demo's `run` starts the launch and watches each robot with the single-robot [`Watch`].

use omni_planner::Course;
use omni_protocol::{Pose2, RobotName};

use super::watch::Watch;
use crate::run::launch::{LaunchFile, ProcessSpec};

/// The processes that are per robot; everything else (the router, the recorder) is shared.
const PER_ROBOT: [&str; 5] = ["simulator", "tags", "estimator", "controller", "planner"];

/// `<prefix>1` .. `<prefix>N` (`robot1` .. `robotN` with the default `--robot`).
pub fn names(prefix: &RobotName, n: usize) -> Result<Vec<RobotName>, omni_protocol::KeyError> {
    (1..=n).map(|k| RobotName::new(&format!("{prefix}{k}"))).collect()
}

/// How far apart the robots' courses are, metres: the course's extent in y (scaled) and a
/// metre between neighbours, so neither the paths nor the robots' footprints meet.
pub fn spacing_m(course: &Course) -> f64 {
    let ys = course.waypoints.iter().map(|w| w.pose.y * course.scale);
    let (lo, hi) = ys.fold((0.0_f64, 0.0_f64), |(lo, hi), y| (lo.min(y), hi.max(y)));
    (hi - lo) + 1.0
}

/// `course` moved by `dy_m` along the world's y (in the file's units: before `scale`).
pub fn shifted(course: &Course, dy_m: f64) -> Course {
    let mut out = course.clone();
    for w in &mut out.waypoints {
        w.pose.y += dy_m / course.scale;
    }
    out
}

/// The launch of one robot (`template`, with every file and flag already set) grown to one per
/// robot: each per-robot process once per robot, named `<name>-<robot>` and given `--robot`,
/// and `args_for(robot index, process name)` extra arguments (its course, its start pose).
pub fn expand(
    template: &LaunchFile,
    robots: &[RobotName],
    mut args_for: impl FnMut(usize, &str) -> Vec<(String, String)>,
) -> LaunchFile {
    let mut file = template.clone();
    file.processes.clear();
    for p in &template.processes {
        if !PER_ROBOT.contains(&p.args[0].as_str()) {
            file.processes.push(p.clone());
        }
    }
    for (i, robot) in robots.iter().enumerate() {
        for p in template.processes.iter().filter(|p| PER_ROBOT.contains(&p.args[0].as_str())) {
            let mut args = p.args.clone();
            for (flag, value) in args_for(i, &p.name) {
                set(&mut args, &flag, &value);
            }
            set(&mut args, "--robot", robot.as_str());
            file.processes.push(ProcessSpec {
                name: format!("{}-{robot}", p.name),
                args,
                ..p.clone()
            });
        }
    }
    file
}

fn set(args: &mut Vec<String>, flag: &str, value: &str) {
    match args.iter().position(|a| a == flag) {
        Some(i) if i + 1 < args.len() => args[i + 1] = value.to_owned(),
        _ => args.extend([flag.to_owned(), value.to_owned()]),
    }
}

/// The start pose of robot `i`: `initial` moved by `i` spacings along y.
pub fn start_pose(initial: Pose2, i: usize, spacing_m: f64) -> Pose2 {
    Pose2::new(initial.x, initial.y + i as f64 * spacing_m, initial.theta)
}

/// One line per robot: waypoints reached, the worst final error against the goal (truth),
/// the time its course took.
pub fn summary_rows(watches: &[(RobotName, Watch)]) -> Vec<String> {
    let mut rows = vec![format!(
        "{:<10} {:>9} {:>12} {:>13} {:>11}",
        "robot", "reached", "worst err cm", "worst err deg", "course s"
    )];
    for (robot, watch) in watches {
        let outcome = watch.outcome();
        let points: Vec<_> = outcome.waypoints.iter().filter(|w| !w.look).collect();
        let reached = points.iter().filter(|w| w.reached).count();
        let err = |w: &&omni_planner::WaypointResult| {
            let (g, t) = (w.goal, w.truth);
            (
                (t.x - g.x).hypot(t.y - g.y) * 100.0,
                omni_mecanum::wrap_angle(t.theta - g.theta).to_degrees().abs(),
            )
        };
        let worst =
            points.iter().map(err).fold((0.0_f64, 0.0_f64), |a, e| (a.0.max(e.0), a.1.max(e.1)));
        let end = points.iter().filter_map(|w| w.finished_s).fold(0.0_f64, f64::max);
        let start = points.first().map_or(0.0, |w| w.issued_s);
        let done = if watch.done() { "" } else { "  not finished" };
        rows.push(format!(
            "{:<10} {:>9} {:>12.2} {:>13.2} {:>11.1}{done}",
            robot.as_str(),
            format!("{reached}/{}", points.len()),
            worst.0,
            worst.1,
            end - start
        ));
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::configs;

    #[test]
    fn every_robot_gets_its_own_nodes_and_the_router_is_shared() {
        let template: LaunchFile =
            omni_mecanum::config::parse("sim.toml", super::super::SIM_LAUNCH).unwrap();
        let robots = names(&RobotName::default(), 3).unwrap();
        let file = expand(&template, &robots, |i, name| match name {
            "planner" => vec![("--course".into(), format!("c{i}.toml"))],
            _ => vec![],
        });
        let names: Vec<&str> = file.processes.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names[0], "router");
        assert_eq!(names.iter().filter(|n| n.starts_with("simulator-")).count(), 3);
        assert_eq!(file.processes.len(), 1 + 3 * 4);
        let planner = file.processes.iter().find(|p| p.name == "planner-robot2").unwrap();
        assert!(planner.args.windows(2).any(|w| w == ["--robot", "robot2"]), "{:?}", planner.args);
        assert!(
            planner.args.windows(2).any(|w| w == ["--course", "c1.toml"]),
            "{:?}",
            planner.args
        );
        // The launcher waits for each robot's own nodes.
        let alive = file.node_names();
        assert_eq!(alive.len(), 3);
        assert_eq!(alive["robot3"], ["simulator", "estimator", "controller", "planner"]);
    }

    #[test]
    fn courses_are_shifted_apart_by_their_extent_and_a_metre() {
        let course = configs::course(None).unwrap();
        // The seed's course spans y 0 .. 2 m.
        assert!((spacing_m(&course) - 3.0).abs() < 1e-9);
        let second = shifted(&course, 3.0);
        for (a, b) in course.waypoints.iter().zip(&second.waypoints) {
            assert!((b.pose.y - a.pose.y - 3.0).abs() < 1e-12);
            assert_eq!((a.pose.x, a.pose.theta), (b.pose.x, b.pose.theta));
        }
        let toml = toml::to_string(&second).unwrap();
        let back: Course = omni_mecanum::config::parse("shifted.toml", &toml).unwrap();
        assert_eq!(back, second);
        assert_eq!(start_pose(Pose2::default(), 2, 3.0), Pose2::new(0.0, 6.0, 0.0));
    }
}
