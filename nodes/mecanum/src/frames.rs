//! World <-> body frame (seed eq. 3). The body frame is x forward, y left; theta is the body's
//! heading in the world.

use omni_protocol::Twist2;

/// A world-frame velocity expressed in the body frame of a robot with heading `theta_rad`.
pub fn world_to_body(theta_rad: f64, world: Twist2) -> Twist2 {
    let (s, c) = theta_rad.sin_cos();
    Twist2::new(c * world.vx + s * world.vy, -s * world.vx + c * world.vy, world.wz)
}

/// A body-frame velocity expressed in the world frame.
pub fn body_to_world(theta_rad: f64, body: Twist2) -> Twist2 {
    let (s, c) = theta_rad.sin_cos();
    Twist2::new(c * body.vx - s * body.vy, s * body.vx + c * body.vy, body.wz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn facing_world_y_moving_world_y_is_body_forward() {
        let b = world_to_body(FRAC_PI_2, Twist2::new(0.0, 1.0, 0.3));
        assert!((b.vx - 1.0).abs() < 1e-12 && b.vy.abs() < 1e-12 && b.wz == 0.3);
    }

    #[test]
    fn round_trip() {
        for i in 0..32 {
            let theta = -4.0 + i as f64 * 0.27;
            let w = Twist2::new(0.2, -0.7, 0.1);
            let back = body_to_world(theta, world_to_body(theta, w));
            assert!((back.vx - w.vx).abs() < 1e-12 && (back.vy - w.vy).abs() < 1e-12);
        }
    }
}
