//! `omni-planner`: the course of waypoints, issued to the controller one goal at a time.
//!
//! The core is [`Planner`]: a pure state machine (no I/O, no clock). It is told the time and the
//! controller's [`GoalStatus`], and answers with the goal to pursue now. It advances when the
//! controller reports `Reached`, holds the reached goal through the course's dwell (the seed stops
//! 1 s at each waypoint), loops the course (`loops`: 1 once, 0 forever, as the seed's
//! `while not rospy.is_shutdown()`), and reports the course done once the last waypoint of the last
//! loop is reached (no dwell follows the very last waypoint: nothing comes after it). A course's
//! `settle_s` (closing the loop with landmarks) holds every waypoint, the last one included, that
//! long after it is first reached, and until the controller reports it reached again if a
//! landmark correction sent it back. With `settle_sigma` the settle lasts until the estimate
//! is that sure of the pose (fed to [`Planner::on_pose`]), or stops getting surer (nothing in
//! view corrects it), or `settle_max_s` is up.
//!
//! A waypoint with a `look_theta` (closing the loop where the camera sees no landmark from the
//! waypoint's own heading) is visited in two goals: first its position facing `look_theta`
//! (toward a landmark), held like any waypoint until the estimate is sure, then the waypoint
//! itself, which only turns. The planner and [`CourseTracker`] both number the goals this way.
//!
//! A course file (`configs/courses/*.toml`) is a [`Course`], loaded with
//! [`omni_mecanum::config::load`] so every error names the file, the key and the line.
//!
//! [`CourseTracker`] follows the same ids from the outside and scores each waypoint visit.

pub mod shell;
pub mod tracker;

pub use tracker::{CourseTracker, Progress, WaypointResult};

use std::fmt;

