//! Planar rigid motion: the exact pose change under a constant body twist.

use std::f64::consts::{PI, TAU};

use omni_protocol::{Pose2, Twist2};

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(theta_rad: f64) -> f64 {
    let a = theta_rad.rem_euclid(TAU);
    if a > PI { a - TAU } else { a }
}

/// The pose reached from `pose` after moving with the constant body twist `body` for `dt_s`:
/// the SE(2) exponential, exact for any wz (the series form takes over as wz*dt -> 0, so
/// straight lines lose no precision). The returned heading is wrapped to (-pi, pi].
pub fn integrate_body_twist(pose: Pose2, body: Twist2, dt_s: f64) -> Pose2 {
    let dtheta = body.wz * dt_s;
    // s = sin(d)/d and c = (1 - cos d)/d, by series below 1e-4 rad where the quotients would
    // cancel catastrophically; the first omitted terms are below 1e-24.
    let (s, c) = if dtheta.abs() < 1e-4 {
        let d2 = dtheta * dtheta;
        (1.0 - d2 / 6.0 + d2 * d2 / 120.0, dtheta / 2.0 - dtheta * d2 / 24.0)
    } else {
        (dtheta.sin() / dtheta, (1.0 - dtheta.cos()) / dtheta)
    };
    // Displacement in the starting body frame.
    let dx_b = (body.vx * s - body.vy * c) * dt_s;
    let dy_b = (body.vx * c + body.vy * s) * dt_s;
    let (sin_t, cos_t) = pose.theta.sin_cos();
    Pose2::new(
        pose.x + cos_t * dx_b - sin_t * dy_b,
        pose.y + sin_t * dx_b + cos_t * dy_b,
        wrap_angle(pose.theta + dtheta),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn euler(mut pose: Pose2, body: Twist2, dt: f64, steps: usize) -> Pose2 {
        let h = dt / steps as f64;
        for _ in 0..steps {
            let (s, c) = pose.theta.sin_cos();
            pose.x += (c * body.vx - s * body.vy) * h;
            pose.y += (s * body.vx + c * body.vy) * h;
            pose.theta += body.wz * h;
        }
        pose.theta = wrap_angle(pose.theta);
        pose
    }

    #[test]
    fn agrees_with_100k_step_euler() {
        let cases = [
            (Pose2::new(0.0, 0.0, 0.0), Twist2::new(0.3, 0.0, 0.0)),
            (Pose2::new(1.0, -2.0, 0.7), Twist2::new(0.2, -0.1, 0.7)),
            (Pose2::new(-1.0, 1.0, 3.1), Twist2::new(-0.1, 0.25, -0.698)),
            (Pose2::new(0.0, 0.0, -1.0), Twist2::new(0.0, 0.0, 2.0)),
            (Pose2::new(0.5, 0.5, 0.0), Twist2::new(0.3, 0.1, 1e-9)),
        ];
        for (pose, body) in cases {
            let exact = integrate_body_twist(pose, body, 0.5);
            let reference = euler(pose, body, 0.5, 100_000);
            let err = ((exact.x - reference.x).powi(2) + (exact.y - reference.y).powi(2)).sqrt();
            assert!(err < 1e-6, "{pose:?} {body:?}: {err}");
            assert!(wrap_angle(exact.theta - reference.theta).abs() < 1e-9);
        }
    }

    #[test]
    fn full_circle_returns_home_on_the_right_circle() {
        // vx = 0.2 m/s, wz = 0.5 rad/s: a circle of radius 0.4 m centred at (0, 0.4).
        let body = Twist2::new(0.2, 0.0, 0.5);
        let mut pose = Pose2::default();
        let steps = 1000;
        let dt = TAU / 0.5 / steps as f64;
        for _ in 0..steps {
            pose = integrate_body_twist(pose, body, dt);
            let r = (pose.x.powi(2) + (pose.y - 0.4).powi(2)).sqrt();
            assert!((r - 0.4).abs() < 1e-12);
        }
        assert!(pose.x.abs() < 1e-9 && pose.y.abs() < 1e-9 && wrap_angle(pose.theta).abs() < 1e-9);
        // Half a circle in one step is just as exact.
        let half = integrate_body_twist(Pose2::default(), body, PI / 0.5);
        assert!(half.x.abs() < 1e-12 && (half.y - 0.8).abs() < 1e-12);
    }

    #[test]
    fn continuous_as_wz_goes_to_zero() {
        let pose = Pose2::new(0.1, 0.2, 0.3);
        let near = integrate_body_twist(pose, Twist2::new(0.3, 0.1, 1.0001e-4 / 0.05), 0.05);
        let below = integrate_body_twist(pose, Twist2::new(0.3, 0.1, 0.9999e-4 / 0.05), 0.05);
        assert!((near.x - below.x).abs() < 1e-9 && (near.y - below.y).abs() < 1e-9);
    }

    #[test]
    fn wraps_into_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI).abs() - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - TAU) + 0.5).abs() < 1e-12);
        assert_eq!(wrap_angle(0.0), 0.0);
    }
}
