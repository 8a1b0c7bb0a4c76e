//! Key expressions: every key is `omni/<robot>/<topic>`.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// The first chunk of every Omni key.
pub const PREFIX: &str = "omni";

/// Why a robot name, node name or key was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KeyError {
    #[error("{what} is empty")]
    Empty { what: &'static str },
    #[error(
        "{what} {value:?} contains {ch:?}, which Zenoh key expressions reserve (no * $ # ? / or spaces)"
    )]
    ReservedChar { what: &'static str, value: String, ch: char },
    #[error("{what} {value:?} is longer than {max} bytes")]
    TooLong { what: &'static str, value: String, max: usize },
    #[error("key {0:?} does not start with \"omni/<robot>/\"")]
    NotOmni(String),
    #[error("key {key:?}: unknown topic {topic:?} (known: {known})")]
    UnknownTopic { key: String, topic: String, known: String },
    #[error(
        "key {key:?}: {topic} names its command source as its last chunk ({topic}/teleop, \
         {topic}/controller, ...)"
    )]
    NoSource { key: String, topic: Topic },
}

const NAME_MAX: usize = 64;

/// One key-expression chunk: non-empty, no wildcard or reserved characters.
fn check_chunk(what: &'static str, value: &str) -> Result<(), KeyError> {
    if value.is_empty() {
        return Err(KeyError::Empty { what });
    }
    if value.len() > NAME_MAX {
        return Err(KeyError::TooLong { what, value: value.to_owned(), max: NAME_MAX });
    }
    if let Some(ch) = value
        .chars()
        .find(|c| matches!(c, '*' | '$' | '#' | '?' | '/') || c.is_whitespace() || c.is_control())
    {
        return Err(KeyError::ReservedChar { what, value: value.to_owned(), ch });
    }
    Ok(())
}

/// A validated robot name: one key chunk.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RobotName(String);

