//! How each kind of message travels: congestion control, priority and express, per topic, in
//! one place. Every publisher the runtime declares (typed or raw) takes its QoS from here.

use omni_protocol::{Key, Topic};
use zenoh::qos::{CongestionControl, Priority};

/// The Zenoh quality of service of one stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub congestion_control: CongestionControl,
    pub priority: Priority,
    /// Send at once, never batched with later samples.
    pub express: bool,
}

impl Qos {
    /// Streams of "the newest value" commands: dropped under congestion (the next one
    /// supersedes it, and the deadman covers a gap); tiny and time-critical, never batched.
    pub const COMMAND: Qos = Qos {
        congestion_control: CongestionControl::Drop,
        priority: Priority::DEFAULT,
        express: true,
    };
    /// The e-stop: never lost. Its own slot so that its priority can be raised on its own.
    /// Blocking (a full queue waits, never drops), the highest priority (ahead of any
    /// backlog of other samples on the same link), express.
    pub const ESTOP: Qos = Qos {
        congestion_control: CongestionControl::Block,
        priority: Priority::RealTime,
        express: true,
    };
    /// Everything a consumer must see in full: the estimator integrates every wheel state,
    /// the planner must see `Reached`.
    pub const STATE: Qos = Qos {
        congestion_control: CongestionControl::Block,
        priority: Priority::DEFAULT,
        express: true,
    };

    /// The QoS of `topic`.
    pub const fn of(topic: Topic) -> Qos {
        match topic {
            Topic::CmdTwist | Topic::CmdWheelDuty => Qos::COMMAND,
            Topic::CmdEStop | Topic::CmdEStopRelease => Qos::ESTOP,
            Topic::PlanGoal
            | Topic::PlanStatus
            | Topic::StateWheels
            | Topic::StateBridge
            | Topic::StatePose
            | Topic::SimTruth => Qos::STATE,
        }
    }

    /// The QoS of the topic a key (`omni/<robot>/<topic>`) names; [`Qos::STATE`] for keys
    /// that are not an Omni topic (nothing is dropped that nobody said may be).
    pub fn of_key(key: &str) -> Qos {
        key.parse::<Key>().map_or(Qos::STATE, |k| Qos::of(k.topic))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_drop_everything_else_blocks() {
        for topic in Topic::ALL {
            let qos = Qos::of(topic);
            assert!(qos.express, "{topic:?}");
            let drop = matches!(topic, Topic::CmdTwist | Topic::CmdWheelDuty);
            assert_eq!(qos.congestion_control == CongestionControl::Drop, drop, "{topic:?}");
        }
        assert_eq!(Qos::of_key("omni/r1/cmd/twist/teleop"), Qos::COMMAND);
        assert_eq!(Qos::of_key("omni/r1/cmd/estop"), Qos::ESTOP);
        assert_eq!(Qos::of_key("omni/r1/cmd/estop_release"), Qos::ESTOP);
        assert_eq!(Qos::ESTOP.priority, Priority::RealTime);
        assert_eq!(Qos::of_key("somewhere/else"), Qos::STATE);
    }
}
