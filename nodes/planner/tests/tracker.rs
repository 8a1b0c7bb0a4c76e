//! The course tracker on a mock clock: waypoints known by id across loops and retries, late,
//! repeated and unknown statuses, and agreement with the planner that issues the ids.

mod support;

use omni_mecanum::config::parse;
use omni_planner::{Course, CourseTracker, Planner, Progress};
use omni_protocol::{Goal, GoalState, Header, Hold, Pose2, Tolerance};
use support::status;

fn course(text: &str) -> Course {
    parse("course.toml", text).unwrap()
}

/// Three waypoints; one of them twice at the same pose, so a pose cannot tell them apart.
fn three(loops: u32) -> Course {
    course(&format!("waypoints = [[1, 0, 0], [2, 0, 0], [1, 0, 0]]\nloops = {loops}\n"))
}

fn goal(id: u32) -> Goal {
    Goal {
        header: Header::default(),
        id,
        pose: Pose2::new(f64::from(id), 0.0, 0.0),
        tolerance: Tolerance { xy_m: 0.2, theta_rad: 0.3 },
        last: false,
    }
}

fn places(t: &CourseTracker) -> Vec<(usize, u32)> {
    t.results().iter().map(|v| (v.index, v.loop_index)).collect()
}

#[test]
fn ids_across_loops_are_the_waypoints_in_turn() {
    let mut t = CourseTracker::new(&three(2));
    assert_eq!(t.waypoint_count(), 3);
    for id in 1..=6 {
        let now = f64::from(id);
        assert!(t.on_goal(&goal(id), now));
        assert!(!t.is_done());
        assert_eq!(t.on_status(&status(id, GoalState::Active), now + 0.1), None);
        match t.on_status(&status(id, GoalState::Reached), now + 0.5) {
            Some(Progress::Reached(v)) => {
                assert_eq!(
                    (v.goal_id, v.steps, v.issued_s, v.finished_s),
                    (id, 1, now, Some(now + 0.5))
                );
            }
            other => panic!("goal {id}: {other:?}"),
        }
    }
    assert_eq!(places(&t), [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1)]);
    assert!(t.is_done());
    assert_eq!(t.reached(), 6);
    assert_eq!(t.statuses(), 12);
}

#[test]
fn a_goal_after_an_abort_is_the_same_waypoint_again() {
    let mut t = CourseTracker::new(&three(1));
    t.on_goal(&goal(1), 0.0);
    t.on_status(&status(1, GoalState::Active), 0.1);
    let aborted = t.on_status(&status(1, GoalState::Aborted), 0.2);
    assert!(matches!(aborted, Some(Progress::Aborted(v)) if v.goal_id == 1 && !v.reached));
    // The controller holds an aborted goal and keeps saying so.
    assert_eq!(t.on_status(&status(1, GoalState::Aborted), 0.25), None);
    t.on_goal(&goal(2), 0.3);
    t.on_status(&status(2, GoalState::Reached), 0.4);
    t.on_goal(&goal(3), 0.5);
    assert_eq!(places(&t), [(0, 0), (0, 0), (1, 0)]);
    let first = t.results()[0];
    assert!(first.aborted && !first.reached && first.is_finished());
    assert_eq!(first.finished_s, Some(0.2));
    assert_eq!(t.reached(), 1);
    assert_eq!(t.active().unwrap().goal_id, 3);
}

#[test]
fn a_late_reached_moves_the_goals_after_it_on() {
    let mut t = CourseTracker::new(&three(1));
    t.on_goal(&goal(1), 0.0);
    // Goal 2 is seen before the status that made the planner issue it.
    t.on_goal(&goal(2), 1.0);
    t.on_status(&status(2, GoalState::Active), 1.1);
    assert_eq!(places(&t), [(0, 0), (0, 0)], "not known yet: the same waypoint");
    assert!(matches!(t.on_status(&status(1, GoalState::Reached), 1.2), Some(Progress::Reached(_))));
    assert_eq!(places(&t), [(0, 0), (1, 0)]);
    // Repeated reports change nothing; a report after the outcome does not undo it.
    assert_eq!(t.on_status(&status(1, GoalState::Reached), 1.3), None);
    assert_eq!(t.on_status(&status(1, GoalState::Aborted), 1.4), None);
    assert_eq!(t.on_status(&status(1, GoalState::Active), 1.5), None);
    let first = t.results()[0];
    assert!(first.reached && !first.aborted);
    assert_eq!((first.steps, first.finished_s), (0, Some(1.2)));
    assert_eq!(t.reached(), 1);
    assert_eq!(t.results()[1].steps, 1);
}

