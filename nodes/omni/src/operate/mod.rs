//! Commanding the robot by hand.

pub mod drive;
