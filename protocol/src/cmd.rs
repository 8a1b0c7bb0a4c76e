//! Commands to the actuators: the bridge or the simulator obeys them.

use serde::{Deserialize, Serialize};

use crate::codec::InvalidValue;
use crate::common::{Header, Twist2, Wheel};

/// `cmd/twist`: the velocity the robot should move at now.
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

/// The longest e-stop reason carried; longer ones are cut (on a char boundary).
pub const ESTOP_REASON_MAX_BYTES: usize = 256;

/// `cmd/estop`: engage stops the motors and latches until an explicit release.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct EStop {
    pub header: Header,
    pub engaged: bool,
    /// Free text for the logs.
    pub reason: String,
}

impl EStop {
    pub fn new(header: Header, engaged: bool, reason: &str) -> Self {
        let mut end = reason.len().min(ESTOP_REASON_MAX_BYTES);
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        Self { header, engaged, reason: reason[..end].to_owned() }
    }

    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        if self.reason.len() > ESTOP_REASON_MAX_BYTES {
            return Err(InvalidValue {
                what: "EStop",
                field: "reason (length)",
                value: self.reason.len() as f64,
            });
        }
        Ok(())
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
