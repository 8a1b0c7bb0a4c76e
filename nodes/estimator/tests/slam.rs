//! EKF-SLAM on plain numbers: a square driven twice past four unknown tags.

use std::f64::consts::{FRAC_PI_2, PI};

use omni_estimator::{EkfConfig, Estimator, Measurement, Motion, Slam, SlamConfig};
use omni_landmarks::{Landmark, landmark_from, landmark_from_jacobians, observe};
use omni_mecanum::{integrate_body_twist, wrap_angle};
use omni_protocol::{Pose2, Twist2};

mod common;

use common::{G, MOUNT, Wheels, tag, view};

#[test]
fn the_inverse_models_jacobians_match_finite_differences() {
    let robot = Pose2::new(0.3, -0.2, 0.7);
    let obs = observe(robot, MOUNT, &tag(1, 1.5, 0.8, -2.5));
    let (g_r, g_z) = landmark_from_jacobians(robot, MOUNT, &obs);
    let f = |p: Pose2, o: omni_landmarks::Observation| {
        let (x, y, yaw) = landmark_from(p, MOUNT, &o);
        [x, y, yaw]
    };
    let h = 1e-6;
    for c in 0..3 {
        let (mut p1, mut o1) = (robot, obs);
        match c {
            0 => (p1.x, o1.range_m) = (p1.x + h, o1.range_m + h),
            1 => (p1.y, o1.bearing_rad) = (p1.y + h, o1.bearing_rad + h),
            _ => (p1.theta, o1.yaw_rad) = (p1.theta + h, o1.yaw_rad + h),
        }
        let (base, dr, dz) = (f(robot, obs), f(p1, obs), f(robot, o1));
        for r in 0..3 {
            let num_r = wrap_angle(dr[r] - base[r]) / h;
            let num_z = wrap_angle(dz[r] - base[r]) / h;
            assert!(
                (num_r - g_r[(r, c)]).abs() < 1e-5,
                "robot ({r}, {c}): {num_r} vs {}",
                g_r[(r, c)]
            );
            assert!(
                (num_z - g_z[(r, c)]).abs() < 1e-5,
                "obs ({r}, {c}): {num_z} vs {}",
                g_z[(r, c)]
            );
        }
    }
}

/// Forward 1 m, turn left 90 deg, four times, twice: (seconds, body twist) pieces.
fn square_twice() -> Vec<(f64, Twist2)> {
    let side = (5.0, Twist2::new(0.2, 0.0, 0.0));
    let turn = (FRAC_PI_2 / 0.5, Twist2::new(0.0, 0.0, 0.5));
    (0..8).flat_map(|_| [side, turn]).collect()
}

fn arena() -> Vec<Landmark> {
    vec![
        tag(1, 0.5, -0.7, FRAC_PI_2),
        tag(2, 1.7, 0.5, PI),
        tag(3, 0.5, 1.7, -FRAC_PI_2),
        tag(4, -0.7, 0.5, 0.0),
        tag(5, 1.7, -0.4, 2.5),
    ]
}

