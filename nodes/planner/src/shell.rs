//! The planner's Zenoh shell: publishes the active goal on change and again at 2 Hz (Zenoh does
//! not replay history, so a controller started late still gets it), and advances on the
//! controller's `plan/status`. It hears the estimator's `state/pose` for a course's
//! `settle_sigma` (how sure the estimate is at a stop).

use std::time::Duration;

use anyhow::Result;
use omni_protocol::{Goal, GoalStatus, PoseEstimate};
use omni_runtime::Node;
use tracing::info;

use crate::{Course, Planner};

/// How often the active goal is re-sent for late joiners.
pub const RESEND_PERIOD: Duration = Duration::from_millis(500);

/// How the planner stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finished {
    /// The course is done (the process then exits 0, which ends a launch).
    CourseDone,
    /// A signal.
    Stopped,
}

pub async fn run(node: &Node, course: &Course) -> Result<Finished> {
    let mut planner = Planner::new(course);
    let goals = node.publisher::<Goal>().await?;
    let mut statuses = node.subscriber::<GoalStatus>().await?;
    let mut poses = node.subscriber::<PoseEstimate>().await?;
    let clock = *node.clock();
    let mut resend = tokio::time::interval(RESEND_PERIOD);
    resend.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        let resend_now = tokio::select! {
            _ = &mut shutdown => return Ok(Finished::Stopped),
            _ = resend.tick() => true,
            Some(status) = statuses.recv() => {
                planner.on_status(&status.msg, clock.at_s(status.received));
                false
            }
            Some(pose) = poses.recv() => {
                planner.on_pose(&pose.msg.covariance);
                false
            }
        };
        let out = planner.step(clock.now_s());
        if let Some(left) = out.left {
            let (n, held_s, end) = (left.index + 1, left.held_s, left.end);
            let what = if left.look { "the look before goal" } else { "goal" };
            info!("{what} {n}/{} held {held_s:.1} s after its arrival, until {end}", out.count);
        }
        if let Some(goal) = out.goal
            && (out.changed || resend_now)
        {
            if out.changed {
                info!(
                    "{} {}/{} (id {}): ({:.3}, {:.3}, {:.3})",
                    if out.look { "looking first: goal" } else { "goal" },
                    out.index + 1,
                    out.count,
                    goal.id,
                    goal.pose.x,
                    goal.pose.y,
                    goal.pose.theta
                );
            }
            goals.put(goal).await?;
        }
        if out.done {
            info!("course done");
            // One last copy so every listener sees the final goal as the active one.
            if let Some(goal) = out.goal {
                goals.put(goal).await?;
            }
            return Ok(Finished::CourseDone);
        }
    }
}