use omni_mecanum::config::{Invalid, Validate};
use omni_protocol::{Goal, GoalState, GoalStatus, Header, Pose2, Tolerance};
use serde::de::value::{MapAccessDeserializer, SeqAccessDeserializer};
use serde::de::{MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Dwell comparisons allow this much float round-off, seconds (a 1 s dwell on a 0.05 s clock
/// must end after 20 ticks, not 21).
const TIME_EPSILON_S: f64 = 1e-9;

/// How close counts as arrived, as a course file writes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToleranceSpec {
    /// On each of |dx| and |dy| (the seed's arrival test), metres.
    pub xy_m: f64,
    /// On |dtheta|, radians.
    pub theta_rad: f64,
}

impl ToleranceSpec {
    /// The seed's arrival test: |dx| < 0.2 m, |dy| < 0.2 m, |dtheta| < 0.3 rad.
    pub const SEED: ToleranceSpec = ToleranceSpec { xy_m: 0.2, theta_rad: 0.3 };

    fn validate(&self, key: &str) -> Result<(), Invalid> {
        for (name, v) in [("xy_m", self.xy_m), ("theta_rad", self.theta_rad)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Invalid::new(
                    format!("{key}.{name}"),
                    format!("must be a positive number, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

impl Default for ToleranceSpec {
    fn default() -> Self {
        Self::SEED
    }
}

impl From<ToleranceSpec> for Tolerance {
    fn from(t: ToleranceSpec) -> Self {
        Tolerance { xy_m: t.xy_m, theta_rad: t.theta_rad }
    }
}

/// One waypoint. In a course file either `[x, y, theta]` or
/// `{ pose = [x, y, theta], tolerance = { xy_m = .., theta_rad = .. } }`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// World frame, before the course's `scale`: metres, metres, radians.
    pub pose: Pose2,
    /// Overrides the course's tolerance for this waypoint.
    pub tolerance: Option<ToleranceSpec>,
    /// Look first: reach the waypoint's position facing this heading (radians, world frame:
    /// toward a landmark the camera cannot see from `pose.theta`), settle there, then turn to
    /// `pose.theta`.
    pub look_theta: Option<f64>,
    /// Overrides the course's `settle_s` for this waypoint, seconds (not for its look).
    pub settle_s: Option<f64>,
}

impl Waypoint {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { pose: Pose2::new(x, y, theta), tolerance: None, look_theta: None, settle_s: None }
    }
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct DetailedWaypoint {
    pose: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    tolerance: Option<ToleranceSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    look_theta: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    settle_s: Option<f64>,
}

impl<'de> Deserialize<'de> for Waypoint {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct WaypointVisitor;
        impl<'de> Visitor<'de> for WaypointVisitor {
            type Value = Waypoint;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a waypoint [x, y, theta] or { pose = [x, y, theta], tolerance = {..}, \
                     look_theta = .., settle_s = .. }",
                )
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Waypoint, A::Error> {
                let [x, y, theta] = <[f64; 3]>::deserialize(SeqAccessDeserializer::new(seq))?;
                Ok(Waypoint::new(x, y, theta))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Waypoint, A::Error> {
                let w = DetailedWaypoint::deserialize(MapAccessDeserializer::new(map))?;
                let [x, y, theta] = w.pose;
                Ok(Waypoint {
                    pose: Pose2::new(x, y, theta),
                    tolerance: w.tolerance,
                    look_theta: w.look_theta,
                    settle_s: w.settle_s,
                })
            }
        }
        d.deserialize_any(WaypointVisitor)
    }
}

impl Serialize for Waypoint {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let pose = [self.pose.x, self.pose.y, self.pose.theta];
        let (tolerance, look_theta, settle_s) = (self.tolerance, self.look_theta, self.settle_s);
        if tolerance.is_none() && look_theta.is_none() && settle_s.is_none() {
            pose.serialize(s)
        } else {
            DetailedWaypoint { pose, tolerance, look_theta, settle_s }.serialize(s)
        }
    }
}

/// A course file: the waypoints and how to run them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Course {
    /// Visited in order; at least one.
    pub waypoints: Vec<Waypoint>,
    /// Multiplies every waypoint's x and y (the seed's `k = 0.8`); headings are kept.
    #[serde(default = "one")]
    pub scale: f64,
    /// Stop this long at each waypoint once reached (the seed: 1 s), seconds.
    #[serde(default)]
    pub dwell_s: f64,
    /// Hold every waypoint, the last one included, this long after the controller first
    /// reports it reached, seconds: time for the landmarks to correct the estimate at the stop,
    /// and for the controller to drive back to the goal if the correction moved it off (the
    /// controller's `reacquire`). The waypoint is left at the first `Reached` after that. 0: the
    /// first `Reached` counts (the seed).
    #[serde(default)]
    pub settle_s: f64,
    /// Closing the loop: after `settle_s`, hold on until the estimate is this sure of the pose
    /// (its covariance's standard deviations), so that the stop ends on a converged estimate
    /// whatever the detections' latency and rate. A waypoint is left earlier if the estimate
    /// has not got surer since the arrival (no landmark in view: waiting would not help), and
    /// at `settle_max_s` in any case. Unset: `settle_s` alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settle_sigma: Option<SettleSigma>,
    /// The longest a `settle_sigma` holds a waypoint after its first arrival, seconds.
    #[serde(default = "default_settle_max_s")]
    pub settle_max_s: f64,
    /// Run the course this many times: 1 once, 0 forever.
    #[serde(default = "one_u32")]
    pub loops: u32,
    /// For every waypoint without its own. Default: the seed's arrival test (0.2 m, 0.3 rad).
    /// The controller may stop tighter than this: the tighter of the two wins.
    #[serde(default)]
    pub tolerance: ToleranceSpec,
}

fn one() -> f64 {
    1.0
}

fn default_settle_max_s() -> f64 {
    10.0
}

/// How sure the estimate must be before a settle ends (a course's `settle_sigma`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SettleSigma {
    /// The position's standard deviation along the covariance's longer axis, metres.
    pub xy_m: f64,
    /// The heading's standard deviation, radians.
    pub theta_rad: f64,
}

impl SettleSigma {
    /// (position along the longer axis, heading) standard deviations of a pose covariance
    /// (the upper triangle xx, xy, xtheta, yy, ytheta, thetatheta): metres, radians.
    pub fn of(covariance: &[f64; 6]) -> (f64, f64) {
        let [xx, xy, _, yy, _, tt] = *covariance;
        let half_gap = ((xx - yy) * 0.5).hypot(xy);
        let larger = (xx + yy) * 0.5 + half_gap;
        (larger.max(0.0).sqrt(), tt.max(0.0).sqrt())
    }
}

fn one_u32() -> u32 {
    1
}

impl Validate for Course {
    fn validate(&self) -> Result<(), Invalid> {
        if self.waypoints.is_empty() {
            return Err(Invalid::new("waypoints", "the course has no waypoints"));
        }
        for (i, w) in self.waypoints.iter().enumerate() {
            let key = format!("waypoints.{i}");
            for (name, v) in [("x", w.pose.x), ("y", w.pose.y), ("theta", w.pose.theta)] {
                if !v.is_finite() {
                    return Err(Invalid::new(
                        key,
                        format!("{name} must be a finite number, got {v}"),
                    ));
                }
            }
            if let Some(t) = w.tolerance {
                t.validate(&format!("{key}.tolerance"))?;
            }
            if let Some(look) = w.look_theta
                && !look.is_finite()
            {
                return Err(Invalid::new(
                    format!("{key}.look_theta"),
                    format!("must be a finite number (radians), got {look}"),
                ));
            }
            if let Some(v) = w.settle_s {
                let most = if self.settle_sigma.is_some() { self.settle_max_s } else { f64::MAX };
                if !(v.is_finite() && (0.0..=most).contains(&v)) {
                    return Err(Invalid::new(
                        format!("{key}.settle_s"),
                        format!("must be a number from 0 to settle_max_s ({most}), got {v}"),
                    ));
                }
            }
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(Invalid::new(
                "scale",
                format!("must be a positive number, got {}", self.scale),
            ));
        }
        for (key, v) in [("dwell_s", self.dwell_s), ("settle_s", self.settle_s)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Invalid::new(key, format!("must be a number >= 0, got {v}")));
            }
        }
        if let Some(sigma) = self.settle_sigma {
            ToleranceSpec { xy_m: sigma.xy_m, theta_rad: sigma.theta_rad }
                .validate("settle_sigma")?;
        }
        // Without settle_sigma it is never read, so a course's settle_s alone can be anything.
        let floor_s = if self.settle_sigma.is_some() { self.settle_s } else { 0.0 };
        if !(self.settle_max_s.is_finite() && self.settle_max_s >= floor_s) {
            return Err(Invalid::new(
                "settle_max_s",
                format!(
                    "must be a number >= settle_s ({}), got {}",
                    self.settle_s, self.settle_max_s
                ),
            ));
        }
        self.tolerance.validate("tolerance")
    }
}

