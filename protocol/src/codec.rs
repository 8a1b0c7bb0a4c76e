//! The wire format, in one place so it can change in one place.
//!
//! A payload is one schema-version byte followed by the message in bincode 2
//! (`config::standard()`: little-endian, varint integers, fixed 8-byte floats), decoded with a
//! hard size limit. `WIRE.md` beside this crate documents the bytes.

use serde::Serialize;
use serde::de::DeserializeOwned;
use thiserror::Error;

use crate::cmd::{EStop, EStopRelease, TwistCmd, WheelDutyCmd};
use crate::common::Header;
use crate::keys::Topic;
use crate::map::LandmarkMapState;
use crate::param::ParamChange;
use crate::plan::{Goal, GoalStatus};
use crate::sense::LandmarkDetections;
use crate::state::{BridgeStatus, PoseEstimate, WheelState};

/// The most bytes one decode may claim (bincode counts every field it decodes at its size in
/// memory, and the bytes of strings). Without a limit a crafted length prefix makes bincode
/// try a huge allocation and abort the process (upstream bincode issue 764). Our largest
/// message, a [`LandmarkDetections`] with its 64 detections, claims 3,360 bytes (16 header, 8
/// capture stamp, 8 length, 52 per detection); a [`LandmarkMapState`] with its 64 landmarks
/// 3,641 (16 header, 1 flag, 32 counts, 8 length, 56 per landmark); a [`BridgeStatus`] with
/// every text at its limit is under 1,100 bytes, a [`ParamChange`] with its four strings at
/// their limits 1,296 (16 header, then per string 8 length and its bytes: 64, 160, 512, 512).
pub const DECODE_LIMIT_BYTES: usize = 4096;

/// The MIME-like prefix of every Omni encoding string.
pub const ENCODING_PREFIX: &str = "application/x-omni-bincode";

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<DECODE_LIMIT_BYTES>()
}

/// A field that holds a value no message may carry (NaN, infinity, out of range).
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{what}.{field} = {value} is not allowed")]
pub struct InvalidValue {
    pub what: &'static str,
    pub field: &'static str,
    pub value: f64,
}

