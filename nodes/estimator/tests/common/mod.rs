//! Test support shared by the estimator's test files: a wheel-state publisher, tags and an
//! exact camera.

#![allow(dead_code)]

use omni_estimator::Measurement;
use omni_landmarks::{CameraMount, Landmark, incidence_rad, observe};
use omni_mecanum::Geometry;
use omni_protocol::{Header, Pose2, Twist2, WheelState};

pub const G: Geometry = Geometry::SEED;

/// The camera 8 cm ahead of the centre, looking forward.
pub const MOUNT: CameraMount = CameraMount { x_m: 0.08, y_m: 0.0, yaw_rad: 0.0 };

/// A 16 cm tag.
pub fn tag(id: u32, x_m: f64, y_m: f64, yaw_rad: f64) -> Landmark {
    Landmark { id, x_m, y_m, yaw_rad, size_m: 0.16 }
}

/// What an exact camera on [`MOUNT`] sees from `truth`: the tags within 70 deg of face-on,
/// 35 deg of the optical axis and 0.15-2.5 m.
pub fn view(truth: Pose2, tags: &[Landmark]) -> Vec<Measurement> {
    tags.iter()
        .filter(|l| incidence_rad(truth, MOUNT, l) < 70f64.to_radians())
        .map(|l| Measurement { id: l.id, obs: observe(truth, MOUNT, l), sigma: [0.0; 3] })
        .filter(|m| {
            m.obs.bearing_rad.abs() < 35f64.to_radians() && (0.15..2.5).contains(&m.obs.range_m)
        })
        .collect()
}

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
