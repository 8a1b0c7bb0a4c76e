//! The safety gate between commands and the wheels: the core of the motor bridge, and the same
//! code in the simulator that stands in for it, so both obey commands identically.
//!
//! It holds the newest command only, refuses non-finite and absurd twists (zeroing the wheels),
//! stops everything when commands stop arriving (deadman), and latches an e-stop until an
//! explicit release. Time is passed in (seconds on the caller's monotonic clock); no clock is
//! read here.

use omni_protocol::{Twist2, Wheel};
use thiserror::Error;

use crate::drive::{DriveError, DriveModel, DriveOutput};
use crate::robot::Safety;

/// Why the wheels are doing what they do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GateState {
    /// No command received since start (or since the last deadman stop).
    Idle,
    /// Obeying the newest command.
    Driving,
    /// The newest command is older than the command timeout: all wheels zero.
    Deadman,
    /// E-stop latched: all wheels zero until released.
    EStopped,
    /// The newest command was refused: all wheels zero until a good one arrives.
    Rejected,
}

/// A command the gate refused; the wheels were zeroed.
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
}

#[derive(Debug, Clone)]
pub struct SafetyGate {
    model: DriveModel,
    safety: Safety,
    allow_calibration: bool,
    estop: Option<String>,
    last_command_s: Option<f64>,
    current: DriveOutput,
    state: GateState,
}

impl SafetyGate {
    pub fn new(model: DriveModel, safety: Safety) -> Self {
        Self {
            model,
            safety,
            allow_calibration: false,
            estop: None,
            last_command_s: None,
            current: DriveOutput::STOP,
            state: GateState::Idle,
        }
    }

    /// Accept `cmd/wheel_duty` (calibration sweeps).
    pub fn allow_calibration(mut self, allow: bool) -> Self {
        self.allow_calibration = allow;
        self
    }

    pub fn model(&self) -> &DriveModel {
        &self.model
    }

    pub fn state(&self) -> GateState {
        self.state
    }

    /// A new body twist, received at `now_s`.
    pub fn on_twist(&mut self, twist: Twist2, now_s: f64) -> Result<(), GateError> {
        self.check_estop()?;
        let out = self.check_twist(twist).and_then(|()| Ok(self.model.drive(twist)?));
        self.accept(out, now_s)
    }

    /// A raw duty for one wheel, the others stopped (calibration only).
    pub fn on_wheel_duty(&mut self, wheel: Wheel, duty: i16, now_s: f64) -> Result<(), GateError> {
        self.check_estop()?;
        let out = if self.allow_calibration {
            Ok(self.model.single_wheel(wheel, duty))
        } else {
            Err(GateError::CalibrationNotAllowed)
        };
        self.accept(out, now_s)
    }

    /// Engage (latches, zeroes at once) or release (the wheels stay at zero until the next
    /// command).
    pub fn on_estop(&mut self, engaged: bool, reason: &str) {
        if engaged {
            self.estop = Some(reason.to_owned());
            self.stop(GateState::EStopped);
        } else if self.estop.take().is_some() {
            self.last_command_s = None;
            self.stop(GateState::Idle);
        }
    }

    pub fn estop_engaged(&self) -> bool {
        self.estop.is_some()
    }

    /// What the wheels must do at `now_s`: the newest command, or zero once it is older than
    /// the command timeout.
    pub fn output(&mut self, now_s: f64) -> DriveOutput {
        if self.state == GateState::Driving
            && let Some(t) = self.last_command_s
            && now_s - t > self.safety.command_timeout_s
        {
            self.stop(GateState::Deadman);
        }
        self.current
    }

    /// Whether [`SafetyGate::output`] at `now_s` would be all zero, without changing anything.
    pub fn stopped_at(&self, now_s: f64) -> bool {
        self.current.duty == [0; 4] || self.deadline_s().is_some_and(|d| now_s > d)
    }

    /// When the deadman will fire if no command arrives, for a shell that sleeps until then.
    pub fn deadline_s(&self) -> Option<f64> {
        match self.state {
            GateState::Driving => self.last_command_s.map(|t| t + self.safety.command_timeout_s),
            _ => None,
        }
    }

    fn check_estop(&mut self) -> Result<(), GateError> {
        match &self.estop {
            Some(reason) => Err(GateError::EStopped(reason.clone())),
            None => Ok(()),
        }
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

    fn accept(&mut self, out: Result<DriveOutput, GateError>, now_s: f64) -> Result<(), GateError> {
        match out {
            Ok(out) => {
                self.current = out;
                self.last_command_s = Some(now_s);
                self.state = GateState::Driving;
                Ok(())
            }
            Err(e) => {
                self.stop(GateState::Rejected);
                Err(e)
            }
        }
    }

    fn stop(&mut self, state: GateState) {
        self.current = DriveOutput::STOP;
        self.state = state;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::RobotConfig;

    fn gate() -> SafetyGate {
        let robot = RobotConfig::seed();
        SafetyGate::new(robot.drive_model(), robot.safety)
    }

    #[test]
    fn deadman_zeroes_after_the_timeout() {
        let mut g = gate();
        assert_eq!(g.output(0.0), DriveOutput::STOP);
        g.on_twist(Twist2::new(0.2, 0.0, 0.0), 1.0).unwrap();
        assert_ne!(g.output(1.29).duty, [0; 4]);
        assert_eq!(g.deadline_s(), Some(1.3));
        assert!(!g.stopped_at(1.29) && g.stopped_at(1.31));
        assert_eq!(g.output(1.31), DriveOutput::STOP);
        assert_eq!(g.state(), GateState::Deadman);
        g.on_twist(Twist2::new(0.2, 0.0, 0.0), 2.0).unwrap();
        assert_eq!(g.state(), GateState::Driving);
    }

    #[test]
    fn estop_latches_until_released() {
        let mut g = gate();
        g.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.0).unwrap();
        g.on_estop(true, "test");
        assert_eq!(g.output(0.01), DriveOutput::STOP);
        assert!(matches!(
            g.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.02),
            Err(GateError::EStopped(_))
        ));
        assert_eq!(g.output(0.03), DriveOutput::STOP);
        g.on_estop(false, "");
        assert_eq!(g.output(0.04), DriveOutput::STOP);
        g.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.05).unwrap();
        assert_ne!(g.output(0.06).duty, [0; 4]);
    }

    #[test]
    fn bad_twists_zero_the_wheels() {
        let mut g = gate();
        g.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.0).unwrap();
        for bad in [
            Twist2::new(f64::NAN, 0.0, 0.0),
            Twist2::new(0.0, f64::INFINITY, 0.0),
            Twist2::new(3.0, 0.0, 0.0),
            Twist2::new(0.0, 0.0, -50.0),
        ] {
            g.on_twist(Twist2::new(0.2, 0.0, 0.0), 0.0).unwrap();
            assert!(g.on_twist(bad, 0.1).is_err(), "{bad:?}");
            assert_eq!(g.output(0.1), DriveOutput::STOP);
            assert_eq!(g.state(), GateState::Rejected);
        }
    }

    #[test]
    fn raw_duties_need_calibration_mode() {
        let mut g = gate();
        assert_eq!(
            g.on_wheel_duty(Wheel::FrontLeft, 80, 0.0),
            Err(GateError::CalibrationNotAllowed)
        );
        let mut g = gate().allow_calibration(true);
        g.on_wheel_duty(Wheel::FrontLeft, 80, 0.0).unwrap();
        assert_eq!(g.output(0.1).duty, [80, 0, 0, 0]);
        assert_eq!(g.output(0.5).duty, [0; 4], "the deadman covers raw duties too");
    }
}
