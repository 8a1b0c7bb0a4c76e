//! The safety gate between commands and the wheels: the core of the motor bridge, and the same
//! code in the simulator that stands in for it, so both obey commands identically.
//!
//! * **Sources, ranked.** Each command source (`teleop`, `controller`, `robot.toml`
//!   `[sources]`) has a slot holding its newest command and when it came. The wheels do what the
//!   highest-priority source whose command is younger than its timeout says; when it falls
//!   silent, the next fresh one takes over. Never a mix.
//! * **Refusals stop.** A non-finite or absurd twist (or one that did not decode) is that source
//!   commanding zero.
//! * **Deadman.** No source fresh: all wheels zero.
//! * **E-stop.** Latches zero until an explicit release; a release leaves the wheels at zero
//!   until a new command.
//!
//! Time is passed in (seconds on the caller's monotonic clock); no clock is read here.

use std::collections::BTreeMap;

use omni_protocol::{Twist2, Wheel};
use thiserror::Error;

use crate::drive::{DriveError, DriveModel, DriveOutput};
use crate::robot::{Safety, SourceConfig};

/// Why the wheels are doing what they do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GateState {
    /// No command received since start (or since a release).
    Idle,
    /// Obeying a source's newest command.
    Driving,
    /// Every source fell silent (older than its timeout): all wheels zero.
    Deadman,
    /// E-stop latched: all wheels zero until released.
    EStopped,
    /// The obeyed source's newest command was refused: all wheels zero until a good one.
    Rejected,
}

/// A command the gate refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GateError {
    #[error(transparent)]
    NonFinite(#[from] DriveError),
    #[error(
        "twist vx={vx} vy={vy} wz={wz} is beyond the sanity bound (|v| <= {max_speed} m/s, |wz| <= {max_wz} rad/s)"
    )]
    Absurd { vx: f64, vy: f64, wz: f64, max_speed: f64, max_wz: f64 },
    #[error("e-stop engaged ({0}): command ignored until released")]
    EStopped(String),
    #[error("raw wheel duties are refused: start the bridge with --allow-calibration")]
    CalibrationNotAllowed,
    #[error("command source {name:?} is not in robot.toml's [sources] ({known})")]
    UnknownSource { name: String, known: String },
    #[error("undecodable command from {name:?}: {detail}")]
    Undecodable { name: String, detail: String },
}

/// The source raw wheel duties (calibration) count as: above every configured one.
pub const CALIBRATION_SOURCE: &str = "calibration";

#[derive(Debug, Clone)]
struct Slot {
    name: String,
    priority: u32,
    timeout_s: f64,
    /// When the newest command came; `None`: none since start or the last release.
    last_s: Option<f64>,
    /// What it commands (zero when its newest command was refused).
    out: DriveOutput,
    refused: bool,
}

impl Slot {
    fn fresh_at(&self, now_s: f64) -> bool {
        self.last_s.is_some_and(|t| now_s - t <= self.timeout_s)
    }
}

#[derive(Debug, Clone)]
pub struct SafetyGate {
    model: DriveModel,
    safety: Safety,
    allow_calibration: bool,
    estop: Option<String>,
    /// Highest priority first.
    slots: Vec<Slot>,
    /// The slot obeyed at the last [`SafetyGate::output`].
    obeyed: Option<usize>,
    current: DriveOutput,
    state: GateState,
    refused: u64,
    last_refusal: Option<String>,
}

impl SafetyGate {
    /// A gate for `sources` (`robot.toml` `[sources]`).
    pub fn new(
        model: DriveModel,
        safety: Safety,
        sources: &BTreeMap<String, SourceConfig>,
    ) -> Self {
        let mut slots: Vec<Slot> = sources
            .iter()
            .map(|(name, s)| Slot {
                name: name.clone(),
                priority: s.priority,
                timeout_s: s.timeout_s.unwrap_or(safety.command_timeout_s),
                last_s: None,
                out: DriveOutput::STOP,
                refused: false,
            })
            .collect();
        slots.sort_by_key(|s| std::cmp::Reverse(s.priority));
        Self {
            model,
            safety,
            allow_calibration: false,
            estop: None,
            slots,
            obeyed: None,
            current: DriveOutput::STOP,
            state: GateState::Idle,
            refused: 0,
            last_refusal: None,
        }
    }

