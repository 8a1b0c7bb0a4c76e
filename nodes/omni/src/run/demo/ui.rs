//! What `omni demo` shows while the course runs: on a terminal a live status line (redrawn in
//! place) with one line per event above it; otherwise plain lines, the status every 2 s; with
//! `--json` nothing until the summary.

use std::io::{IsTerminal, Write};
use std::time::Duration;

use omni_mecanum::wrap_angle;
use omni_planner::WaypointResult;
use omni_protocol::Pose2;

/// Clears the terminal line the cursor is on.
const CLEAR_LINE: &str = "\r\x1b[2K";

/// Where the demo's progress goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Screen {
    /// A terminal: the status line is redrawn in place.
    Live,
    /// A pipe or a file: every line stays.
    Plain,
    /// `--json`: progress is not shown.
    Quiet,
}

impl Screen {
    /// Live on a terminal, plain elsewhere, quiet for `--json`.
    pub fn for_stdout(json: bool) -> Screen {
        match (json, std::io::stdout().is_terminal()) {
            (true, _) => Screen::Quiet,
            (false, true) => Screen::Live,
            (false, false) => Screen::Plain,
        }
    }

    /// How often the status line is shown.
    pub fn refresh(self) -> Duration {
        Duration::from_millis(if self == Screen::Live { 100 } else { 2000 })
    }

    /// An event line: stays on screen (above the live status line).
    pub fn line(self, text: &str) {
        match self {
            Screen::Live => println!("{CLEAR_LINE}{text}"),
            Screen::Plain => println!("{text}"),
            Screen::Quiet => {}
        }
    }

    /// The status line: redrawn in place on a terminal.
    pub fn status(self, text: &str) {
        match self {
            Screen::Live => print!("{CLEAR_LINE}{text}"),
            Screen::Plain => println!("{text}"),
            Screen::Quiet => return,
        }
        let _ = std::io::stdout().flush();
    }

    /// Leaves the terminal line empty for what follows.
    pub fn clear(self) {
        if self == Screen::Live {
            print!("{CLEAR_LINE}");
            let _ = std::io::stdout().flush();
        }
    }
}

/// `waypoint 2/6 reached at  12.34 s: goal (..)  estimate (..)  error 0.52 cm 0.31 deg`: the
/// error is the true pose's against the goal.
pub fn reached_line(v: &WaypointResult, count: usize, t_s: f64) -> String {
    let (goal, estimate, truth) = (v.goal, v.estimate, v.truth);
    format!(
        "waypoint {}/{count} reached at {t_s:6.2} s: goal ({:.3}, {:.3}, {:.3})  estimate ({:.3}, {:.3}, {:.3})  error {:.2} cm {:.2} deg",
        v.index + 1,
        goal.x,
        goal.y,
        goal.theta,
        estimate.x,
        estimate.y,
        estimate.theta,
        (truth.x - goal.x).hypot(truth.y - goal.y) * 100.0,
        wrap_angle(truth.theta - goal.theta).to_degrees().abs(),
    )
}

/// `waypoint 2/6  pose (..)  distance 0.123 m`, or that no goal came yet.
pub fn status_line(active: Option<&WaypointResult>, count: usize, pose: Pose2) -> String {
    match active {
        Some(v) => format!(
            "waypoint {}/{count}  pose ({:6.3}, {:6.3}, {:6.3})  distance {:.3} m",
            v.index + 1,
            pose.x,
            pose.y,
            pose.theta,
            (v.goal.x - pose.x).hypot(v.goal.y - pose.y)
        ),
        None => "waiting for the first goal".to_owned(),
    }
}

/// `first motion command 1.23 s after start`
pub fn first_motion_line(t_s: f64) -> String {
    format!("first motion command {t_s:.2} s after start")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_name_the_waypoint_and_the_error() {
        let v = WaypointResult {
            index: 1,
            look: false,
            loop_index: 0,
            goal_id: 2,
            goal: Pose2::new(1.0, 0.0, 0.0),
            steps: 10,
            reached: true,
            aborted: false,
            issued_s: 1.0,
            finished_s: Some(2.0),
            estimate: Pose2::new(0.999, 0.0, 0.0),
            truth: Pose2::new(0.99, 0.0, 0.0),
            settled_estimate: Pose2::new(0.999, 0.0, 0.0),
            settled_truth: Pose2::new(0.99, 0.0, 0.0),
        };
        let line = reached_line(&v, 6, 2.5);
        assert!(line.starts_with("waypoint 2/6 reached at   2.50 s:"), "{line}");
        assert!(line.contains("estimate (0.999, 0.000, 0.000)"), "{line}");
        assert!(line.ends_with("error 1.00 cm 0.00 deg"), "{line}");
        let status = status_line(Some(&v), 6, Pose2::new(0.5, 0.0, 0.0));
        assert!(status.starts_with("waypoint 2/6  pose") && status.ends_with("distance 0.500 m"));
        assert_eq!(status_line(None, 6, Pose2::default()), "waiting for the first goal");
        assert_eq!(first_motion_line(1.234), "first motion command 1.23 s after start");
    }
}