/// One goal of a course's run: a waypoint, or the look before it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stop {
    /// Scaled; a look's heading is its `look_theta`.
    pub pose: Pose2,
    pub tolerance: Tolerance,
    /// The waypoint's position in the course, 0-based.
    pub waypoint: usize,
    /// The look before the waypoint (see [`Waypoint::look_theta`]).
    pub look: bool,
    /// Its own settle (a waypoint's `settle_s`), seconds; `None`: the course's.
    pub settle_s: Option<f64>,
}

impl Course {
    /// Every goal of one loop in order: each waypoint, after its look if it has one.
    pub fn stops(&self) -> Vec<Stop> {
        let mut stops = Vec::with_capacity(self.waypoints.len());
        for (waypoint, (w, (pose, tolerance))) in
            self.waypoints.iter().zip(self.goals()).enumerate()
        {
            if let Some(look_theta) = w.look_theta {
                let pose = Pose2::new(pose.x, pose.y, look_theta);
                stops.push(Stop { pose, tolerance, waypoint, look: true, settle_s: None });
            }
            stops.push(Stop { pose, tolerance, waypoint, look: false, settle_s: w.settle_s });
        }
        stops
    }

    /// The waypoints in order: poses scaled, tolerances resolved.
    pub fn goals(&self) -> Vec<(Pose2, Tolerance)> {
        self.waypoints
            .iter()
            .map(|w| {
                let pose = Pose2::new(w.pose.x * self.scale, w.pose.y * self.scale, w.pose.theta);
                (pose, w.tolerance.unwrap_or(self.tolerance).into())
            })
            .collect()
    }
}

/// What the planner wants now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerOutput {
    /// The goal to pursue: the reached goal while dwelling, the last one once done, `None` only
    /// for a course without waypoints (which validation refuses).
    pub goal: Option<Goal>,
    /// `goal` differs from the previous step's: publish it now.
    pub changed: bool,
    /// The last waypoint of the last loop was reached.
    pub done: bool,
    /// Position of `goal`'s waypoint in the course, 0-based.
    pub index: usize,
    /// `goal` is the look before that waypoint.
    pub look: bool,
    /// Waypoints in the course.
    pub count: usize,
    /// Loops completed before this one (0 in the first).
    pub loop_index: u32,
    /// On the step that leaves a reached goal (or ends the course with it): which, and why.
    pub left: Option<Left>,
}