    /// Accept `cmd/wheel_duty` (calibration sweeps), as the highest-ranked source.
    pub fn allow_calibration(mut self, allow: bool) -> Self {
        self.allow_calibration = allow;
        if allow && !self.slots.iter().any(|s| s.name == CALIBRATION_SOURCE) {
            self.slots.insert(
                0,
                Slot {
                    name: CALIBRATION_SOURCE.to_owned(),
                    priority: u32::MAX,
                    timeout_s: self.safety.command_timeout_s,
                    last_s: None,
                    out: DriveOutput::STOP,
                    refused: false,
                },
            );
        }
        self
    }

    pub fn model(&self) -> &DriveModel {
        &self.model
    }

    pub fn state(&self) -> GateState {
        self.state
    }

    /// A body twist from `source`, received at `now_s`. Refused (absurd, non-finite): that
    /// source commands zero.
    pub fn on_twist(&mut self, source: &str, twist: Twist2, now_s: f64) -> Result<(), GateError> {
        if source == CALIBRATION_SOURCE {
            // Its slot is for cmd/wheel_duty, ranked above everything: no twist may take it.
            let known = self.sources().collect::<Vec<_>>().join(", ");
            return Err(self.refuse(GateError::UnknownSource { name: source.to_owned(), known }));
        }
        let slot = self.slot(source)?;
        let out = self.check_twist(twist).and_then(|()| Ok(self.model.drive(twist)?));
        self.accept(slot, out, now_s)
    }

    /// A sample on `source`'s key that did not decode: that source commands zero.
    pub fn on_undecodable(&mut self, source: &str, detail: &str, now_s: f64) -> GateError {
        let err = GateError::Undecodable { name: source.to_owned(), detail: detail.to_owned() };
        match self.slot(source) {
            Ok(slot) => self.accept(slot, Err(err), now_s).unwrap_err(),
            Err(unknown) => unknown,
        }
    }

    /// A raw duty for one wheel, the others stopped (calibration only).
    pub fn on_wheel_duty(&mut self, wheel: Wheel, duty: i16, now_s: f64) -> Result<(), GateError> {
        if !self.allow_calibration {
            return Err(self.refuse(GateError::CalibrationNotAllowed));
        }
        let slot = self.slot(CALIBRATION_SOURCE)?;
        let out = Ok(self.model.single_wheel(wheel, duty));
        self.accept(slot, out, now_s)
    }

    /// Engages the e-stop (latches, zeroes at once). Whether it was not latched before. The
    /// reason shown is the newest engage's, so that a sender sees its own engage acknowledged
    /// (the state file keeps the first).
    pub fn engage(&mut self, reason: &str) -> bool {
        let first = self.estop.is_none();
        self.estop = Some(reason.to_owned());
        self.stop(GateState::EStopped);
        first
    }

    /// A twist on `cmd/twist` itself, which names no source (a client of the old schema):
    /// refused and counted, so that it is seen rather than silently ignored.
    pub fn on_unsourced(&mut self) -> GateError {
        self.refuse(GateError::Undecodable {
            name: String::new(),
            detail: "cmd/twist names no source: publish on cmd/twist/<source>".to_owned(),
        })
    }

    /// Releases the e-stop: the wheels stay at zero until a new command (every source's old
    /// command is forgotten). Whether it was latched.
    pub fn release(&mut self) -> bool {
        if self.estop.take().is_none() {
            return false;
        }
        for slot in &mut self.slots {
            slot.last_s = None;
        }
        self.obeyed = None;
        self.stop(GateState::Idle);
        true
    }

    /// Why the e-stop is latched.
    pub fn estop(&self) -> Option<&str> {
        self.estop.as_deref()
    }

    pub fn estop_engaged(&self) -> bool {
        self.estop.is_some()
    }

