//! The estimator core: exact integration of the previous sample, and its guards.

use std::f64::consts::{FRAC_PI_2, PI};

use omni_estimator::Estimator;
use omni_mecanum::{Geometry, wrap_angle};
use omni_protocol::{Header, Pose2, Twist2, WheelState};

const G: Geometry = Geometry::SEED;

fn wheels(body: Twist2) -> WheelState {
    WheelState { header: Header::default(), omega: G.inverse(body), duty: [0; 4] }
}

fn close(a: Pose2, b: Pose2, eps: f64) -> bool {
    (a.x - b.x).abs() < eps && (a.y - b.y).abs() < eps && wrap_angle(a.theta - b.theta).abs() < eps
}

#[test]
fn integrates_the_previous_sample_over_the_interval() {
    let mut e = Estimator::new(G, Pose2::default());
    // The first sample only starts the clock.
    let p = e.on_wheels(&wheels(Twist2::new(0.2, 0.0, 0.0)), 10.0);
    assert_eq!(p.pose, Pose2::default());
    assert!((p.twist.vx - 0.2).abs() < 1e-12, "the twist is the newest sample's");
    // Half a second of driving forward, then a turn command: the turn has not happened yet.
    let p = e.on_wheels(&wheels(Twist2::new(0.0, 0.0, 1.0)), 10.5);
    assert!(close(p.pose, Pose2::new(0.1, 0.0, 0.0), 1e-12), "{p:?}");
    assert!(p.twist.vx.abs() < 1e-12 && (p.twist.wz - 1.0).abs() < 1e-12);
    let p = e.on_wheels(&wheels(Twist2::ZERO), 11.0);
    assert!(close(p.pose, Pose2::new(0.1, 0.0, 0.5), 1e-12), "{p:?}");
}

#[test]
fn arcs_are_exact_whatever_the_intervals() {
    // vx = 0.2 m/s, wz = 0.5 rad/s: a circle of radius 0.4 m about (0, 0.4).
    let body = Twist2::new(0.2, 0.0, 0.5);
    let mut e = Estimator::new(G, Pose2::default());
    let mut t = 0.0;
    e.on_wheels(&wheels(body), t);
    for i in 0..200 {
        t += 0.01 + 0.07 * ((i * 7919) % 13) as f64 / 13.0;
        let p = e.on_wheels(&wheels(body), t).pose;
        let r = (p.x.powi(2) + (p.y - 0.4).powi(2)).sqrt();
        assert!((r - 0.4).abs() < 1e-9, "off the circle by {}", r - 0.4);
        assert!((wrap_angle(p.theta - 0.5 * t)).abs() < 1e-9);
    }
}

#[test]
fn the_world_twist_is_rotated_by_the_heading() {
    let mut e = Estimator::new(G, Pose2::new(1.0, 2.0, FRAC_PI_2));
    let p = e.on_wheels(&wheels(Twist2::new(0.3, 0.0, 0.0)), 0.0);
    assert!(p.twist.vx.abs() < 1e-12 && (p.twist.vy - 0.3).abs() < 1e-12);
    let p = e.on_wheels(&wheels(Twist2::new(0.3, 0.0, 0.0)), 1.0);
    assert!(close(p.pose, Pose2::new(1.0, 2.3, FRAC_PI_2), 1e-12), "{p:?}");
}

#[test]
fn backward_and_huge_intervals_rebaseline() {
    let fwd = wheels(Twist2::new(0.2, 0.0, 0.0));
    let mut e = Estimator::new(G, Pose2::default());
    e.on_wheels(&fwd, 5.0);
    // The sender's clock jumped back: nothing is integrated, the new stamp is the baseline.
    let p = e.on_wheels(&fwd, 4.0);
    assert_eq!((p.pose, e.rebaselines()), (Pose2::default(), 1));
    let p = e.on_wheels(&fwd, 4.5);
    assert!(close(p.pose, Pose2::new(0.1, 0.0, 0.0), 1e-12), "counted from the new baseline");
    // Ten seconds without a report: unknown, not integrated.
    let p = e.on_wheels(&fwd, 14.5);
    assert!(close(p.pose, Pose2::new(0.1, 0.0, 0.0), 1e-12));
    assert_eq!(e.rebaselines(), 2);
    // A non-finite stamp neither integrates nor moves the baseline.
    e.on_wheels(&fwd, f64::NAN);
    let p = e.on_wheels(&fwd, 15.0);
    assert!(close(p.pose, Pose2::new(0.2, 0.0, 0.0), 1e-12), "{p:?}");
    // Non-finite omegas are held as zero.
    let mut bad = fwd;
    bad.omega[2] = f64::NAN;
    e.on_wheels(&bad, 15.5);
    let p = e.on_wheels(&fwd, 16.5);
    assert!(close(p.pose, Pose2::new(0.3, 0.0, 0.0), 1e-12), "{p:?}");
    assert_eq!(e.rebaselines(), 4);
    // The limit is a setting.
    let mut long = Estimator::new(G, Pose2::default()).with_max_interval_s(100.0);
    long.on_wheels(&fwd, 0.0);
    assert!((long.on_wheels(&fwd, 10.0).pose.x - 2.0).abs() < 1e-12);
}

#[test]
fn advance_to_is_a_repeated_sample_and_reset_moves_the_pose() {
    let turn = wheels(Twist2::new(0.1, 0.05, -0.7));
    let mut a = Estimator::new(G, Pose2::new(0.0, 0.0, PI));
    let mut b = a.clone();
    a.on_wheels(&turn, 0.0);
    b.on_wheels(&turn, 0.0);
    a.advance_to(0.3);
    let pa = a.on_wheels(&wheels(Twist2::ZERO), 0.8);
    b.on_wheels(&turn, 0.3);
    let pb = b.on_wheels(&wheels(Twist2::ZERO), 0.8);
    assert!(close(pa.pose, pb.pose, 1e-12));
    assert!(pa.pose.theta.abs() <= PI, "headings are wrapped");
    a.reset(Pose2::new(5.0, 5.0, 0.0));
    assert_eq!(a.advance_to(2.0).pose, Pose2::new(5.0, 5.0, 0.0), "at rest after the zero sample");
}
