//! Shaping the law's output: the seed's speed clamp and the acceleration limit, pure functions
//! of plain numbers; and the status it reports.

use omni_mecanum::wrap_angle;
use omni_protocol::{Goal, GoalState, GoalStatus, Header, Hold, Pose2, Twist2};

/// The seed's clamp: `|x| > max` -> `+-max`, `|x| < min` -> `+-min` (zero counts as negative,
/// as in the seed's `v_min if v > 0 else -v_min`; with `min = 0` nothing is raised).
pub(crate) fn seed_limit(x: f64, min: f64, max: f64) -> f64 {
    if x.abs() > max {
        if x > 0.0 { max } else { -max }
    } else if x.abs() < min {
        if x > 0.0 { min } else { -min }
    } else {
        x
    }
}

/// Moves from `from` toward `to` by at most `max_linear` (on the velocity vector) and
/// `max_angular`.
pub(crate) fn limit_change(from: Twist2, to: Twist2, max_linear: f64, max_angular: f64) -> Twist2 {
    let (dvx, dvy) = (to.vx - from.vx, to.vy - from.vy);
    let dv = dvx.hypot(dvy);
    let k = if dv > max_linear { max_linear / dv } else { 1.0 };
    let dw = (to.wz - from.wz).clamp(-max_angular, max_angular);
    Twist2::new(from.vx + dvx * k, from.vy + dvy * k, from.wz + dw)
}

/// What the status reports: distance and wrapped heading error (whatever the mode).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Errors {
    pub(crate) rho: f64,
    pub(crate) heading_error: f64,
}

impl Errors {
    pub(crate) fn new(goal: &Goal, pose: Pose2) -> Self {
        Self {
            rho: (goal.pose.x - pose.x).hypot(goal.pose.y - pose.y),
            heading_error: wrap_angle(goal.pose.theta - pose.theta),
        }
    }
}

/// A status of the goal `id`, stamped by the shell.
pub(crate) fn status(
    id: u32,
    state: GoalState,
    hold: Option<Hold>,
    distance: f64,
    heading_error: f64,
) -> GoalStatus {
    GoalStatus { header: Header::default(), id, state, hold, distance, heading_error }
}