    /// What the wheels must do at `now_s`: the highest fresh source's command, or zero.
    pub fn output(&mut self, now_s: f64) -> DriveOutput {
        if self.estop.is_some() {
            return self.current;
        }
        let obeyed = self.arbitrate(now_s);
        if obeyed != self.obeyed || obeyed.is_none() {
            self.obeyed = obeyed;
            match obeyed {
                Some(i) => self.follow(i),
                None if matches!(self.state, GateState::Driving | GateState::Rejected) => {
                    self.stop(GateState::Deadman)
                }
                None => {}
            }
        }
        self.current
    }

    /// The source obeyed at the last [`SafetyGate::output`]; none while e-stopped.
    pub fn obeyed_source(&self) -> Option<&str> {
        if self.estop.is_some() {
            return None;
        }
        self.obeyed.map(|i| self.slots[i].name.as_str())
    }

    /// Whether [`SafetyGate::output`] at `now_s` would be all zero, without changing anything.
    pub fn stopped_at(&self, now_s: f64) -> bool {
        self.estop.is_some()
            || self.arbitrate(now_s).is_none_or(|i| self.slots[i].out.duty == [0; 4])
    }

    /// When the obeyed source's command runs out (the deadman, or control passing to the next
    /// source), for a shell that sleeps until then.
    pub fn deadline_s(&self) -> Option<f64> {
        if self.estop.is_some() {
            return None;
        }
        let slot = &self.slots[self.obeyed?];
        slot.last_s.map(|t| t + slot.timeout_s)
    }

    /// Commands refused since the start.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// Why the last command was refused.
    pub fn last_refusal(&self) -> Option<&str> {
        self.last_refusal.as_deref()
    }

    /// The configured source names, highest rank first.
    pub fn sources(&self) -> impl Iterator<Item = &str> {
        self.slots.iter().map(|s| s.name.as_str())
    }

    fn arbitrate(&self, now_s: f64) -> Option<usize> {
        self.slots.iter().position(|s| s.fresh_at(now_s))
    }

    fn slot(&mut self, source: &str) -> Result<usize, GateError> {
        if let Some(reason) = &self.estop {
            return Err(self.refuse(GateError::EStopped(reason.clone())));
        }
        match self.slots.iter().position(|s| s.name == source) {
            Some(i) => Ok(i),
            None => {
                let known = self.sources().collect::<Vec<_>>().join(", ");
                Err(self.refuse(GateError::UnknownSource { name: source.to_owned(), known }))
            }
        }
    }

    fn refuse(&mut self, e: GateError) -> GateError {
        self.refused += 1;
        self.last_refusal = Some(e.to_string());
        e
    }

    fn check_twist(&self, t: Twist2) -> Result<(), GateError> {
        let speed = t.vx.hypot(t.vy);
        if t.is_finite()
            && (speed > self.safety.max_speed_m_s || t.wz.abs() > self.safety.max_wz_rad_s)
        {
            return Err(GateError::Absurd {
                vx: t.vx,
                vy: t.vy,
                wz: t.wz,
                max_speed: self.safety.max_speed_m_s,
                max_wz: self.safety.max_wz_rad_s,
            });
        }
        Ok(())
    }

    fn accept(
        &mut self,
        i: usize,
        out: Result<DriveOutput, GateError>,
        now_s: f64,
    ) -> Result<(), GateError> {
        let slot = &mut self.slots[i];
        slot.last_s = Some(now_s);
        let result = match out {
            Ok(out) => {
                (slot.out, slot.refused) = (out, false);
                Ok(())
            }
            Err(e) => {
                (slot.out, slot.refused) = (DriveOutput::STOP, true);
                Err(self.refuse(e))
            }
        };
        // A new command from the obeyed source (or one above it) takes effect at once.
        self.obeyed = self.arbitrate(now_s);
        if let Some(o) = self.obeyed {
            self.follow(o);
        }
        result
    }

    fn follow(&mut self, i: usize) {
        let slot = &self.slots[i];
        self.current = slot.out;
        self.state = if slot.refused { GateState::Rejected } else { GateState::Driving };
    }

    fn stop(&mut self, state: GateState) {
        self.current = DriveOutput::STOP;
        self.state = state;
    }
}

#[cfg(test)]
mod tests;
