//! What the bridge reports on `state/wheels`, and the odometer of cumulative wheel angles it
//! keeps for it.

use omni_mecanum::DriveOutput;

/// What the four wheels are told: published on `state/wheels`. Kinematic sign convention,
/// order fl, fr, rl, rr (the wiring signs exist only on the wire).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelReport {
    pub duty: [i16; 4],
    /// The wheel speeds those duties mean under the calibration, rad/s.
    pub omega: [f64; 4],
    /// Cumulative wheel angles since the bridge started, rad: every update written counts.
    pub angle_rad: [f64; 4],
}

impl WheelReport {
    pub const STOP: WheelReport =
        WheelReport { duty: [0; 4], omega: [0.0; 4], angle_rad: [0.0; 4] };

    pub(super) fn of(out: &DriveOutput) -> Self {
        Self { duty: out.duty, omega: out.omega, angle_rad: [0.0; 4] }
    }
}

/// Cumulative wheel angles: the omegas in force integrated over time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Odometer {
    pub(super) angle_rad: [f64; 4],
    pub(super) at_s: f64,
    pub(super) omega: [f64; 4],
    /// The omegas before the last [`Odometer::hold`].
    pub(super) previous: [f64; 4],
}

impl Odometer {
    pub(super) fn at(&self, now_s: f64) -> [f64; 4] {
        let dt = (now_s - self.at_s).max(0.0);
        std::array::from_fn(|i| self.angle_rad[i] + self.omega[i] * dt)
    }

    /// From `now_s` on the wheels turn at `omega`.
    pub(super) fn hold(&mut self, now_s: f64, omega: [f64; 4]) {
        self.angle_rad = self.at(now_s);
        self.at_s = self.at_s.max(now_s);
        self.previous = self.omega;
        self.omega = omega;
    }

    /// The last change took effect at `done_s`, not when it was decided: until then the
    /// wheels kept the previous omegas.
    pub(super) fn retime(&mut self, done_s: f64) {
        if done_s > self.at_s {
            for (a, w) in self.angle_rad.iter_mut().zip(self.previous) {
                *a += w * (done_s - self.at_s);
            }
            self.at_s = done_s;
        }
    }
}
