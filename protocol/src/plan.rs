//! Planner <-> controller: goals out, status back.

use serde::{Deserialize, Serialize};

use crate::codec::InvalidValue;
use crate::common::{Header, Pose2, finite};

/// How close counts as arrived.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Tolerance {
    /// Position tolerance, metres (on each of |dx| and |dy|, as the seed's arrival test).
    pub xy_m: f64,
    /// Heading tolerance, radians.
    pub theta_rad: f64,
}

impl Tolerance {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        finite("Tolerance", "xy_m", self.xy_m)?;
        finite("Tolerance", "theta_rad", self.theta_rad)?;
        if self.xy_m <= 0.0 {
            return Err(InvalidValue { what: "Tolerance", field: "xy_m", value: self.xy_m });
        }
        if self.theta_rad <= 0.0 {
            return Err(InvalidValue {
                what: "Tolerance",
                field: "theta_rad",
                value: self.theta_rad,
            });
        }
        Ok(())
    }
}

/// `plan/goal`: the pose the controller should drive to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Goal {
    pub header: Header,
    /// Waypoint number within the course run (counts up across loops), so a re-sent goal is
    /// recognised as the same goal.
    pub id: u32,
    /// World frame.
    pub pose: Pose2,
    pub tolerance: Tolerance,
    /// The final waypoint of the course.
    pub last: bool,
}

/// What the controller is doing with the current goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub enum GoalState {
    /// Driving toward the goal (or holding still for the reason in [`GoalStatus::hold`]).
    Active,
    /// Within tolerance; the twist is exactly zero.
    Reached,
    /// Given up (e-stop engaged while driving).
    Aborted,
}

/// Why the controller is commanding zero although it has not arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub enum Hold {
    /// No goal received yet.
    NoGoal,
    /// No pose estimate received yet.
    NoPose,
    /// The newest pose estimate is older than the controller's pose timeout.
    StalePose,
    /// An e-stop is engaged.
    EStop,
    /// A higher-priority command source (a person at `omni teleop`) is in control; the goal is
    /// kept and resumed when it falls silent. (GoalStatus version 2.)
    Overridden,
}

/// `plan/status`: the controller's report on the goal with `id`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct GoalStatus {
    pub header: Header,
    pub id: u32,
    pub state: GoalState,
    /// Set when the controller outputs zero for a reason other than arrival.
    pub hold: Option<Hold>,
    /// Distance to the goal position, metres.
    pub distance: f64,
    /// Goal heading minus current heading, wrapped to (-pi, pi], radians.
    pub heading_error: f64,
}

impl Goal {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        self.pose.check("Goal.pose")?;
        self.tolerance.check()
    }
}

impl GoalStatus {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        finite("GoalStatus", "distance", self.distance)?;
        finite("GoalStatus", "heading_error", self.heading_error)
    }
}
