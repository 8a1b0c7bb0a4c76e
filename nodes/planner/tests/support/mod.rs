//! What the planner's tests share: controller statuses as the controller would send them.

use omni_protocol::{GoalState, GoalStatus, Header};

/// The controller's report on goal `id`, driving freely (no hold).
pub fn status(id: u32, state: GoalState) -> GoalStatus {
    GoalStatus {
        header: Header::default(),
        id,
        state,
        hold: None,
        distance: 0.0,
        heading_error: 0.0,
    }
}