#[test]
fn resent_stale_and_unknown_ids_change_nothing() {
    let mut t = CourseTracker::new(&three(1));
    assert_eq!(t.on_status(&status(7, GoalState::Reached), 0.0), None, "before any goal");
    assert!(t.on_goal(&goal(5), 0.0));
    assert!(!t.on_goal(&goal(5), 0.5), "the planner re-sends its goal at 2 Hz");
    assert!(!t.on_goal(&goal(4), 0.6), "older than the newest");
    assert!(!t.on_goal(&goal(0), 0.7));
    assert_eq!(t.on_status(&status(9, GoalState::Reached), 0.8), None);
    // Id 0: the controller has no goal yet; counted as a step, not as unknown.
    assert_eq!(t.on_status(&status(0, GoalState::Active), 0.9), None);
    assert_eq!((t.unknown_statuses(), t.statuses()), (2, 3));
    assert_eq!(t.results().len(), 1);
    assert_eq!(t.reached(), 0);
    assert_eq!(t.results()[0].issued_s, 0.0);
}

#[test]
fn steps_count_driving_and_poses_score_the_arrival() {
    let mut t = CourseTracker::new(&three(1));
    t.on_estimate(Pose2::new(0.1, 0.0, 0.0));
    t.on_goal(&goal(1), 0.0);
    assert_eq!(t.results()[0].estimate, Pose2::new(0.1, 0.0, 0.0), "the pose when issued");
    let mut held = status(1, GoalState::Active);
    held.hold = Some(Hold::StalePose);
    t.on_status(&held, 0.05);
    for k in 1..=3 {
        t.on_estimate(Pose2::new(0.3 * f64::from(k), 0.0, 0.0));
        t.on_truth(Pose2::new(0.31 * f64::from(k), 0.0, 0.0));
        t.on_status(&status(1, GoalState::Active), 0.05 * f64::from(k));
    }
    t.on_estimate(Pose2::new(1.0, 0.0, 0.0));
    t.on_truth(Pose2::new(1.01, 0.0, 0.0));
    t.on_status(&status(1, GoalState::Reached), 0.2);
    t.on_estimate(Pose2::new(5.0, 0.0, 0.0));
    t.on_status(&status(1, GoalState::Reached), 0.25);
    let v = t.results()[0];
    assert_eq!(v.steps, 3, "a held step is not a step toward the goal");
    assert_eq!((v.estimate, v.truth), (Pose2::new(1.0, 0.0, 0.0), Pose2::new(1.01, 0.0, 0.0)));
}

#[test]
fn a_course_that_loops_forever_is_never_done() {
    let mut t = CourseTracker::new(&three(0));
    for id in 1..=30 {
        t.on_goal(&goal(id), 0.0);
        t.on_status(&status(id, GoalState::Reached), 0.0);
    }
    assert!(!t.is_done());
    assert_eq!(t.results()[29].loop_index, 9);
}