impl RobotName {
    pub fn new(name: &str) -> Result<Self, KeyError> {
        check_chunk("robot name", name)?;
        Ok(Self(name.to_owned()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The key of `topic` for this robot. On a per-source topic ([`Topic::per_source`]) it is
    /// the pattern of every source (`cmd/twist/*`): subscribe to it, publish with
    /// [`RobotName::source_key`].
    pub fn key(&self, topic: Topic) -> Key {
        Key { robot: self.clone(), topic, source: None }
    }

    /// The key one command source speaks on, e.g. `omni/<robot>/cmd/twist/teleop`.
    pub fn source_key(&self, topic: Topic, source: &SourceName) -> Key {
        Key { robot: self.clone(), topic, source: Some(source.clone()) }
    }

    /// `omni/<robot>/**`: everything this robot says.
    pub fn all_keys(&self) -> String {
        format!("{PREFIX}/{}/**", self.0)
    }

    /// `omni/<robot>/alive/<node>`: the liveliness token of a node.
    pub fn alive_key(&self, node: &str) -> Result<String, KeyError> {
        check_chunk("node name", node)?;
        Ok(format!("{PREFIX}/{}/alive/{node}", self.0))
    }

    /// `omni/<robot>/alive/*`: matches every node's liveliness token.
    pub fn alive_pattern(&self) -> String {
        format!("{PREFIX}/{}/alive/*", self.0)
    }
}

impl Default for RobotName {
    fn default() -> Self {
        Self("robot".to_owned())
    }
}

impl FromStr for RobotName {
    type Err = KeyError;
    fn from_str(s: &str) -> Result<Self, KeyError> {
        RobotName::new(s)
    }
}

impl fmt::Display for RobotName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// A validated command-source name (`teleop`, `controller`): one key chunk.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SourceName(String);

impl SourceName {
    pub fn new(name: &str) -> Result<Self, KeyError> {
        check_chunk("command source", name)?;
        Ok(Self(name.to_owned()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl FromStr for SourceName {
    type Err = KeyError;
    fn from_str(s: &str) -> Result<Self, KeyError> {
        SourceName::new(s)
    }
}

impl fmt::Display for SourceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Every data topic of DESIGN.md section 2. Each message type names its own
/// ([`crate::Message::TOPIC`]), so a publisher cannot put a twist on the pose key by a typo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    PlanGoal,
    PlanStatus,
    /// `cmd/twist/<source>`: one key per command source.
    CmdTwist,
    CmdEStop,
    CmdEStopRelease,
    CmdWheelDuty,
    StateWheels,
    StateBridge,
    StatePose,
    SimTruth,
    SenseLandmarks,
    StateMap,
    /// `log/param`: a node's runtime parameter changed ([`crate::ParamChange`]).
    LogParam,
    /// Camera frames ([`crate::image`]: their own encoding, not bincode).
    SenseImage,
}

impl Topic {
    pub const ALL: [Topic; 14] = [
        Topic::PlanGoal,
        Topic::PlanStatus,
        Topic::CmdTwist,
        Topic::CmdEStop,
        Topic::CmdEStopRelease,
        Topic::CmdWheelDuty,
        Topic::StateWheels,
        Topic::StateBridge,
        Topic::StatePose,
        Topic::SimTruth,
        Topic::SenseLandmarks,
        Topic::StateMap,
        Topic::LogParam,
        Topic::SenseImage,
    ];

    /// Whether the topic has one key per command source (`cmd/twist/<source>`).
    pub const fn per_source(self) -> bool {
        matches!(self, Topic::CmdTwist)
    }

    /// The key suffix after `omni/<robot>/`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Topic::PlanGoal => "plan/goal",
            Topic::PlanStatus => "plan/status",
            Topic::CmdTwist => "cmd/twist",
            Topic::CmdEStop => "cmd/estop",
            Topic::CmdEStopRelease => "cmd/estop_release",
            Topic::CmdWheelDuty => "cmd/wheel_duty",
            Topic::StateWheels => "state/wheels",
            Topic::StateBridge => "state/bridge",
            Topic::StatePose => "state/pose",
            Topic::SimTruth => "sim/truth",
            Topic::SenseLandmarks => "sense/landmarks",
            Topic::StateMap => "state/map",
            Topic::LogParam => "log/param",
            Topic::SenseImage => "sense/image",
        }
    }

    pub fn parse(s: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.as_str() == s)
    }
}

impl fmt::Display for Topic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A full data key: `omni/<robot>/<topic>`, and `omni/<robot>/<topic>/<source>` on a
/// per-source topic.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Key {
    pub robot: RobotName,
    pub topic: Topic,
    /// The command source of a per-source topic; `None` there means every source (`*`).
    pub source: Option<SourceName>,
}

impl Key {
    /// Whether this key is a pattern (every source of a per-source topic): subscribe to it,
    /// never publish on it.
    pub fn is_pattern(&self) -> bool {
        self.topic.per_source() && self.source.is_none()
    }
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{PREFIX}/{}/{}", self.robot, self.topic)?;
        match (&self.source, self.topic.per_source()) {
            (Some(source), true) => write!(f, "/{source}"),
            (_, true) => f.write_str("/*"),
            _ => Ok(()),
        }
    }
}

impl FromStr for Key {
    type Err = KeyError;
    fn from_str(key: &str) -> Result<Key, KeyError> {
        let rest = key
            .strip_prefix(PREFIX)
            .and_then(|r| r.strip_prefix('/'))
            .ok_or_else(|| KeyError::NotOmni(key.to_owned()))?;
        let (robot, topic) =
            rest.split_once('/').ok_or_else(|| KeyError::NotOmni(key.to_owned()))?;
        let robot = RobotName::new(robot)?;
        if let Some((root, source)) = topic.rsplit_once('/')
            && let Some(t) = Topic::parse(root).filter(|t| t.per_source())
        {
            let source = if source == "*" { None } else { Some(SourceName::new(source)?) };
            return Ok(Key { robot, topic: t, source });
        }
        let topic = Topic::parse(topic).ok_or_else(|| KeyError::UnknownTopic {
            key: key.to_owned(),
            topic: topic.to_owned(),
            known: Topic::ALL.map(Topic::as_str).join(", "),
        })?;
        if topic.per_source() {
            return Err(KeyError::NoSource { key: key.to_owned(), topic });
        }
        Ok(Key { robot, topic, source: None })
    }
}

/// Short names for a robot's topics on the command line: `omni echo pose` is
/// `omni echo state/pose`.
pub const ALIASES: [(&str, Topic); 14] = [
    ("pose", Topic::StatePose),
    ("wheels", Topic::StateWheels),
    ("bridge", Topic::StateBridge),
    ("twist", Topic::CmdTwist),
    ("estop", Topic::CmdEStop),
    ("release", Topic::CmdEStopRelease),
    ("wheel_duty", Topic::CmdWheelDuty),
    ("goal", Topic::PlanGoal),
    ("status", Topic::PlanStatus),
    ("truth", Topic::SimTruth),
    ("landmarks", Topic::SenseLandmarks),
    ("map", Topic::StateMap),
    ("param", Topic::LogParam),
    ("image", Topic::SenseImage),
];

impl Topic {
    /// The topic a short name ([`ALIASES`]) stands for.
    pub fn from_alias(name: &str) -> Option<Topic> {
        ALIASES.iter().find(|(a, _)| *a == name).map(|(_, t)| *t)
    }
}

/// Whose keys a relative command-line key argument names.
#[derive(Debug, Clone, Copy)]
pub enum RobotScope<'a> {
    /// `omni/<robot>/...` (`omni echo`, `record`).
    One(&'a RobotName),
    /// `omni/*/...`: any robot (`omni replay --keys`, whose recording may hold several).
    Any,
}

impl fmt::Display for RobotScope<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RobotScope::One(r) => write!(f, "{r}"),
            RobotScope::Any => f.write_str("*"),
        }
    }
}

/// A command-line argument that names no key.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error(
    "{arg:?} is not a key: give a short name ({aliases}), a topic such as state/pose, or a key \
     expression such as omni/{robot}/**"
)]
pub struct KeyArgError {
    pub arg: String,
    pub robot: String,
    pub aliases: String,
}

/// The key expression a command-line argument names (wildcards allowed; Zenoh's own syntax
/// check is the caller's):
/// * `omni/...` is taken as it is;
/// * `/anything` is an absolute key expression without the leading slash;
/// * a short name (`pose`, `twist`, ...), a topic (`state/pose`) or any relative key
///   expression (`state/*`, `**`) is under `omni/<robot>/` (`omni/*/` for [`RobotScope::Any`]).
pub fn key_arg(arg: &str, scope: RobotScope<'_>) -> Result<String, KeyArgError> {
    let arg = arg.trim();
    if arg.starts_with("omni/") || arg == PREFIX {
        Ok(arg.to_owned())
    } else if let Some(abs) = arg.strip_prefix('/') {
        Ok(abs.to_owned())
    } else if let Some(topic) = Topic::from_alias(arg) {
        // Every source of a per-source topic.
        let sources = if topic.per_source() { "/*" } else { "" };
        Ok(format!("{PREFIX}/{scope}/{topic}{sources}"))
    } else if arg.contains('/') || arg.contains('*') {
        Ok(format!("{PREFIX}/{scope}/{arg}"))
    } else {
        Err(KeyArgError {
            arg: arg.to_owned(),
            robot: scope.to_string(),
            aliases: ALIASES.map(|(a, _)| a).join(", "),
        })
    }
}

#[cfg(test)]
mod tests;
