//! [`CourseTracker`]: follows a run of a course from the outside (the goals the planner issues,
//! the statuses the controller reports, the poses) and scores each waypoint visit.
//!
//! Pure: no I/O, no clock; times are given. The lockstep simulator, `omni demo` and the
//! benchmarks all score a run with it, so they agree on what a waypoint result is.
//!
//! Which waypoint a goal stands for follows from the planner's ids ([`Planner`]): ids count up
//! by one per goal issued, across loops and retries; the goal after a reached one is the next
//! waypoint, the goal after an aborted one the same waypoint again. So the waypoint of a visit
//! is the number of visits before it that were reached, modulo the course's length; poses are
//! never compared. A visit's outcome is the first of `Reached` / `Aborted` reported for its id
//! (as the planner decides); a late report for an earlier id re-derives the waypoints after it.
//! A waypoint with a look ([`crate::Waypoint::look_theta`]) is two goals in turn, the look
//! first: [`WaypointResult::look`] marks it, and the waypoint's own visit counts the look's
//! driving steps and time as its own (it is one drive there, ending in a turn).
//!
//! [`Planner`]: crate::Planner

use omni_protocol::{Goal, GoalState, GoalStatus, Pose2};

use crate::Course;

/// One visit of one waypoint: one goal id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaypointResult {
    /// Position in the course, 0-based.
    pub index: usize,
    /// The look before the waypoint, not the waypoint (see the module docs).
    pub look: bool,
    /// Loops completed before this visit (0 in the first).
    pub loop_index: u32,
    pub goal_id: u32,
    /// The goal as issued (scaled), metres, metres, radians.
    pub goal: Pose2,
    /// Controller steps spent driving to it (status `Active` without a hold): the seed's count
    /// of `move_to` calls.
    pub steps: u64,
    pub reached: bool,
    /// Given up (an e-stop while driving); the planner re-issues the waypoint under a new id.
    pub aborted: bool,
    /// When the goal was first seen, seconds.
    pub issued_s: f64,
    /// When it was reached or aborted, seconds.
    pub finished_s: Option<f64>,
    /// The estimate when the controller reported `Reached` (or aborted, or the last report).
    pub estimate: Pose2,
    /// The true pose then (the default pose when nothing reports one).
    pub truth: Pose2,
    /// The estimate at the visit's last status: where the robot stood when the planner moved
    /// on (after the course's dwell or settle, and any drive back to the goal in it).
    pub settled_estimate: Pose2,
    /// The true pose then.
    pub settled_truth: Pose2,
}

impl WaypointResult {
    /// Reached or aborted.
    pub fn is_finished(&self) -> bool {
        self.reached || self.aborted
    }
}

/// What a status changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress {
    /// A visit was reached (reported once per visit).
    Reached(WaypointResult),
    /// A visit was aborted (reported once per visit).
    Aborted(WaypointResult),
}

/// The tracker.
#[derive(Debug, Clone)]
pub struct CourseTracker {
    /// Waypoints in the course.
    count: usize,
    /// One loop's goals: (waypoint, look), as the planner issues them.
    stops: Vec<(usize, bool)>,
    /// Goals the whole run reaches, `None` for a course that loops forever.
    total: Option<u64>,
    /// In id order.
    visits: Vec<WaypointResult>,
    reached: u64,
    estimate: Pose2,
    truth: Pose2,
    statuses: u64,
    unknown: u64,
}

impl CourseTracker {
    /// A tracker for a run of `course` watched from its first goal.
    pub fn new(course: &Course) -> Self {
        Self::with_capacity(course, 0)
    }

    /// [`CourseTracker::new`] with room for `visits` visits, so that recording them does not
    /// allocate (the lockstep simulator's ticks allocate nothing).
    pub fn with_capacity(course: &Course, visits: usize) -> Self {
        let count = course.waypoints.len();
        let stops: Vec<(usize, bool)> =
            course.stops().iter().map(|s| (s.waypoint, s.look)).collect();
        Self {
            count,
            total: (course.loops != 0).then(|| stops.len() as u64 * u64::from(course.loops)),
            stops,
            visits: Vec::with_capacity(visits),
            reached: 0,
            estimate: Pose2::default(),
            truth: Pose2::default(),
            statuses: 0,
            unknown: 0,
        }
    }

    /// Waypoints in the course.
    pub fn waypoint_count(&self) -> usize {
        self.count
    }

    /// The newest estimate, which scores the visits from now on.
    pub fn on_estimate(&mut self, pose: Pose2) {
        self.estimate = pose;
    }

    /// The newest true pose (simulation only).
    pub fn on_truth(&mut self, pose: Pose2) {
        self.truth = pose;
    }

