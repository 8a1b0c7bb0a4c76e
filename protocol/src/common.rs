//! Types shared by every message.

use serde::{Deserialize, Serialize};

use crate::codec::InvalidValue;

/// Every message starts with a header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Header {
    /// Per-publisher sequence number, starting at 0; a gap means a lost sample.
    pub seq: u64,
    /// The sender's clock, nanoseconds. Informational: staleness is judged on local receive
    /// time, never by comparing this with the receiver's clock.
    pub stamp_ns: u64,
}

impl Header {
    pub fn new(seq: u64, stamp_ns: u64) -> Self {
        Self { seq, stamp_ns }
    }
}

/// A pose in the plane: world frame unless a field's doc says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Pose2 {
    /// metres
    pub x: f64,
    /// metres
    pub y: f64,
    /// radians, counter-clockwise from the world x axis
    pub theta: f64,
}

impl Pose2 {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    pub(crate) fn check(&self, what: &'static str) -> Result<(), InvalidValue> {
        finite(what, "x", self.x)?;
        finite(what, "y", self.y)?;
        finite(what, "theta", self.theta)
    }
}

/// A planar velocity. Body frame (x forward, y left) or world frame: the field that holds it
/// says which.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Twist2 {
    /// m/s
    pub vx: f64,
    /// m/s
    pub vy: f64,
    /// rad/s, counter-clockwise
    pub wz: f64,
}

impl Twist2 {
    pub const ZERO: Twist2 = Twist2 { vx: 0.0, vy: 0.0, wz: 0.0 };

    pub const fn new(vx: f64, vy: f64, wz: f64) -> Self {
        Self { vx, vy, wz }
    }

    pub fn is_zero(&self) -> bool {
        self.vx == 0.0 && self.vy == 0.0 && self.wz == 0.0
    }

    pub fn is_finite(&self) -> bool {
        self.vx.is_finite() && self.vy.is_finite() && self.wz.is_finite()
    }

    pub(crate) fn check(&self, what: &'static str) -> Result<(), InvalidValue> {
        finite(what, "vx", self.vx)?;
        finite(what, "vy", self.vy)?;
        finite(what, "wz", self.wz)
    }
}

/// The four wheels, in the fixed order every `[T; 4]` in Omni uses: fl, fr, rl, rr.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub enum Wheel {
    FrontLeft,
    FrontRight,
    RearLeft,
    RearRight,
}

impl Wheel {
    pub const ALL: [Wheel; 4] =
        [Wheel::FrontLeft, Wheel::FrontRight, Wheel::RearLeft, Wheel::RearRight];

    /// Position in every `[T; 4]`.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Short name used in config files and CSV: `fl`, `fr`, `rl`, `rr`.
    pub const fn short(self) -> &'static str {
        match self {
            Wheel::FrontLeft => "fl",
            Wheel::FrontRight => "fr",
            Wheel::RearLeft => "rl",
            Wheel::RearRight => "rr",
        }
    }

    pub fn from_short(s: &str) -> Option<Wheel> {
        Wheel::ALL.into_iter().find(|w| w.short() == s)
    }
}

impl std::fmt::Display for Wheel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.short())
    }
}

pub(crate) fn finite(what: &'static str, field: &'static str, v: f64) -> Result<(), InvalidValue> {
    if v.is_finite() { Ok(()) } else { Err(InvalidValue { what, field, value: v }) }
}
