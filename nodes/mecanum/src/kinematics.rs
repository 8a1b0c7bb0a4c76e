//! Mecanum kinematics (seed eq. 2 and 4), wheel order fl, fr, rl, rr.

use nalgebra::{Matrix3x4, Matrix4x3, Vector3, Vector4};
use omni_protocol::Twist2;
use serde::{Deserialize, Serialize};

/// The two lengths the seed's model needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Wheel radius r, metres (seed: 0.0305).
    pub wheel_radius_m: f64,
    /// lx + ly: half the track plus half the wheelbase, metres (seed: 0.1354).
    pub lx_plus_ly_m: f64,
}

impl Geometry {
    /// The seed robot.
    pub const SEED: Geometry = Geometry { wheel_radius_m: 0.0305, lx_plus_ly_m: 0.1354 };

    /// Seed eq. (4): body twist -> wheel angular velocities, rad/s.
    pub fn inverse_matrix(&self) -> Matrix4x3<f64> {
        let l = self.lx_plus_ly_m;
        #[rustfmt::skip]
        let m = Matrix4x3::new(
            1.0, -1.0, -l,
            1.0,  1.0,  l,
            1.0,  1.0, -l,
            1.0, -1.0,  l,
        );
        m / self.wheel_radius_m
    }

    /// Seed eq. (2): wheel angular velocities -> body twist (the pseudo-inverse of eq. 4).
    pub fn forward_matrix(&self) -> Matrix3x4<f64> {
        let k = 1.0 / self.lx_plus_ly_m;
        #[rustfmt::skip]
        let m = Matrix3x4::new(
             1.0, 1.0,  1.0, 1.0,
            -1.0, 1.0,  1.0, -1.0,
            -k,   k,   -k,   k,
        );
        m * (self.wheel_radius_m / 4.0)
    }

    /// Body twist -> wheel omegas (rad/s), order fl, fr, rl, rr.
    pub fn inverse(&self, body: Twist2) -> [f64; 4] {
        let w = self.inverse_matrix() * Vector3::new(body.vx, body.vy, body.wz);
        [w[0], w[1], w[2], w[3]]
    }

    /// Wheel omegas (rad/s) -> body twist. For omegas no rigid motion can produce (wheels
    /// fighting each other), this is the least-squares twist.
    pub fn forward(&self, omega: [f64; 4]) -> Twist2 {
        let t = self.forward_matrix() * Vector4::from(omega);
        Twist2::new(t[0], t[1], t[2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn forward_inverts_inverse(vx in -2.0f64..2.0, vy in -2.0f64..2.0, wz in -5.0f64..5.0,
                                   r in 0.01f64..0.2, l in 0.05f64..0.5) {
            let g = Geometry { wheel_radius_m: r, lx_plus_ly_m: l };
            let t = g.forward(g.inverse(Twist2::new(vx, vy, wz)));
            prop_assert!((t.vx - vx).abs() < 1e-9);
            prop_assert!((t.vy - vy).abs() < 1e-9);
            prop_assert!((t.wz - wz).abs() < 1e-9);
        }
    }

    #[test]
    fn pure_motions_spin_the_wheels_as_the_seed_says() {
        let g = Geometry::SEED;
        let r = g.wheel_radius_m;
        let close = |a: [f64; 4], b: [f64; 4]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        // Forward: all four wheels the same way.
        assert!(close(g.inverse(Twist2::new(0.3, 0.0, 0.0)), [0.3 / r; 4]));
        // Left strafe: fl and rr backward, fr and rl forward.
        let s = g.inverse(Twist2::new(0.0, 0.3, 0.0));
        assert!(close(s, [-0.3 / r, 0.3 / r, 0.3 / r, -0.3 / r]));
        // Counter-clockwise turn: left wheels backward.
        let w = g.inverse(Twist2::new(0.0, 0.0, 1.0));
        let k = g.lx_plus_ly_m / r;
        assert!(close(w, [-k, k, -k, k]));
    }

    #[test]
    fn forward_matrix_is_pseudo_inverse() {
        let g = Geometry::SEED;
        let product = g.forward_matrix() * g.inverse_matrix();
        assert!((product - nalgebra::Matrix3::identity()).abs().max() < 1e-12);
    }
}