/// A reached goal the planner moved on from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Left {
    /// Its waypoint's position in the course, 0-based.
    pub index: usize,
    /// It was the look before the waypoint.
    pub look: bool,
    /// How long it was held after its first arrival, seconds.
    pub held_s: f64,
    pub end: SettleEnd,
}

/// What ended the hold of a reached goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SettleEnd {
    /// Its dwell or `settle_s` (the course has no `settle_sigma`), or no hold at all.
    Time,
    /// The estimate was this sure (see [`SettleSigma::of`]): metres, radians.
    Sure { xy_m: f64, theta_rad: f64 },
    /// The estimate had got no surer since the arrival (no landmark corrected it).
    NoSurer,
    /// `settle_max_s` ran out first.
    MaxTime,
}

impl fmt::Display for SettleEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SettleEnd::Time => f.write_str("its dwell or settle time"),
            SettleEnd::Sure { xy_m, theta_rad } => write!(
                f,
                "the estimate sure to {:.1} mm / {:.2} deg",
                xy_m * 1e3,
                theta_rad.to_degrees()
            ),
            SettleEnd::NoSurer => f.write_str("the estimate no surer than at the arrival"),
            SettleEnd::MaxTime => f.write_str("settle_max_s"),
        }
    }
}

/// The planner core.
#[derive(Debug, Clone)]
pub struct Planner {
    goals: Vec<(Pose2, Tolerance)>,
    /// One loop's goals (the waypoints and their looks); `index` counts in these.
    stops: Vec<Stop>,
    dwell_s: f64,
    settle_s: f64,
    settle_sigma: Option<SettleSigma>,
    settle_max_s: f64,
    loops: u32,
    index: usize,
    loop_index: u32,
    /// Ids start at 1 (a status with id 0 means the controller has no goal) and count up
    /// across loops and retries, so a re-sent goal is recognised and a new visit is not.
    next_id: u32,
    active: Option<Goal>,
    /// When the active goal was first reached.
    reached_at_s: Option<f64>,
    /// The controller's newest report on the active goal since then is `Reached` (not driving
    /// back to it).
    holding: bool,
    /// The newest estimate's standard deviations (see [`SettleSigma::of`]), and theirs when
    /// the active goal was first reached.
    sigma: Option<(f64, f64)>,
    sigma_at_reach: Option<(f64, f64)>,
    retry: bool,
    done: bool,
}

impl Planner {
    /// A planner for a validated course (see [`Course::validate`]). An empty course is done at
    /// once.
    pub fn new(course: &Course) -> Self {
        let goals = course.goals();
        Self {
            done: goals.is_empty(),
            goals,
            stops: course.stops(),
            dwell_s: course.dwell_s,
            settle_s: course.settle_s,
            settle_sigma: course.settle_sigma,
            settle_max_s: course.settle_max_s,
            loops: course.loops,
            index: 0,
            loop_index: 0,
            next_id: 1,
            active: None,
            reached_at_s: None,
            holding: false,
            sigma: None,
            sigma_at_reach: None,
            retry: false,
        }
    }

    /// The course's waypoints, scaled, in order (without their looks).
    pub fn goals(&self) -> &[(Pose2, Tolerance)] {
        &self.goals
    }

    /// The goal being pursued (or dwelt at).
    pub fn active(&self) -> Option<&Goal> {
        self.active.as_ref()
    }

    pub fn is_done(&self) -> bool {
        self.done
    }

    /// How many goals the whole run issues (retries aside), `None` for a course that loops
    /// forever.
    pub fn total_goals(&self) -> Option<u64> {
        (self.loops != 0).then(|| self.stops.len() as u64 * u64::from(self.loops))
    }

    /// The controller's report, received at `now_s`. Reports on other goals (stale, or re-sent
    /// after the planner moved on) are ignored.
    ///
    /// `Reached` starts the dwell and the settle (or ends the course on its last goal, without
    /// a settle). `Active` again after it (the controller drives back to the goal) holds the
    /// goal past their end until the next `Reached`: the time counts from the first, so a
    /// robot that keeps correcting still moves on. `Aborted` (an e-stop hit while driving)
    /// makes the planner re-issue the same waypoint under a new id, so the course resumes once
    /// the e-stop is released; the controller holds it while the e-stop is engaged.
    pub fn on_status(&mut self, status: &GoalStatus, now_s: f64) {
        let Some(goal) = self.active else { return };
        if status.id != goal.id || self.done {
            return;
        }
        match status.state {
            GoalState::Reached if self.reached_at_s.is_none() => {
                self.reached_at_s = Some(now_s);
                self.sigma_at_reach = self.sigma;
                self.holding = true;
                if goal.last
                    && self.stop_settle_s() <= TIME_EPSILON_S
                    && self.settle_sigma.is_none()
                {
                    self.done = true;
                }
            }
            GoalState::Reached => self.holding = true,
            // Driving back to the goal: the planner waits for it to be reached again.
            GoalState::Active if self.reached_at_s.is_some() => self.holding = false,
            GoalState::Aborted if self.reached_at_s.is_none() => self.retry = true,
            _ => {}
        }
    }

