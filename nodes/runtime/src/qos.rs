//! How each kind of message travels: congestion control, priority and express, per topic, in
//! one place. Every publisher the runtime declares (typed or raw) takes its QoS from here, and
//! every advanced (recoverable) stream its cache depth ([`Recovery`]).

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

    /// Sensor streams: dropped under congestion, since a late measurement is worth less than
    /// the fresh one behind it (a tag detection is judged by its capture time, and the next
    /// image comes within 0.1 s); sent at once, never batched.
    pub const SENSE: Qos = Qos {
        congestion_control: CongestionControl::Drop,
        priority: Priority::DEFAULT,
        express: true,
    };

    /// Camera frames: dropped under congestion like every sensor stream (the newest frame is
    /// the one worth seeing), but batched and below the default priority: a frame is
    /// hundreds of kilobytes, and on a shared link it must not delay a twist or a wheel state.
    pub const IMAGE: Qos = Qos {
        congestion_control: CongestionControl::Drop,
        priority: Priority::DataLow,
        express: false,
    };
    /// The QoS of `topic`.
    pub const fn of(topic: Topic) -> Qos {
        match topic {
            Topic::CmdTwist | Topic::CmdWheelDuty => Qos::COMMAND,
            Topic::CmdEStop | Topic::CmdEStopRelease => Qos::ESTOP,
            Topic::SenseLandmarks => Qos::SENSE,
            Topic::SenseImage => Qos::IMAGE,
            Topic::PlanGoal
            | Topic::PlanStatus
            | Topic::StateWheels
            | Topic::StateBridge
            | Topic::StatePose
            | Topic::SimTruth
            | Topic::StateMap => Qos::STATE,
            // A parameter change is a discrete event, like a goal: reliable and never dropped
            // (`COMMAND`'s "the next one supersedes it" does not hold: the next change may be
            // of another parameter, and the recording must hold every one), at the default
            // priority (`ESTOP`'s RealTime is the e-stop's alone: a log line must never get
            // ahead of it). `STATE`'s QoS, but no state stream: no [`Recovery`] cache.
            Topic::LogParam => Qos::STATE,
        }
    }

    /// The QoS of the topic a key (`omni/<robot>/<topic>`) names; [`Qos::STATE`] for keys
    /// that are not an Omni topic (nothing is dropped that nobody said may be).
    pub fn of_key(key: &str) -> Qos {
        key.parse::<Key>().map_or(Qos::STATE, |k| Qos::of(k.topic))
    }
}

/// How much of an advanced stream ([`crate::AdvancedPublisher`]) its publisher keeps for
/// subscribers that missed samples: its rate while it moves and the longest outage (a router
/// restart, a cut link) it promises to recover from. The cache depth follows from the two.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recovery {
    /// Samples per second at the stream's fastest (the wheels moving).
    pub rate_hz: f64,
    /// The longest outage every sample of which is recovered afterwards, seconds.
    pub outage_s: f64,
}

impl Recovery {
    /// The longest outage promised on every state stream: a router restart takes about 2 s,
    /// a Wi-Fi roam or a cut link a few; 6 s leaves a margin over the 5 s the issue asks for.
    pub const OUTAGE_S: f64 = 6.0;
    /// How often a publisher says which sample is its newest (only when it changed), so a
    /// subscriber notices the last samples of a burst were missed.
    pub const HEARTBEAT: std::time::Duration = std::time::Duration::from_millis(500);

    /// The recovery of `topic`'s stream, if it is one (the state streams). `state/wheels` and
    /// `state/pose` (one pose per wheel state) come at 50 Hz while the robot moves.
    pub const fn of(topic: Topic) -> Option<Recovery> {
        match topic {
            Topic::StateWheels | Topic::StatePose => {
                Some(Recovery { rate_hz: 50.0, outage_s: Self::OUTAGE_S })
            }
            _ => None,
        }
    }

    /// Samples the publisher's cache holds: rate x outage, rounded up (300 at 50 Hz for 6 s).
    pub fn cache_samples(&self) -> usize {
        (self.rate_hz * self.outage_s).ceil().max(1.0) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_and_sensors_drop_everything_else_blocks() {
        for topic in Topic::ALL {
            let qos = Qos::of(topic);
            // Frames are batched and below the default priority; everything else is express.
            assert_eq!(qos.express, topic != Topic::SenseImage, "{topic:?}");
            let drop = matches!(
                topic,
                Topic::CmdTwist | Topic::CmdWheelDuty | Topic::SenseLandmarks | Topic::SenseImage
            );
            assert_eq!(qos.congestion_control == CongestionControl::Drop, drop, "{topic:?}");
        }
        assert_eq!(Qos::of_key("omni/r1/cmd/twist/teleop"), Qos::COMMAND);
        assert_eq!(Qos::of_key("omni/r1/cmd/estop"), Qos::ESTOP);
        assert_eq!(Qos::of_key("omni/r1/cmd/estop_release"), Qos::ESTOP);
        assert_eq!(Qos::ESTOP.priority, Priority::RealTime);
        assert_eq!(Qos::of_key("somewhere/else"), Qos::STATE);
        assert_eq!(Qos::of_key("omni/r1/sense/landmarks"), Qos::SENSE);
        assert_eq!(Qos::of_key("omni/r1/sense/image").priority, Priority::DataLow);
        assert_eq!(Qos::of_key("omni/r1/log/param"), Qos::STATE);
    }

    #[test]
    fn state_streams_keep_at_least_five_seconds() {
        for topic in [Topic::StateWheels, Topic::StatePose] {
            let r = Recovery::of(topic).expect("a state stream is recoverable");
            assert!(r.outage_s >= 5.0);
            assert!(r.cache_samples() >= 250, "{topic:?}: {}", r.cache_samples());
        }
        assert_eq!(Recovery::of(Topic::StateWheels).map(|r| r.cache_samples()), Some(300));
        assert_eq!(Recovery::of(Topic::CmdTwist), None);
        assert_eq!(Recovery::of(Topic::LogParam), None, "a parameter change is an event");
    }
}
