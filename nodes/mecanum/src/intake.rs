//! The one command intake of the motor bridge and the simulator: raw samples from
//! `omni/<robot>/cmd/**` in (key, encoding, bytes), decoded here and handed to the
//! [`SafetyGate`]. Both nodes subscribe to the same keys and call the same code, so what the
//! simulator does with any input (garbage included) is what the robot does.
//!
//! * `cmd/twist/<source>`: the source's newest twist; one that does not decode is that source
//!   commanding zero.
//! * `cmd/estop`: **any** sample engages, even one that does not decode: an e-stop must never
//!   fail open.
//! * `cmd/estop_release`: only a valid release releases.
//! * `cmd/wheel_duty`: calibration only.

use omni_protocol::codec::{DecodeError, Message, check_encoding};
use omni_protocol::{
    BridgeStatus, EStop, EStopRelease, LinkStatus, Topic, TwistCmd, WheelDutyCmd, decode,
};

use crate::safety::{GateError, GateState, SafetyGate};

/// What a sample did.
#[derive(Debug, Clone, PartialEq)]
pub enum Heard {
    /// A command was accepted (obeyed now, or held while a higher source rules).
    Command,
    /// A command was refused: its source commands zero (or, unknown or e-stopped, nothing).
    Refused(GateError),
    /// The e-stop is engaged. `first`: it was not latched before. `undecodable`: the sample did
    /// not decode (the error), and engaged all the same.
    Engaged { reason: String, first: bool, undecodable: Option<String> },
    /// A release. `was_latched`: it released something.
    Released { reason: String, was_latched: bool },
    /// A release that did not decode: ignored, the latch holds.
    BadRelease(String),
    /// A key under `cmd/` that is no command of this intake.
    NotACommand,
}

impl Heard {
    /// The log line a shell writes for it, and whether it is a warning; `None`: nothing to say
    /// (an accepted command, a repeated e-stop). Engage and release are always worth a line;
    /// the others can come in floods, so a shell rate-limits them ([`Heard::floods`]).
    pub fn log_line(&self) -> Option<(bool, String)> {
        match self {
            Heard::Command | Heard::NotACommand => None,
            Heard::Refused(
                e @ (GateError::UnknownSource { .. }
                | GateError::EStopped(_)
                | GateError::CalibrationNotAllowed),
            ) => Some((true, format!("command refused: {e}"))),
            Heard::Refused(e) => {
                Some((true, format!("command refused, its source now commands zero: {e}")))
            }
            Heard::Engaged { first: false, .. } => None,
            Heard::Engaged { reason, undecodable: None, .. } => {
                Some((true, format!("E-STOP engaged ({reason}): motors zeroed until released")))
            }
            Heard::Engaged { undecodable: Some(e), .. } => Some((
                true,
                format!(
                    "E-STOP engaged by a sample that does not decode ({e}): a broken e-stop \
                     stops the robot; motors zeroed until released"
                ),
            )),
            Heard::Released { was_latched: false, .. } => None,
            Heard::Released { reason, .. } => Some((
                false,
                format!("e-stop released ({reason}): motors stay at zero until the next command"),
            )),
            Heard::BadRelease(e) => {
                Some((true, format!("undecodable e-stop release ignored, still latched: {e}")))
            }
        }
    }

    /// Whether this kind of line can come in floods (rate-limit it).
    pub fn floods(&self) -> bool {
        matches!(self, Heard::Refused(_) | Heard::BadRelease(_))
    }
}

fn decoded<T: Message>(encoding: &str, payload: &[u8]) -> Result<T, DecodeError> {
    check_encoding::<T>(encoding)?;
    decode::<T>(payload)
}

/// The gate with a decoder in front.
#[derive(Debug, Clone)]
pub struct Intake {
    gate: SafetyGate,
}

impl Intake {
    pub fn new(gate: SafetyGate) -> Self {
        Self { gate }
    }

    pub fn gate(&self) -> &SafetyGate {
        &self.gate
    }

    pub fn gate_mut(&mut self) -> &mut SafetyGate {
        &mut self.gate
    }

