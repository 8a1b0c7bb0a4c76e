//! The demo's view of the run, over Zenoh like any other tool: goals, statuses and poses go to
//! a [`CourseTracker`], poses to the trajectory, and progress to the [`Screen`].

use std::time::{Duration, Instant};

use anyhow::Result;
use omni_planner::{Course, CourseTracker, Progress};
use omni_protocol::{Goal, GoalStatus, Pose2, PoseEstimate, Topic, TwistCmd};
use omni_runtime::Node;

use super::ui::{self, Screen};
use crate::plot::TrajectorySample;
use omni_lockstep::Outcome;

/// What the demo sees of the run.
pub struct Watch {
    started: Instant,
    pub tracker: CourseTracker,
    pose: Option<Pose2>,
    truth: Option<Pose2>,
    pub samples: Vec<TrajectorySample>,
    pub first_motion_s: Option<f64>,
    /// The planner has left (its liveliness token is gone): it exits once the course is done,
    /// after the last waypoint's settle, which the tracker's last `Reached` comes before.
    planner_gone: bool,
}

impl Watch {
    /// `started`: the demo's start, the zero of every time it shows.
    pub fn new(course: &Course, started: Instant) -> Self {
        Self {
            started,
            tracker: CourseTracker::new(course),
            pose: None,
            truth: None,
            samples: Vec::new(),
            first_motion_s: None,
            planner_gone: false,
        }
    }

    fn now_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Every goal of the course was reached and the planner has finished (the last
    /// waypoint's settle included: the final pose is where the robot stands after it).
    pub fn done(&self) -> bool {
        self.tracker.is_done() && self.planner_gone
    }

    /// Watches until the course is done or `timeout` passes. `watcher` is the liveliness name
    /// declared once every subscription is up (the planner waits for it before its first goal).
    pub async fn run(
        mut self,
        node: &Node,
        watcher: &str,
        screen: Screen,
        timeout: Duration,
    ) -> Result<Watch> {
        let mut goals = node.subscriber::<Goal>().await?;
        let mut statuses = node.subscriber::<GoalStatus>().await?;
        let mut poses = node.subscriber::<PoseEstimate>().await?;
        let mut truths = node.subscriber_on::<PoseEstimate>(Topic::SimTruth).await?;
        let mut twists = node.latest::<TwistCmd>().await?;
        let planner = node
            .session()
            .liveliness()
            .declare_subscriber(node.robot().alive_key("planner")?)
            // The token as it is now first: its undeclaring later is then one zenoh knows.
            .history(true)
            .await
            .map_err(|e| anyhow::anyhow!("cannot watch the planner's liveliness: {e}"))?;
        // Listening now: let the planner start the course.
        let ready = node.robot().alive_key(watcher)?;
        let _ready = node
            .session()
            .liveliness()
            .declare_token(ready)
            .await
            .map_err(|e| anyhow::anyhow!("cannot declare liveliness: {e}"))?;
        let mut refresh = tokio::time::interval(screen.refresh());
        let deadline = tokio::time::Instant::now() + timeout;
        while !self.done() {
            tokio::select! {
                () = tokio::time::sleep_until(deadline) => break,
                Some(g) = goals.recv() => {
                    let now = self.now_s();
                    self.tracker.on_goal(&g.msg, now);
                }
                Some(s) = statuses.recv() => {
                    let now = self.now_s();
                    if let Some(Progress::Reached(v)) = self.tracker.on_status(&s.msg, now)
                        && !v.look
                    {
                        screen.line(&ui::reached_line(&v, self.tracker.waypoint_count(), now));
                    }
                }
                Some(p) = poses.recv() => {
                    self.pose = Some(p.msg.pose);
                    self.tracker.on_estimate(p.msg.pose);
                    self.samples.push(TrajectorySample {
                        t_s: self.now_s(),
                        estimate: p.msg.pose,
                        truth: self.truth,
                        covariance: Some(p.msg.covariance),
                    });
                }
                Ok(s) = planner.recv_async(), if !self.planner_gone => {
                    self.planner_gone = s.kind() == zenoh::sample::SampleKind::Delete;
                }
                Some(t) = truths.recv() => {
                    self.truth = Some(t.msg.pose);
                    self.tracker.on_truth(t.msg.pose);
                }
                Some(t) = twists.changed(), if self.first_motion_s.is_none() => {
                    if !t.msg.twist.is_zero() {
                        let s = self.now_s();
                        self.first_motion_s = Some(s);
                        screen.line(&ui::first_motion_line(s));
                    }
                }
                _ = refresh.tick(), if screen != Screen::Quiet => {
                    let pose = self.pose.unwrap_or_default();
                    let count = self.tracker.waypoint_count();
                    screen.status(&ui::status_line(self.tracker.active(), count, pose));
                }
            }
        }
        screen.clear();
        Ok(self)
    }

    /// The run in the shape `omni simulate` prints.
    pub fn outcome(&self) -> Outcome {
        Outcome {
            waypoints: self.tracker.waypoint_results(),
            final_estimate: self.pose.unwrap_or_default(),
            final_truth: self.truth.unwrap_or_default(),
            // Status reports while driving (see `Counts::Statuses`), not control ticks.
            steps: self.tracker.statuses(),
            sim_time_s: self.samples.last().map_or(0.0, |s| s.t_s),
            completed: self.done(),
            // Not known across processes: printed nowhere rather than as a made-up 0.
            refused: None,
            landmarks: Vec::new(),
            detections: None,
        }
    }
}
