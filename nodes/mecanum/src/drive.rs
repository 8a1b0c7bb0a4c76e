//! Body twist -> four MegaPi duties: the one drive mapping, used by the motor bridge on the robot
//! and by the simulator in its place.

use omni_protocol::{Twist2, Wheel};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::calibration::{DeadZoneMode, WheelCalibration};
use crate::kinematics::Geometry;

/// Where a wheel's motor is plugged in on the MegaPi, and whether it is mounted reversed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MotorWiring {
    /// MegaPi motor port: 1-4 or 9-12.
    pub port: u8,
    /// +1, or -1 when a positive duty turns the wheel backward.
    pub sign: i8,
}

/// The robot as the drive mapping sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveModel {
    pub geometry: Geometry,
    /// Per wheel, order fl, fr, rl, rr.
    pub calibration: [WheelCalibration; 4],
    pub wiring: [MotorWiring; 4],
    /// The largest |duty| sent, at most 255.
    pub max_duty: i16,
    pub dead_zone_mode: DeadZoneMode,
}

/// What the wheels are told, and what that means.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput {
    /// Integer duty per wheel (kinematic sign convention, before wiring signs).
    pub duty: [i16; 4],
    /// The omega each wheel really turns at for `duty` under this model: after rounding, dead
    /// zone and saturation. This is what the estimator integrates.
    pub omega: [f64; 4],
    /// The common factor (<= 1) all four wheels were scaled by to stay within `max_duty`.
    pub scale: f64,
}

impl DriveOutput {
    pub const STOP: DriveOutput = DriveOutput { duty: [0; 4], omega: [0.0; 4], scale: 1.0 };
}

/// The slowest body motion a drive carries out ([`DriveModel::slowest`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Slowest {
    /// Forward (or sideways: the same four wheels), m/s.
    pub linear_m_s: f64,
    /// In place, rad/s.
    pub angular_rad_s: f64,
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum DriveError {
    #[error("twist has a non-finite component: vx={vx} vy={vy} wz={wz}")]
    NonFinite { vx: f64, vy: f64, wz: f64 },
}

impl DriveModel {
    /// Maps a body twist to duties. Saturation scales all four wheels by one factor, keeping the
    /// direction of motion; it never clips one wheel alone.
    pub fn drive(&self, body: Twist2) -> Result<DriveOutput, DriveError> {
        if !body.is_finite() {
            return Err(DriveError::NonFinite { vx: body.vx, vy: body.vy, wz: body.wz });
        }
        let omega = self.geometry.inverse(body);
        let mut wanted = [0.0; 4];
        for i in 0..4 {
            wanted[i] = self.calibration[i].duty_for(omega[i]);
        }
        let peak = wanted.iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let scale =
            if peak > f64::from(self.max_duty) { f64::from(self.max_duty) / peak } else { 1.0 };
        let mut duty = [0i16; 4];
        for i in 0..4 {
            duty[i] =
                self.calibration[i].quantise(wanted[i] * scale, self.dead_zone_mode, self.max_duty);
        }
        Ok(DriveOutput { duty, omega: self.omega_of(duty), scale })
    }

    /// One wheel alone at a raw duty (calibration sweeps): the others are stopped.
    pub fn single_wheel(&self, wheel: Wheel, duty: i16) -> DriveOutput {
        let mut d = [0i16; 4];
        d[wheel.index()] = duty.clamp(-self.max_duty, self.max_duty);
        DriveOutput { duty: d, omega: self.omega_of(d), scale: 1.0 }
    }

    /// The omegas four duties mean under this model's calibration.
    pub fn omega_of(&self, duty: [i16; 4]) -> [f64; 4] {
        std::array::from_fn(|i| self.calibration[i].omega(duty[i]))
    }

    /// The slowest motion the drive carries out, forward (m/s) and in place (rad/s): every wheel
    /// at its first turning duty. A smaller request is raised to it (`boost`) or sent as zero
    /// (`zero`), so nothing moves the robot less than this does in one command period. With the
    /// dead zones of 0 that robot.toml ships with it is one duty step; calibrated, the dead zone.
    pub fn slowest(&self) -> Slowest {
        let along = |unit: Twist2| {
            let omega = self.geometry.inverse(unit);
            let duty = std::array::from_fn(|i| {
                (omega[i].signum() as i16) * self.calibration[i].first_turning_duty()
            });
            self.geometry.forward(self.omega_of(duty))
        };
        Slowest {
            linear_m_s: along(Twist2::new(1.0, 0.0, 0.0)).vx.abs(),
            angular_rad_s: along(Twist2::new(0.0, 0.0, 1.0)).wz.abs(),
        }
    }