/// The planner and the tracker, on one mock clock: the goal after every second one is aborted
/// once; the tracker places every goal where the planner says it is.
#[test]
fn the_tracker_agrees_with_the_planner() {
    let c = course("waypoints = [[1, 0, 0], [1, 0, 0], [2, 0, 0]]\nloops = 2\ndwell_s = 0.1\n");
    let mut planner = Planner::new(&c);
    let mut tracker = CourseTracker::new(&c);
    let mut expected = Vec::new();
    let mut aborted_once = std::collections::HashSet::new();
    let mut tick = 0u32;
    loop {
        let now = f64::from(tick) * 0.05;
        let out = planner.step(now);
        if out.done {
            break;
        }
        let g = out.goal.unwrap();
        if out.changed {
            assert!(tracker.on_goal(&g, now));
            expected.push((out.index, out.loop_index));
        }
        let visit = expected.len();
        let state = if visit % 2 == 0 && aborted_once.insert(visit) {
            GoalState::Aborted
        } else if tick % 3 == 2 {
            GoalState::Reached
        } else {
            GoalState::Active
        };
        let s = status(g.id, state);
        tracker.on_status(&s, now);
        planner.on_status(&s, now);
        tick += 1;
        assert!(tick < 10_000);
    }
    assert_eq!(places(&tracker), expected);
    assert!(tracker.results().iter().any(|v| v.aborted));
    assert!(tracker.is_done());
}

#[test]
fn a_visit_scores_where_the_robot_first_arrived_and_where_it_settled() {
    let mut t = CourseTracker::new(&three(1));
    t.on_goal(&goal(1), 0.0);
    t.on_estimate(Pose2::new(0.99, 0.0, 0.0));
    t.on_truth(Pose2::new(0.97, 0.0, 0.0));
    t.on_status(&status(1, GoalState::Reached), 1.0);
    // A landmark correction: the controller drives back and reaches the goal again.
    t.on_estimate(Pose2::new(0.97, 0.0, 0.0));
    t.on_status(&status(1, GoalState::Active), 1.2);
    t.on_estimate(Pose2::new(0.995, 0.0, 0.0));
    t.on_truth(Pose2::new(0.998, 0.0, 0.0));
    t.on_status(&status(1, GoalState::Reached), 1.5);
    let v = t.results()[0];
    assert_eq!((v.estimate, v.truth), (Pose2::new(0.99, 0.0, 0.0), Pose2::new(0.97, 0.0, 0.0)));
    assert_eq!(v.settled_truth, Pose2::new(0.998, 0.0, 0.0));
    assert_eq!(v.settled_estimate, Pose2::new(0.995, 0.0, 0.0));
    assert_eq!((v.steps, v.finished_s), (0, Some(1.0)), "the visit's outcome is the first report");
    // Once the next goal is out, the first visit's poses are final.
    t.on_goal(&goal(2), 1.6);
    t.on_truth(Pose2::new(1.5, 0.0, 0.0));
    t.on_status(&status(2, GoalState::Active), 1.7);
    assert_eq!(t.results()[0].settled_truth, Pose2::new(0.998, 0.0, 0.0));
}

/// A waypoint that looks first: the look is a visit of its own, marked, and the waypoint's
/// visit after it counts the look's driving steps and time; the waypoints' results leave the
/// looks out, and the next waypoint is placed after both.
#[test]
fn a_look_is_a_visit_of_its_own_and_the_waypoint_counts_its_drive() {
    let c = course("waypoints = [{ pose = [1, 0, 0], look_theta = 1.0 }, [2, 0, 0]]\n");
    let mut t = CourseTracker::new(&c);
    t.on_goal(&goal(1), 0.0);
    for _ in 0..3 {
        t.on_status(&status(1, GoalState::Active), 0.5);
    }
    t.on_status(&status(1, GoalState::Reached), 1.0);
    t.on_goal(&goal(2), 2.0);
    t.on_status(&status(2, GoalState::Active), 2.5);
    t.on_status(&status(2, GoalState::Reached), 3.0);
    t.on_goal(&goal(3), 3.0);
    assert_eq!(
        t.results().iter().map(|v| (v.index, v.look)).collect::<Vec<_>>(),
        [(0, true), (0, false), (1, false)]
    );
    let waypoint = t.results()[1];
    assert_eq!((waypoint.steps, waypoint.issued_s, waypoint.finished_s), (4, 0.0, Some(3.0)));
    t.on_status(&status(3, GoalState::Reached), 4.0);
    assert!(t.is_done());
    let results = t.into_results();
    assert_eq!(results.iter().map(|v| v.goal_id).collect::<Vec<_>>(), [2, 3]);
}
