//! Commanding the robot by hand.

pub mod drive;
pub mod estop;
pub mod param;
pub mod teleop;