/// Why a payload was not accepted. Every variant names the type that was expected.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DecodeError {
    #[error("{ty}: empty payload")]
    Empty { ty: &'static str },
    #[error("{ty}: unknown schema version {got} (this build speaks version {expected})")]
    UnknownVersion { ty: &'static str, got: u8, expected: u8 },
    #[error("{ty}: truncated payload ({len} bytes)")]
    Truncated { ty: &'static str, len: usize },
    #[error("{ty}: {extra} trailing bytes after the message")]
    TrailingBytes { ty: &'static str, extra: usize },
    #[error("{ty}: a length field claims more than the {DECODE_LIMIT_BYTES}-byte decode limit")]
    OverLimit { ty: &'static str },
    #[error("{ty}: malformed payload: {detail}")]
    Malformed { ty: &'static str, detail: String },
    #[error("{ty}: invalid value: {source}")]
    Invalid { ty: &'static str, source: InvalidValue },
    #[error("expected encoding {expected:?}, got {got:?}")]
    WrongType { expected: &'static str, got: String },
}

/// An Omni message: a stable name and version, its topic, its Zenoh encoding.
pub trait Message: Serialize + DeserializeOwned + Clone + Send + Sync + 'static {
    /// Stable type name, e.g. `omni.TwistCmd`.
    const TYPE_NAME: &'static str;
    /// Schema version: the first byte of every payload of this type.
    const VERSION: u8;
    /// The one topic this type travels on.
    const TOPIC: Topic;
    /// Zenoh encoding, e.g. `application/x-omni-bincode;omni.TwistCmd/1`.
    const ENCODING: &'static str;

    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
    /// Rejects values no receiver should act on (NaN, infinity, out of range).
    fn validate(&self) -> Result<(), InvalidValue>;
}

macro_rules! message {
    ($ty:ident, $name:literal, $version:literal, $topic:expr, $check:expr) => {
        impl Message for $ty {
            const TYPE_NAME: &'static str = $name;
            const VERSION: u8 = $version;
            const TOPIC: Topic = $topic;
            const ENCODING: &'static str =
                concat!("application/x-omni-bincode;", $name, "/", $version);

            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
            fn validate(&self) -> Result<(), InvalidValue> {
                let check: fn(&$ty) -> Result<(), InvalidValue> = $check;
                check(self)
            }
        }
    };
}

message!(Goal, "omni.Goal", 1, Topic::PlanGoal, Goal::check);
// Version 2: `Hold::Overridden`.
message!(GoalStatus, "omni.GoalStatus", 2, Topic::PlanStatus, GoalStatus::check);
message!(TwistCmd, "omni.TwistCmd", 1, Topic::CmdTwist, TwistCmd::check);
// Version 2: the engage key only engages (release has its own key and type).
message!(EStop, "omni.EStop", 2, Topic::CmdEStop, EStop::check);
message!(EStopRelease, "omni.EStopRelease", 1, Topic::CmdEStopRelease, EStopRelease::check);
message!(WheelDutyCmd, "omni.WheelDutyCmd", 1, Topic::CmdWheelDuty, WheelDutyCmd::check);
// Version 2: cumulative wheel angles.
message!(WheelState, "omni.WheelState", 2, Topic::StateWheels, WheelState::check);
message!(BridgeStatus, "omni.BridgeStatus", 1, Topic::StateBridge, BridgeStatus::check);
// Version 2: `gaps` and `last_gap_s`. Version 3: `through` (the wheel state integrated through).
message!(PoseEstimate, "omni.PoseEstimate", 3, Topic::StatePose, PoseEstimate::check);
message!(
    LandmarkDetections,
    "omni.LandmarkDetections",
    1,
    Topic::SenseLandmarks,
    LandmarkDetections::check
);
message!(LandmarkMapState, "omni.LandmarkMapState", 1, Topic::StateMap, LandmarkMapState::check);
message!(ParamChange, "omni.ParamChange", 1, Topic::LogParam, ParamChange::check);

/// Encodes a message: version byte, then bincode.
pub fn encode<T: Message>(msg: &T) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    out.push(T::VERSION);
    // Writing plain structs of numbers, bools and a short string into a Vec cannot fail; the
    // decode limit does not apply to encoding.
    bincode::serde::encode_into_std_write(msg, &mut out, bincode::config::standard())
        .expect("encoding an Omni message into a Vec is infallible");
    out
}

/// Decodes and validates a payload of type `T`.
pub fn decode<T: Message>(bytes: &[u8]) -> Result<T, DecodeError> {
    let ty = T::TYPE_NAME;
    let (&version, body) = bytes.split_first().ok_or(DecodeError::Empty { ty })?;
    if version != T::VERSION {
        return Err(DecodeError::UnknownVersion { ty, got: version, expected: T::VERSION });
    }
    let (msg, used): (T, usize) =
        bincode::serde::decode_from_slice(body, config()).map_err(|e| match e {
            bincode::error::DecodeError::UnexpectedEnd { .. } => {
                DecodeError::Truncated { ty, len: bytes.len() }
            }
            bincode::error::DecodeError::LimitExceeded => DecodeError::OverLimit { ty },
            other => DecodeError::Malformed { ty, detail: other.to_string() },
        })?;
    if used != body.len() {
        return Err(DecodeError::TrailingBytes { ty, extra: body.len() - used });
    }
    msg.validate().map_err(|source| DecodeError::Invalid { ty, source })?;
    Ok(msg)
}

/// Checks that a sample's encoding is `T`'s, so a twist is never decoded as a pose.
pub fn check_encoding<T: Message>(encoding: &str) -> Result<(), DecodeError> {
    if encoding == T::ENCODING {
        Ok(())
    } else {
        Err(DecodeError::WrongType { expected: T::ENCODING, got: encoding.to_owned() })
    }
}

/// Splits `application/x-omni-bincode;omni.TwistCmd/1` into (`omni.TwistCmd`, 1).
pub fn parse_encoding(encoding: &str) -> Option<(&str, u8)> {
    let rest = encoding.strip_prefix(ENCODING_PREFIX)?.strip_prefix(';')?;
    let (name, version) = rest.rsplit_once('/')?;
    Some((name, version.parse().ok()?))
}

/// Any Omni message, for tools that take whatever arrives (echo, record, replay).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum AnyMessage {
    Goal(Goal),
    GoalStatus(GoalStatus),
    TwistCmd(TwistCmd),
    EStop(EStop),
    EStopRelease(EStopRelease),
    WheelDutyCmd(WheelDutyCmd),
    WheelState(WheelState),
    BridgeStatus(BridgeStatus),
    PoseEstimate(PoseEstimate),
    LandmarkDetections(LandmarkDetections),
    LandmarkMapState(LandmarkMapState),
    ParamChange(ParamChange),
}

/// Calls `$body` with `$T` bound to the message type whose name is `$name`.
#[macro_export]
macro_rules! with_message_type {
    ($name:expr, |$T:ident| $body:expr, $otherwise:expr) => {{
        use $crate::codec::Message as _;
        match $name {
            n if n == <$crate::Goal>::TYPE_NAME => {
                type $T = $crate::Goal;
                $body
            }
            n if n == <$crate::GoalStatus>::TYPE_NAME => {
                type $T = $crate::GoalStatus;
                $body
            }
            n if n == <$crate::TwistCmd>::TYPE_NAME => {
                type $T = $crate::TwistCmd;
                $body
            }
            n if n == <$crate::EStop>::TYPE_NAME => {
                type $T = $crate::EStop;
                $body
            }
            n if n == <$crate::EStopRelease>::TYPE_NAME => {
                type $T = $crate::EStopRelease;
                $body
            }
            n if n == <$crate::BridgeStatus>::TYPE_NAME => {
                type $T = $crate::BridgeStatus;
                $body
            }
            n if n == <$crate::WheelDutyCmd>::TYPE_NAME => {
                type $T = $crate::WheelDutyCmd;
                $body
            }
            n if n == <$crate::WheelState>::TYPE_NAME => {
                type $T = $crate::WheelState;
                $body
            }
            n if n == <$crate::PoseEstimate>::TYPE_NAME => {
                type $T = $crate::PoseEstimate;
                $body
            }
            n if n == <$crate::LandmarkDetections>::TYPE_NAME => {
                type $T = $crate::LandmarkDetections;
                $body
            }
            n if n == <$crate::LandmarkMapState>::TYPE_NAME => {
                type $T = $crate::LandmarkMapState;
                $body
            }
            n if n == <$crate::ParamChange>::TYPE_NAME => {
                type $T = $crate::ParamChange;
                $body
            }
            _ => $otherwise,
        }
    }};
}

/// Every message type's name, for help texts.
pub const TYPE_NAMES: [&str; 12] = [
    Goal::TYPE_NAME,
    GoalStatus::TYPE_NAME,
    TwistCmd::TYPE_NAME,
    EStop::TYPE_NAME,
    EStopRelease::TYPE_NAME,
    WheelDutyCmd::TYPE_NAME,
    WheelState::TYPE_NAME,
    BridgeStatus::TYPE_NAME,
    PoseEstimate::TYPE_NAME,
    LandmarkDetections::TYPE_NAME,
    LandmarkMapState::TYPE_NAME,
    ParamChange::TYPE_NAME,
];

macro_rules! any_from {
    ($($ty:ident),*) => {$(
        impl From<$ty> for AnyMessage {
            fn from(m: $ty) -> Self { AnyMessage::$ty(m) }
        }
    )*};
}
any_from!(
    Goal,
    GoalStatus,
    TwistCmd,
    EStop,
    EStopRelease,
    WheelDutyCmd,
    WheelState,
    BridgeStatus,
    PoseEstimate,
    LandmarkDetections,
    LandmarkMapState,
    ParamChange
);

impl AnyMessage {
    /// Decodes a payload by its Zenoh encoding string.
    pub fn decode(encoding: &str, bytes: &[u8]) -> Result<AnyMessage, DecodeError> {
        let unknown = || DecodeError::WrongType {
            expected: "an application/x-omni-bincode;omni.<Type>/<version> encoding",
            got: encoding.to_owned(),
        };
        let (name, _version) = parse_encoding(encoding).ok_or_else(unknown)?;
        with_message_type!(name, |T| decode::<T>(bytes).map(AnyMessage::from), Err(unknown()))
    }

    pub fn type_name(&self) -> &'static str {
        match self {
            AnyMessage::Goal(_) => Goal::TYPE_NAME,
            AnyMessage::GoalStatus(_) => GoalStatus::TYPE_NAME,
            AnyMessage::TwistCmd(_) => TwistCmd::TYPE_NAME,
            AnyMessage::EStop(_) => EStop::TYPE_NAME,
            AnyMessage::EStopRelease(_) => EStopRelease::TYPE_NAME,
            AnyMessage::BridgeStatus(_) => BridgeStatus::TYPE_NAME,
            AnyMessage::WheelDutyCmd(_) => WheelDutyCmd::TYPE_NAME,
            AnyMessage::WheelState(_) => WheelState::TYPE_NAME,
            AnyMessage::PoseEstimate(_) => PoseEstimate::TYPE_NAME,
            AnyMessage::LandmarkDetections(_) => LandmarkDetections::TYPE_NAME,
            AnyMessage::LandmarkMapState(_) => LandmarkMapState::TYPE_NAME,
            AnyMessage::ParamChange(_) => ParamChange::TYPE_NAME,
        }
    }

    pub fn header(&self) -> &Header {
        match self {
            AnyMessage::Goal(m) => &m.header,
            AnyMessage::GoalStatus(m) => &m.header,
            AnyMessage::TwistCmd(m) => &m.header,
            AnyMessage::EStop(m) => &m.header,
            AnyMessage::EStopRelease(m) => &m.header,
            AnyMessage::BridgeStatus(m) => &m.header,
            AnyMessage::WheelDutyCmd(m) => &m.header,
            AnyMessage::WheelState(m) => &m.header,
            AnyMessage::PoseEstimate(m) => &m.header,
            AnyMessage::LandmarkDetections(m) => &m.header,
            AnyMessage::LandmarkMapState(m) => &m.header,
            AnyMessage::ParamChange(m) => &m.header,
        }
    }
}
