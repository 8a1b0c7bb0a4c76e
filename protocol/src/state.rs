//! State of the robot: what the wheels are told, where the robot thinks it is.

use serde::{Deserialize, Serialize};

use crate::codec::InvalidValue;
use crate::common::{Header, Pose2, Twist2, finite};

/// `state/wheels`: what the four wheels were commanded, after saturation, quantisation and the
/// dead zone. Order fl, fr, rl, rr ([`crate::Wheel::ALL`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct WheelState {
    pub header: Header,
    /// Wheel angular velocity the duties mean under the nominal calibration, rad/s, in the
    /// kinematic sign convention (positive drives the robot forward).
    pub omega: [f64; 4],
    /// MegaPi duty per wheel, -255..=255, same sign convention as `omega` (the wiring signs of
    /// `robot.toml` are applied only on the wire).
    pub duty: [i16; 4],
}

impl WheelState {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        for w in self.omega {
            finite("WheelState", "omega", w)?;
        }
        Ok(())
    }
}

/// `state/pose` (the estimator) and `sim/truth` (the simulator's ground truth).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct PoseEstimate {
    pub header: Header,
    /// World frame.
    pub pose: Pose2,
    /// World frame velocity.
    pub twist: Twist2,
}

impl PoseEstimate {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        self.pose.check("PoseEstimate.pose")?;
        self.twist.check("PoseEstimate.twist")
    }
}