    /// (MegaPi port, duty on the wire) per wheel: the wiring signs applied.
    pub fn motor_commands(&self, duty: [i16; 4]) -> [(u8, i16); 4] {
        std::array::from_fn(|i| (self.wiring[i].port, duty[i] * i16::from(self.wiring[i].sign)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(dead_zone: f64) -> DriveModel {
        DriveModel {
            geometry: Geometry::SEED,
            calibration: [WheelCalibration { dead_zone_duty: dead_zone, ..WheelCalibration::SEED };
                4],
            wiring: [
                MotorWiring { port: 3, sign: -1 },
                MotorWiring { port: 2, sign: 1 },
                MotorWiring { port: 11, sign: -1 },
                MotorWiring { port: 10, sign: 1 },
            ],
            max_duty: 255,
            dead_zone_mode: DeadZoneMode::Boost,
        }
    }

    #[test]
    fn the_slowest_motion_is_one_duty_step_or_the_dead_zone() {
        // Uncalibrated (dead zone 0): one duty on every wheel.
        let one = model(0.0).slowest();
        let omega = WheelCalibration::SEED.gain_rad_s_per_duty;
        assert!((one.linear_m_s - omega * 0.0305).abs() < 1e-12);
        assert!((one.angular_rad_s - omega * 0.0305 / 0.1354).abs() < 1e-12);
        // A dead zone of 14.5: duty 15, and the smallest request turns the robot that fast.
        let m = model(14.5);
        let s = m.slowest();
        assert!((s.angular_rad_s - 15.0 * one.angular_rad_s).abs() < 1e-12);
        // 0.05 rad/s is 1.6 duty on each wheel: boosted to 15.
        let boosted = m.drive(Twist2::new(0.0, 0.0, 0.05)).unwrap();
        assert!((m.geometry.forward(boosted.omega).wz - s.angular_rad_s).abs() < 1e-12);
    }

    #[test]
    fn saturation_keeps_the_direction_of_motion() {
        let m = model(0.0);
        let fast = Twist2::new(2.0, 1.0, 3.0);
        let out = m.drive(fast).unwrap();
        assert!(out.scale < 1.0);
        assert_eq!(out.duty.iter().map(|d| d.abs()).max(), Some(255));
        // The resulting body twist is parallel to the request.
        let t = m.geometry.forward(out.omega);
        let k = t.vx / fast.vx;
        assert!((t.vy / fast.vy - k).abs() < 0.01 && (t.wz / fast.wz - k).abs() < 0.01, "{t:?}");
    }

    #[test]
    fn omegas_are_what_the_wheels_really_do() {
        let m = model(20.0);
        let out = m.drive(Twist2::new(0.01, 0.0, 0.0)).unwrap();
        // 0.01 m/s needs duty 2.3: inside the dead zone, boosted to 21.
        assert_eq!(out.duty, [21; 4]);
        assert!((out.omega[0] - 21.0 * 0.141124).abs() < 1e-12);
        let zero = DriveModel { dead_zone_mode: DeadZoneMode::Zero, ..m };
        assert_eq!(zero.drive(Twist2::new(0.01, 0.0, 0.0)).unwrap().omega, [0.0; 4]);
    }

    #[test]
    fn non_finite_twists_are_errors() {
        let m = model(0.0);
        assert!(m.drive(Twist2::new(f64::NAN, 0.0, 0.0)).is_err());
        assert!(m.drive(Twist2::new(0.0, f64::INFINITY, 0.0)).is_err());
    }

    #[test]
    fn wiring_signs_apply_only_on_the_wire() {
        let m = model(0.0);
        assert_eq!(m.motor_commands([50, 50, 50, 50]), [(3, -50), (2, 50), (11, -50), (10, 50)]);
        assert_eq!(m.single_wheel(Wheel::RearLeft, 300).duty, [0, 0, 255, 0]);
    }
}
