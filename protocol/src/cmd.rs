//! Commands to the actuators: the bridge or the simulator obeys them.

use serde::{Deserialize, Serialize};

use crate::codec::InvalidValue;
use crate::common::{Header, Twist2, Wheel};

/// `cmd/twist/<source>`: the velocity one command source (`teleop`, `controller`, ...) wants the
/// robot to move at now. The bridge obeys the highest-priority source that is still talking
/// (`robot.toml` `[sources]`); the source is the key's last chunk, so the router's ACL can tell
/// who may speak as which source.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct TwistCmd {
    pub header: Header,
    /// Body frame: vx forward, vy left (m/s), wz counter-clockwise (rad/s).
    pub twist: Twist2,
}

impl TwistCmd {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        self.twist.check("TwistCmd.twist")
    }
}

/// The longest free-text reason carried; longer ones are cut (on a char boundary).
pub const ESTOP_REASON_MAX_BYTES: usize = 256;

/// `reason` cut to at most `max` bytes on a char boundary.
pub(crate) fn cut(reason: &str, max: usize) -> String {
    let mut end = reason.len().min(max);
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    reason[..end].to_owned()
}

pub(crate) fn check_len(
    what: &'static str,
    field: &'static str,
    s: &str,
    max: usize,
) -> Result<(), InvalidValue> {
    if s.len() > max {
        return Err(InvalidValue { what, field, value: s.len() as f64 });
    }
    Ok(())
}

/// `cmd/estop`: stops the motors and latches until an explicit [`EStopRelease`]. Any sample on
/// this key engages, even one that does not decode (a broken e-stop must never fail open).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct EStop {
    pub header: Header,
    /// Free text for the logs and `state/bridge`.
    pub reason: String,
}

impl EStop {
    pub fn new(header: Header, reason: &str) -> Self {
        Self { header, reason: cut(reason, ESTOP_REASON_MAX_BYTES) }
    }

    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        check_len("EStop", "reason (length)", &self.reason, ESTOP_REASON_MAX_BYTES)
    }
}

/// `cmd/estop_release`: releases a latched e-stop; the wheels stay at zero until the next
/// command. A key of its own, so the router's ACL can let anyone stop the robot and only an
/// operator release it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct EStopRelease {
    pub header: Header,
    /// Free text for the logs and `state/bridge`.
    pub reason: String,
}

impl EStopRelease {
    pub fn new(header: Header, reason: &str) -> Self {
        Self { header, reason: cut(reason, ESTOP_REASON_MAX_BYTES) }
    }

    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        check_len("EStopRelease", "reason (length)", &self.reason, ESTOP_REASON_MAX_BYTES)
    }
}

/// `cmd/wheel_duty`: calibration only. Drives one wheel at a raw duty; the bridge accepts it
/// only when started with `--allow-calibration`, and the deadman covers it like any command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct WheelDutyCmd {
    pub header: Header,
    pub wheel: Wheel,
    /// MegaPi duty, -255..=255, in the wheel's own sign convention (before wiring).
    pub duty: i16,
}

impl WheelDutyCmd {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        if !(-255..=255).contains(&self.duty) {
            return Err(InvalidValue {
                what: "WheelDutyCmd",
                field: "duty",
                value: self.duty as f64,
            });
        }
        Ok(())
    }
}
