//! `omni-protocol`: the message schema every Omni node shares.
//!
//! * [`common`]: the building blocks (header, pose, twist, wheel order).
//! * One module per direction of flow: [`plan`] (planner <-> controller), [`cmd`] (to the
//!   actuators), [`state`] (from the robot and the estimator), [`sense`] (what the robot's
//!   sensors perceive; camera frames in [`image`], their own raw layout), [`map`] (the
//!   estimator's landmark map), [`param`] (a node's runtime parameter changed).
//! * [`keys`]: the Zenoh key expressions `omni/<robot>/<topic>`.
//! * [`codec`]: the one place that knows the byte format (version byte + bincode 2).
//!
//! No zenoh, no tokio: this crate is plain data, so any tool (or another language, see
//! `WIRE.md`) can speak to Omni.

mod bounded;
pub mod cmd;
pub mod codec;
pub mod common;
pub mod image;
pub mod keys;
pub mod map;
pub mod param;
pub mod plan;
pub mod sense;
pub mod state;

pub use cmd::{EStop, EStopRelease, TwistCmd, WheelDutyCmd};
pub use codec::{AnyMessage, DecodeError, Message, decode, encode};
pub use common::{Header, Pose2, Twist2, Wheel};
pub use image::{IMAGE_ENCODING, ImageError, ImageFrame, PixelFormat};
pub use keys::{Key, KeyArgError, KeyError, RobotName, RobotScope, SourceName, Topic};
pub use map::{DetectionCounts, LandmarkMapState, MAX_LANDMARKS, MapLandmark};
pub use param::{PARAM_NAME_MAX_BYTES, PARAM_NODE_MAX_BYTES, PARAM_VALUE_MAX_BYTES, ParamChange};
pub use plan::{Goal, GoalState, GoalStatus, Hold, Tolerance};
pub use sense::{Detection, LandmarkDetections, MAX_DETECTIONS};
pub use state::{BridgeStatus, LinkStatus, PoseEstimate, WheelMark, WheelState};