    /// The estimator's newest pose covariance (`PoseEstimate::covariance`): what a course's
    /// `settle_sigma` waits on. All zeros (ground truth) is as sure as can be.
    pub fn on_pose(&mut self, covariance: &[f64; 6]) {
        self.sigma = Some(SettleSigma::of(covariance));
    }

    /// The goal to pursue at `now_s`.
    pub fn step(&mut self, now_s: f64) -> PlannerOutput {
        let mut changed = false;
        let mut left = None;
        if !self.done {
            if self.active.is_none() || std::mem::take(&mut self.retry) {
                self.issue();
                changed = true;
            } else if let Some(t) = self.reached_at_s
                && self.holding
            {
                let last = self.active.is_some_and(|g| g.last);
                let look = self.stops[self.index].look;
                // The seed's dwell follows every waypoint but the last; a settle every one, and
                // every look (the waypoint's own stop follows it).
                let settle_s = self.stop_settle_s();
                let hold_s = if last || look { settle_s } else { self.dwell_s.max(settle_s) };
                let held_s = now_s - t;
                if let Some(end) = self.settle_end(held_s, hold_s) {
                    let stop = self.stops[self.index];
                    left = Some(Left { index: stop.waypoint, look: stop.look, held_s, end });
                    if last {
                        self.done = true;
                    } else {
                        self.advance();
                        self.issue();
                        changed = true;
                    }
                }
            }
        }
        let stop = self.stops.get(self.index);
        PlannerOutput {
            goal: self.active,
            changed,
            done: self.done,
            index: stop.map_or(0, |s| s.waypoint),
            look: stop.is_some_and(|s| s.look),
            count: self.goals.len(),
            loop_index: self.loop_index,
            left,
        }
    }

    /// Whether a goal reached `held_s` ago, to be held at least `hold_s`, may go, and why.
    fn settle_end(&self, held_s: f64, hold_s: f64) -> Option<SettleEnd> {
        if held_s < hold_s - TIME_EPSILON_S {
            return None;
        }
        let Some(want) = self.settle_sigma else { return Some(SettleEnd::Time) };
        match (self.sigma, self.sigma_at_reach) {
            (Some((xy_m, theta_rad)), _) if xy_m <= want.xy_m && theta_rad <= want.theta_rad => {
                Some(SettleEnd::Sure { xy_m, theta_rad })
            }
            // No surer than at the arrival: nothing in view corrects the estimate (dead
            // reckoning, or no landmark from here), so holding on would only cost time.
            (Some(now), Some(then)) if now.0 >= then.0 && now.1 >= then.1 => {
                Some(SettleEnd::NoSurer)
            }
            // Getting surer, or no estimate heard: only settle_max_s ends it.
            _ => (held_s >= self.settle_max_s - TIME_EPSILON_S).then_some(SettleEnd::MaxTime),
        }
    }

    /// The settle of the goal being pursued: its waypoint's own, or the course's.
    fn stop_settle_s(&self) -> f64 {
        self.stops.get(self.index).and_then(|s| s.settle_s).unwrap_or(self.settle_s)
    }

    fn advance(&mut self) {
        self.index += 1;
        if self.index == self.stops.len() {
            self.index = 0;
            self.loop_index = self.loop_index.wrapping_add(1);
        }
    }

    fn issue(&mut self) {
        let Some(&Stop { pose, tolerance, .. }) = self.stops.get(self.index) else { return };
        let last = self.loops != 0
            && self.loop_index.wrapping_add(1) == self.loops
            && self.index + 1 == self.stops.len();
        self.active =
            Some(Goal { header: Header::default(), id: self.next_id, pose, tolerance, last });
        self.next_id = match self.next_id.wrapping_add(1) {
            0 => 1,
            id => id,
        };
        self.reached_at_s = None;
        self.sigma_at_reach = None;
        self.holding = false;
    }
}
