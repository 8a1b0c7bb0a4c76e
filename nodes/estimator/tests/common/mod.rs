//! Test support shared by the estimator's test files: a wheel-state publisher.

#![allow(dead_code)]

use omni_mecanum::Geometry;
use omni_protocol::{Header, Twist2, WheelState};

pub const G: Geometry = Geometry::SEED;

/// A publisher of wheel states as the bridge is one: its angles integrate every omega it held
/// (`hold`) whether or not it published them.
#[derive(Default)]
pub struct Wheels {
    pub seq: u64,
    pub omega: [f64; 4],
    pub angle_rad: [f64; 4],
    pub t: Option<f64>,
}

impl Wheels {
    /// Holds `body`'s wheel speeds from `t` on, without publishing.
    pub fn hold(&mut self, body: Twist2, t: f64) {
        if let Some(t0) = self.t
            && t > t0
        {
            for (a, w) in self.angle_rad.iter_mut().zip(self.omega) {
                *a += w * (t - t0);
            }
        }
        if t.is_finite() {
            self.t = Some(t);
        }
        self.omega = G.inverse(body);
    }

    /// Holds `body` from `t` on and publishes that.
    pub fn sample(&mut self, body: Twist2, t: f64) -> WheelState {
        self.hold(body, t);
        self.seq += 1;
        WheelState {
            header: Header::new(self.seq, 0),
            omega: self.omega,
            duty: [0; 4],
            angle_rad: self.angle_rad,
        }
    }
}