    /// A goal from the planner at `now_s`. Re-sent goals (a known id) and stale ones (older
    /// than the newest known) change nothing; returns whether this one is a new visit.
    pub fn on_goal(&mut self, goal: &Goal, now_s: f64) -> bool {
        if goal.id == 0 || self.visits.last().is_some_and(|v| v.goal_id >= goal.id) {
            return false;
        }
        let (index, look, loop_index) = self.place(self.reached);
        // The drive there began with the look before it.
        let (steps, issued_s) = match self.visits.last() {
            Some(v) if v.look && !look && v.index == index && v.loop_index == loop_index => {
                (v.steps, v.issued_s)
            }
            _ => (0, now_s),
        };
        self.visits.push(WaypointResult {
            index,
            look,
            loop_index,
            goal_id: goal.id,
            goal: goal.pose,
            steps,
            reached: false,
            aborted: false,
            issued_s,
            finished_s: None,
            estimate: self.estimate,
            truth: self.truth,
            settled_estimate: self.estimate,
            settled_truth: self.truth,
        });
        true
    }

    /// A controller status at `now_s`. A status for no goal (id 0) or for a goal never seen is
    /// counted and otherwise ignored; a repeated `Reached` / `Aborted` changes nothing.
    pub fn on_status(&mut self, status: &GoalStatus, now_s: f64) -> Option<Progress> {
        self.statuses += 1;
        if status.id == 0 {
            return None;
        }
        let Some(i) = self.find(status.id) else {
            self.unknown += 1;
            return None;
        };
        let (estimate, truth) = (self.estimate, self.truth);
        let visit = &mut self.visits[i];
        visit.settled_estimate = estimate;
        visit.settled_truth = truth;
        if visit.is_finished() {
            return None;
        }
        visit.estimate = estimate;
        visit.truth = truth;
        match status.state {
            GoalState::Active => {
                if status.hold.is_none() {
                    visit.steps += 1;
                }
                return None;
            }
            GoalState::Reached => visit.reached = true,
            GoalState::Aborted => visit.aborted = true,
        }
        visit.finished_s = Some(now_s);
        let reached = visit.reached;
        if reached {
            self.reached += 1;
            if i + 1 < self.visits.len() {
                // A late report: the visits after it are one waypoint further on.
                self.replace_from(i + 1);
            }
        }
        let visit = self.visits[i];
        Some(if reached { Progress::Reached(visit) } else { Progress::Aborted(visit) })
    }

    /// Every visit so far, in id order, looks included.
    pub fn results(&self) -> &[WaypointResult] {
        &self.visits
    }

    /// Every visit of a waypoint so far (its looks left out), in id order.
    pub fn waypoint_results(&self) -> Vec<WaypointResult> {
        self.visits.iter().filter(|v| !v.look).copied().collect()
    }

    /// [`CourseTracker::waypoint_results`], for a finished run.
    pub fn into_results(mut self) -> Vec<WaypointResult> {
        self.visits.retain(|v| !v.look);
        self.visits
    }

    /// The visit being pursued: the newest goal.
    pub fn active(&self) -> Option<&WaypointResult> {
        self.visits.last()
    }

    /// Visits reached.
    pub fn reached(&self) -> u64 {
        self.reached
    }

    /// Every goal of the run reached (never, for a course that loops forever).
    pub fn is_done(&self) -> bool {
        self.total.is_some_and(|t| self.reached >= t)
    }

    /// Statuses received, for any id (the controller's steps).
    pub fn statuses(&self) -> u64 {
        self.statuses
    }

    /// Statuses for goals never seen.
    pub fn unknown_statuses(&self) -> u64 {
        self.unknown
    }

    /// Waypoint, whether it is the look before it, and loop of the visit after
    /// `reached_before` reached visits.
    fn place(&self, reached_before: u64) -> (usize, bool, u32) {
        let n = self.stops.len().max(1) as u64;
        let (waypoint, look) =
            self.stops.get((reached_before % n) as usize).copied().unwrap_or_default();
        (waypoint, look, (reached_before / n).min(u64::from(u32::MAX)) as u32)
    }

    fn find(&self, id: u32) -> Option<usize> {
        // Nearly always the newest visit.
        match self.visits.last() {
            Some(v) if v.goal_id == id => Some(self.visits.len() - 1),
            _ => self.visits.binary_search_by_key(&id, |v| v.goal_id).ok(),
        }
    }

    fn replace_from(&mut self, first: usize) {
        let mut reached = self.visits[..first].iter().filter(|v| v.reached).count() as u64;
        for i in first..self.visits.len() {
            (self.visits[i].index, self.visits[i].look, self.visits[i].loop_index) =
                self.place(reached);
            reached += u64::from(self.visits[i].reached);
        }
    }
}