/// Drives the square with odometry that overestimates forward motion by `scale_fwd` and
/// rotation by `scale_turn`, detections at 10 Hz delivered `latency_s` after their capture;
/// returns the filter (flushed) and the true final pose.
fn run(
    scale_fwd: f64,
    scale_turn: f64,
    slam_cfg: SlamConfig,
    extra: &[(usize, Measurement)],
    latency_s: f64,
) -> (Slam, Pose2) {
    let tags = arena();
    let mut slam = Slam::new(EkfConfig::default(), slam_cfg, MOUNT, Pose2::default());
    let mut truth = Pose2::default();
    let dt = 0.02;
    let mut k = 0usize;
    let mut waiting: Vec<(f64, Vec<Measurement>)> = Vec::new();
    for (len_s, body) in square_twice() {
        let steps = (len_s / dt).round() as usize;
        for _ in 0..steps {
            truth = integrate_body_twist(truth, body, dt);
            let odo = Twist2::new(body.vx * scale_fwd, body.vy * scale_fwd, body.wz * scale_turn);
            let t = dt * k as f64;
            slam.predict(t, t + dt, Motion { body: odo, twist_s: dt, noise_scale: 1.0 });
            k += 1;
            let now = dt * k as f64;
            if k.is_multiple_of(5) {
                waiting.push((now, view(truth, &tags)));
            }
            for (_, m) in extra.iter().filter(|(at, _)| *at == k) {
                waiting.push((now, vec![*m]));
            }
            waiting.retain(|(captured, ms)| {
                let due = captured + latency_s <= now + 1e-9;
                if due {
                    slam.on_measurements(*captured, ms);
                }
                !due
            });
        }
    }
    // What is still on its way arrives (late, within the lag).
    for (captured, ms) in &waiting {
        slam.on_measurements(*captured, ms);
    }
    slam.flush();
    (slam, truth)
}

fn map_errors(slam: &Slam) -> Vec<(u32, f64)> {
    let tags = arena();
    slam.landmarks()
        .map(|l| {
            let t = tags.iter().find(|t| t.id == l.id).expect("a real id");
            (l.id, (l.x_m - t.x_m).hypot(l.y_m - t.y_m))
        })
        .collect()
}

#[test]
fn exact_odometry_and_detections_map_the_tags_exactly() {
    let (slam, truth) = run(1.0, 1.0, SlamConfig::default(), &[], 0.0);
    let errors = map_errors(&slam);
    assert_eq!(errors.len(), 5, "{errors:?}");
    assert!(errors.iter().all(|(_, e)| *e < 1e-6), "{errors:?}");
    let r = slam.robot().mean;
    assert!(
        (r.x - truth.x).hypot(r.y - truth.y) < 1e-6
            && wrap_angle(r.theta - truth.theta).abs() < 1e-6
    );
}

#[test]
fn biased_odometry_is_corrected_by_the_map_it_builds() {
    // Odometry 3 % long forward and 4 % short in rotation (the realistic plant's order).
    let (slam, truth) = run(1.03, 0.96, SlamConfig::default(), &[], 0.0);
    let errors = map_errors(&slam);
    let mean = errors.iter().map(|(_, e)| e).sum::<f64>() / errors.len() as f64;
    assert_eq!(errors.len(), 5);
    // Dead reckoning on the same drive.
    let mut dr = Pose2::default();
    for (len_s, body) in square_twice() {
        let odo = Twist2::new(body.vx * 1.03, body.vy * 1.03, body.wz * 0.96);
        for _ in 0..(len_s / 0.02).round() as usize {
            dr = integrate_body_twist(dr, odo, 0.02);
        }
    }
    let r = slam.robot();
    let slam_err = (r.mean.x - truth.x).hypot(r.mean.y - truth.y);
    let dr_err = (dr.x - truth.x).hypot(dr.y - truth.y);
    // Measured: 5.4 mm mean map error, the robot 2.4 mm off where dead reckoning is 37 cm off.
    assert!(mean < 0.02, "mean map error {mean} m: {errors:?}");
    assert!(
        slam_err < 0.02 && slam_err < 0.1 * dr_err,
        "SLAM {slam_err} m vs dead reckoning {dr_err} m"
    );
    let eig = r.cov.symmetric_eigen().eigenvalues;
    assert!(eig.iter().all(|&l| l > 0.0), "{eig:?}");
    for (id, _) in errors {
        let c = slam.landmark_cov(id).unwrap();
        assert!(
            c[0][0] > 0.0
                && c[1][1] > 0.0
                && c[0][1] == c[1][0]
                && c[0][0] * c[1][1] > c[0][1].powi(2)
        );
    }
    let m = slam.map();
    assert_eq!(m.len(), 5);
}

