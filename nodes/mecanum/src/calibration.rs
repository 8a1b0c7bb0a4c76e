//! Wheel calibration, seed eq. (1): `omega = gain * duty` if `|duty| > dead_zone`, else 0.

use serde::{Deserialize, Serialize};

/// The largest duty the MegaPi firmware accepts.
pub const MEGAPI_MAX_DUTY: i16 = 255;

/// One wheel's response to the MegaPi duty (its signed PWM command).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WheelCalibration {
    /// rad/s per duty unit (seed: 14.1124 / 100 = 0.141124).
    pub gain_rad_s_per_duty: f64,
    /// Duties with |duty| <= this do not turn the wheel (seed: s0).
    pub dead_zone_duty: f64,
}

/// What to do with a nonzero request that falls inside the dead zone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeadZoneMode {
    /// Raise it to the first duty that turns the wheel, so small corrections still move.
    #[default]
    Boost,
    /// Send zero: the wheel would not turn anyway.
    Zero,
}

impl WheelCalibration {
    pub const SEED: WheelCalibration =
        WheelCalibration { gain_rad_s_per_duty: 14.1124 / 100.0, dead_zone_duty: 0.0 };

    /// Wheel speed for an integer duty, rad/s.
    pub fn omega(&self, duty: i16) -> f64 {
        if f64::from(duty).abs() > self.dead_zone_duty {
            self.gain_rad_s_per_duty * f64::from(duty)
        } else {
            0.0
        }
    }

    /// The (real-valued, unsaturated) duty whose linear model gives `omega_rad_s`.
    pub fn duty_for(&self, omega_rad_s: f64) -> f64 {
        omega_rad_s / self.gain_rad_s_per_duty
    }

    /// The smallest positive integer duty that turns the wheel.
    pub fn first_turning_duty(&self) -> i16 {
        (self.dead_zone_duty.max(0.0).floor() as i16).saturating_add(1)
    }

    /// Rounds a real duty to the integer the MegaPi gets, applying the dead-zone mode and the
    /// `max_duty` limit (callers saturate first; this clamp only guards rounding).
    pub fn quantise(&self, duty: f64, mode: DeadZoneMode, max_duty: i16) -> i16 {
        let max = f64::from(max_duty);
        let rounded = duty.round().clamp(-max, max) as i16;
        if rounded == 0 || f64::from(rounded).abs() > self.dead_zone_duty {
            return rounded;
        }
        match mode {
            DeadZoneMode::Zero => 0,
            DeadZoneMode::Boost => rounded.signum() * self.first_turning_duty().min(max_duty),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAL: WheelCalibration =
        WheelCalibration { gain_rad_s_per_duty: 0.14, dead_zone_duty: 30.0 };

    #[test]
    fn dead_zone_is_strict() {
        assert_eq!(CAL.omega(30), 0.0);
        assert_eq!(CAL.omega(-30), 0.0);
        assert!((CAL.omega(31) - 4.34).abs() < 1e-12);
        assert!((CAL.omega(-100) + 14.0).abs() < 1e-12);
        assert_eq!(CAL.first_turning_duty(), 31);
    }

    #[test]
    fn quantise_boosts_or_zeroes_inside_the_dead_zone() {
        assert_eq!(CAL.quantise(12.4, DeadZoneMode::Boost, 255), 31);
        assert_eq!(CAL.quantise(-12.4, DeadZoneMode::Boost, 255), -31);
        assert_eq!(CAL.quantise(12.4, DeadZoneMode::Zero, 255), 0);
        assert_eq!(CAL.quantise(0.4, DeadZoneMode::Boost, 255), 0);
        assert_eq!(CAL.quantise(99.5, DeadZoneMode::Boost, 255), 100);
        assert_eq!(CAL.quantise(400.0, DeadZoneMode::Boost, 255), 255);
        let fractional = WheelCalibration { dead_zone_duty: 30.5, ..CAL };
        assert_eq!(fractional.first_turning_duty(), 31);
    }

    #[test]
    fn seed_gain_is_the_inverse_of_calibration_parameters() {
        let seed_calibration_parameters = 100.0 / 14.1124;
        assert!((WheelCalibration::SEED.duty_for(1.0) - seed_calibration_parameters).abs() < 1e-12);
    }
}