    /// A sample on `topic` (the key after `omni/<robot>/`, e.g. `cmd/twist/teleop`), received
    /// at `now_s`.
    pub fn on_sample(&mut self, topic: &str, encoding: &str, payload: &[u8], now_s: f64) -> Heard {
        let g = &mut self.gate;
        if let Some(source) = topic.strip_prefix("cmd/twist/") {
            let result = match decoded::<TwistCmd>(encoding, payload) {
                Ok(cmd) => g.on_twist(source, cmd.twist, now_s),
                Err(e) => Err(g.on_undecodable(source, &e.to_string(), now_s)),
            };
            return result.map_or_else(Heard::Refused, |()| Heard::Command);
        }
        match Topic::parse(topic) {
            Some(Topic::CmdTwist) => Heard::Refused(g.on_unsourced()),
            Some(Topic::CmdEStop) => {
                let (reason, undecodable) = match decoded::<EStop>(encoding, payload) {
                    Ok(e) => (e.reason, None),
                    Err(e) => (format!("undecodable e-stop sample ({e})"), Some(e.to_string())),
                };
                let first = g.engage(&reason);
                Heard::Engaged { reason, first, undecodable }
            }
            Some(Topic::CmdEStopRelease) => match decoded::<EStopRelease>(encoding, payload) {
                Ok(r) => Heard::Released { was_latched: g.release(), reason: r.reason },
                Err(e) => Heard::BadRelease(e.to_string()),
            },
            Some(Topic::CmdWheelDuty) => {
                let result = match decoded::<WheelDutyCmd>(encoding, payload) {
                    Ok(cmd) => g.on_wheel_duty(cmd.wheel, cmd.duty, now_s),
                    Err(e) => Err(g.on_undecodable(
                        crate::safety::CALIBRATION_SOURCE,
                        &e.to_string(),
                        now_s,
                    )),
                };
                result.map_or_else(Heard::Refused, |()| Heard::Command)
            }
            _ => Heard::NotACommand,
        }
    }

    /// The gate's part of a `state/bridge` status; the caller adds the link's.
    pub fn status(&self, node: &str, link: LinkStatus) -> BridgeStatus {
        let g = &self.gate;
        BridgeStatus {
            estop: g.estop().map(str::to_owned),
            deadman: g.state() == GateState::Deadman,
            source: g.obeyed_source().map(str::to_owned),
            refused: g.refused(),
            last_refusal: g.last_refusal().map(str::to_owned),
            ..BridgeStatus::new(node, link)
        }
    }
}

/// What of a status is published at once when it changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusKey<'a> {
    pub estop: Option<&'a str>,
    pub deadman: bool,
    pub source: Option<&'a str>,
    pub link: LinkStatus,
    pub firmware: Option<&'a str>,
}

/// When to publish `state/bridge`: every `period_s`, and at once when what a person acts on
/// changes (e-stop, deadman, source obeyed, link, firmware).
#[derive(Debug, Clone)]
pub struct StatusPacer {
    period_s: f64,
    last_s: f64,
    last: Option<BridgeStatus>,
}

impl StatusPacer {
    /// The default period: 2 Hz.
    pub const PERIOD_S: f64 = 0.5;

    pub fn new(period_s: f64) -> Self {
        Self { period_s, last_s: f64::NEG_INFINITY, last: None }
    }

    /// Whether `status` differs from the last published in what a person acts on.
    pub fn would_change(&self, status: &BridgeStatus) -> bool {
        self.differs(StatusKey {
            estop: status.estop.as_deref(),
            deadman: status.deadman,
            source: status.source.as_deref(),
            link: status.link,
            firmware: status.firmware.as_deref(),
        })
    }

    /// [`StatusPacer::would_change`] without building a status (no allocation: the bridge
    /// asks on every step).
    pub fn differs(&self, key: StatusKey<'_>) -> bool {
        self.last.as_ref().is_none_or(|l| {
            key != StatusKey {
                estop: l.estop.as_deref(),
                deadman: l.deadman,
                source: l.source.as_deref(),
                link: l.link,
                firmware: l.firmware.as_deref(),
            }
        })
    }

    /// Whether `status` must be published at `now_s`; if so it counts as published.
    pub fn due(&mut self, status: &BridgeStatus, now_s: f64) -> bool {
        if self.would_change(status) || now_s >= self.last_s + self.period_s {
            self.last_s = now_s;
            self.last = Some(status.clone());
            true
        } else {
            false
        }
    }

    /// When the next periodic status is due, seconds.
    pub fn next_due_s(&self) -> f64 {
        self.last_s + self.period_s
    }
}

#[cfg(test)]
mod tests;