#[test]
fn a_one_off_wrong_id_stays_out_of_the_map_after_n_sightings() {
    let stray = Measurement {
        id: 77,
        obs: observe(Pose2::default(), MOUNT, &tag(77, 1.0, 0.2, PI)),
        sigma: [0.0; 3],
    };
    let cfg = SlamConfig { confirm_after: 3, ..SlamConfig::default() };
    let (slam, _) = run(1.0, 1.0, cfg, &[(10, stray)], 0.0);
    assert!(slam.landmarks().all(|l| l.id != 77));
    assert_eq!(slam.landmarks().count(), 5, "the real ones, seen more often, are in");
    let (eager, _) = run(1.0, 1.0, SlamConfig::default(), &[(10, stray)], 0.0);
    assert!(eager.landmarks().any(|l| l.id == 77), "at first sight it would be");
}

#[test]
fn detections_300_ms_late_build_the_same_map() {
    let (on_time, _) = run(1.03, 0.96, SlamConfig::default(), &[], 0.0);
    let (late, _) = run(1.03, 0.96, SlamConfig::default(), &[], 0.3);
    let (a, b) = (on_time.robot(), late.robot());
    assert!(
        (a.mean.x - b.mean.x).abs() < 1e-9 && (a.mean.y - b.mean.y).abs() < 1e-9,
        "{a:?} vs {b:?}"
    );
    assert!((a.cov - b.cov).abs().max() < 1e-12);
    for (x, y) in on_time.landmarks().zip(late.landmarks()) {
        assert_eq!(x.id, y.id);
        assert!((x.x_m - y.x_m).abs() < 1e-9 && (x.y_m - y.y_m).abs() < 1e-9, "{x:?} vs {y:?}");
    }
    assert_eq!(on_time.counts(), late.counts());
    // Beyond the lag: too late, counted.
    let (later, _) = run(1.03, 0.96, SlamConfig { lag_s: 0.2, ..SlamConfig::default() }, &[], 0.3);
    assert!(later.counts().too_late > 100, "{:?}", later.counts());
}

#[test]
fn the_estimator_in_slam_mode_maps_from_its_wheel_states() {
    let tags = arena();
    let mut e = Estimator::new(G, Pose2::default()).with_slam(SlamConfig::default(), MOUNT);
    assert!(e.fusion().is_none());
    let mut w = Wheels::default();
    let mut truth = Pose2::default();
    let mut t = 0.0;
    e.on_wheels(&w.sample(Twist2::ZERO, t), t);
    let mut waiting: Vec<(f64, Vec<Measurement>)> = Vec::new();
    let mut k = 0usize;
    let mut held = Twist2::ZERO;
    for (len_s, body) in square_twice().into_iter().take(8) {
        for _ in 0..(len_s / 0.02).round() as usize {
            truth = integrate_body_twist(truth, held, 0.02);
            t += 0.02;
            held = body;
            e.on_wheels(&w.sample(body, t), t);
            k += 1;
            if k.is_multiple_of(5) {
                waiting.push((t, view(truth, &tags)));
            }
            // Delivered 0.1 s after capture.
            waiting.retain(|(captured, ms)| {
                let due = captured + 0.1 <= t + 1e-9;
                if due {
                    e.on_landmarks(*captured, ms);
                }
                !due
            });
        }
    }
    let p = e.estimate();
    assert!((p.pose.x - truth.x).hypot(p.pose.y - truth.y) < 1e-6, "{:?} vs {truth:?}", p.pose);
    assert!(p.covariance[0] > 0.0 && p.covariance[5] > 0.0);
    let slam = e.slam_mut().expect("SLAM mode");
    slam.flush();
    let errors = map_errors(slam);
    assert_eq!(errors.len(), 5, "{errors:?}");
    assert!(errors.iter().all(|(_, x)| *x < 1e-6), "{errors:?}");
    assert!(e.landmark_counts().used > 50);
}
