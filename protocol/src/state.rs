//! State of the robot: what the wheels are told, where the robot thinks it is.

use serde::{Deserialize, Serialize};

use crate::cmd::{ESTOP_REASON_MAX_BYTES, check_len};
use crate::codec::InvalidValue;
use crate::common::{Header, Pose2, Twist2, finite};

/// `state/wheels`: what the four wheels were commanded, after saturation, quantisation and the
/// dead zone, and how far each has turned. Order fl, fr, rl, rr ([`crate::Wheel::ALL`]).
///
/// Published at a fixed rate (not once per write), so `angle_rad` is what an odometry must
/// integrate: it accounts for every duty written between two samples, however many.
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
    /// Cumulative wheel angle since the publisher started, rad, same sign convention: the
    /// integral of `omega` over every duty written (the nominal calibration's belief, not an
    /// encoder). Differences between two samples are what the wheels turned in between.
    pub angle_rad: [f64; 4],
}

impl WheelState {
    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        for w in self.omega {
            finite("WheelState", "omega", w)?;
        }
        for a in self.angle_rad {
            finite("WheelState", "angle_rad", a)?;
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
    /// Gaps in the wheel states integrated so far that recovery could not fill (lost samples,
    /// or a stamp interval beyond the expected period), each bridged by one approximation from
    /// the cumulative wheel angles. Zero for ground truth.
    pub gaps: u64,
    /// The length of the newest such gap, seconds (0 before the first).
    pub last_gap_s: f64,
    /// The pose's covariance, the upper triangle of the 3x3 in the order xx, xy, xtheta, yy,
    /// ytheta, thetatheta (m^2, m*rad, rad^2). All zeros for ground truth.
    pub covariance: [f64; 6],
    /// The wheel state this pose was integrated through (`None` for ground truth): a
    /// restarted estimator carries on from it, whatever wheel state comes next.
    pub through: Option<WheelMark>,
}

/// Where a pose stands in the `state/wheels` stream: the sequence number, omegas and cumulative
/// angles of the wheel state it was integrated through. A restarted estimator integrates from
/// these angles to the next wheel state it gets, so what the wheels turned after the pose is
/// never lost, even when the cache no longer holds that wheel state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct WheelMark {
    /// The wheel state's header sequence number.
    pub seq: u64,
    /// Its omegas, rad/s (held from its stamp on).
    pub omega: [f64; 4],
    /// Its cumulative angles, rad.
    pub angle_rad: [f64; 4],
}

impl WheelMark {
    /// The mark of `wheels`.
    pub fn of(wheels: &WheelState) -> Self {
        Self { seq: wheels.header.seq, omega: wheels.omega, angle_rad: wheels.angle_rad }
    }
}

impl PoseEstimate {
    /// A pose and a twist, no gaps, no covariance, a header for the publisher to fill in.
    pub fn new(pose: Pose2, twist: Twist2) -> Self {
        Self {
            header: Header::default(),
            pose,
            twist,
            gaps: 0,
            last_gap_s: 0.0,
            covariance: [0.0; 6],
            through: None,
        }
    }

    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        self.pose.check("PoseEstimate.pose")?;
        self.twist.check("PoseEstimate.twist")?;
        finite("PoseEstimate", "last_gap_s", self.last_gap_s)?;
        for c in self.covariance {
            finite("PoseEstimate", "covariance", c)?;
        }
        if let Some(mark) = &self.through {
            for w in mark.omega {
                finite("PoseEstimate", "through.omega", w)?;
            }
            for a in mark.angle_rad {
                finite("PoseEstimate", "through.angle_rad", a)?;
            }
        }
        Ok(())
    }
}

/// The serial link as the bridge sees it ([`BridgeStatus::link`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub enum LinkStatus {
    /// The port is open and updates are being written.
    Open,
    /// The port is closed or failed; the bridge keeps trying to open it.
    Retrying,
    /// The bridge stopped serving (it is shutting down).
    Closed,
    /// No serial link: the simulator stands in for the bridge.
    Simulated,
}

/// The longest node name, firmware version or error text carried in a [`BridgeStatus`].
pub const STATUS_TEXT_MAX_BYTES: usize = 160;

/// `state/bridge`: what the bridge (or the simulator in its place) is doing and why, at 2 Hz
/// and at once on any change. `omni estop` waits for it to acknowledge a latch or a release.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct BridgeStatus {
    pub header: Header,
    /// Who reports: the node's name (`motor-bridge`, `simulator`).
    pub node: String,
    /// Why the e-stop is latched; `None` when it is not.
    pub estop: Option<String>,
    /// The deadman stopped the wheels: no command source has spoken within its timeout.
    pub deadman: bool,
    /// The command source obeyed now; `None` when none is fresh.
    pub source: Option<String>,
    pub link: LinkStatus,
    /// The last serial error, while the link is not open.
    pub link_error: Option<String>,
    /// The MegaPi firmware version, once the board answered.
    pub firmware: Option<String>,
    /// Motor updates written per second over the last status period.
    pub updates_per_s: f64,
    /// Commands refused since the start.
    pub refused: u64,
    /// Why the last command was refused.
    pub last_refusal: Option<String>,
}

impl BridgeStatus {
    /// `node`'s status with nothing to report yet: unlatched, no source, no refusals.
    pub fn new(node: &str, link: LinkStatus) -> Self {
        Self {
            header: Header::default(),
            node: node.to_owned(),
            estop: None,
            deadman: false,
            source: None,
            link,
            link_error: None,
            firmware: None,
            updates_per_s: 0.0,
            refused: 0,
            last_refusal: None,
        }
    }

    /// Cuts every free-text field to its limit, so a status always encodes within the decode
    /// limit.
    pub fn bounded(mut self) -> Self {
        use crate::cmd::cut;
        self.node = cut(&self.node, STATUS_TEXT_MAX_BYTES);
        for (field, max) in [
            (&mut self.estop, ESTOP_REASON_MAX_BYTES),
            (&mut self.source, STATUS_TEXT_MAX_BYTES),
            (&mut self.link_error, STATUS_TEXT_MAX_BYTES),
            (&mut self.firmware, STATUS_TEXT_MAX_BYTES),
            (&mut self.last_refusal, ESTOP_REASON_MAX_BYTES),
        ] {
            if let Some(s) = field {
                *s = cut(s, max);
            }
        }
        self
    }

    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        const W: &str = "BridgeStatus";
        check_len(W, "node (length)", &self.node, STATUS_TEXT_MAX_BYTES)?;
        for (field, s, max) in [
            ("estop (length)", &self.estop, ESTOP_REASON_MAX_BYTES),
            ("source (length)", &self.source, STATUS_TEXT_MAX_BYTES),
            ("link_error (length)", &self.link_error, STATUS_TEXT_MAX_BYTES),
            ("firmware (length)", &self.firmware, STATUS_TEXT_MAX_BYTES),
            ("last_refusal (length)", &self.last_refusal, ESTOP_REASON_MAX_BYTES),
        ] {
            if let Some(s) = s {
                check_len(W, field, s, max)?;
            }
        }
        finite(W, "updates_per_s", self.updates_per_s)
    }
}
