//! The estimator core: exact integration of what the wheels turned, and its guards.

use std::f64::consts::{FRAC_PI_2, PI};

use omni_estimator::Estimator;
use omni_mecanum::wrap_angle;
use omni_protocol::{Pose2, PoseEstimate, Twist2};

mod common;

use common::{G, Wheels};

fn close(a: Pose2, b: Pose2, eps: f64) -> bool {
    (a.x - b.x).abs() < eps && (a.y - b.y).abs() < eps && wrap_angle(a.theta - b.theta).abs() < eps
}

#[test]
fn integrates_the_previous_sample_over_the_interval() {
    let mut e = Estimator::new(G, Pose2::default());
    let mut w = Wheels::default();
    // The first sample only starts the clock.
    let p = e.on_wheels(&w.sample(Twist2::new(0.2, 0.0, 0.0), 10.0), 10.0);
    assert_eq!(p.pose, Pose2::default());
    assert!((p.twist.vx - 0.2).abs() < 1e-12, "the twist is the newest sample's");
    // Half a second of driving forward, then a turn command: the turn has not happened yet.
    let p = e.on_wheels(&w.sample(Twist2::new(0.0, 0.0, 1.0), 10.5), 10.5);
    assert!(close(p.pose, Pose2::new(0.1, 0.0, 0.0), 1e-12), "{p:?}");
    assert!(p.twist.vx.abs() < 1e-12 && (p.twist.wz - 1.0).abs() < 1e-12);
    let p = e.on_wheels(&w.sample(Twist2::ZERO, 11.0), 11.0);
    assert!(close(p.pose, Pose2::new(0.1, 0.0, 0.5), 1e-12), "{p:?}");
}

#[test]
fn every_duty_between_two_samples_counts() {
    // The bridge writes at 300 Hz and publishes at 50 Hz: the angles carry what the unpublished
    // writes did. Forward 0.1 s, turn 0.1 s, strafe 0.1 s, all between two samples.
    let mut e = Estimator::new(G, Pose2::default());
    let mut w = Wheels::default();
    e.on_wheels(&w.sample(Twist2::new(0.3, 0.0, 0.0), 0.0), 0.0);
    w.hold(Twist2::new(0.0, 0.0, 1.0), 0.1);
    w.hold(Twist2::new(0.0, 0.2, 0.0), 0.2);
    let p = e.on_wheels(&w.sample(Twist2::ZERO, 0.3), 0.3).pose;
    // Each wheel turned what the three holds add up to: in total 0.03 m forward, 0.02 m left and
    // 0.1 rad, taken as one arc (exact for the angles, an arc for the path).
    let exact =
        omni_mecanum::integrate_body_twist(Pose2::default(), Twist2::new(0.03, 0.02, 0.1), 1.0);
    assert!(close(p, exact, 1e-12), "{p:?} vs {exact:?}");
    // Without the angles (the previous sample's omega held over the interval) it would be
    // 0.09 m forward: the unpublished writes would be lost.
    assert!((p.x - 0.09).abs() > 0.05);
}

#[test]
fn arcs_are_exact_whatever_the_intervals() {
    // vx = 0.2 m/s, wz = 0.5 rad/s: a circle of radius 0.4 m about (0, 0.4).
    let body = Twist2::new(0.2, 0.0, 0.5);
    let mut e = Estimator::new(G, Pose2::default());
    let mut w = Wheels::default();
    let mut t = 0.0;
    e.on_wheels(&w.sample(body, t), t);
    for i in 0..200 {
        t += 0.01 + 0.07 * ((i * 7919) % 13) as f64 / 13.0;
        let p = e.on_wheels(&w.sample(body, t), t).pose;
        let r = (p.x.powi(2) + (p.y - 0.4).powi(2)).sqrt();
        assert!((r - 0.4).abs() < 1e-9, "off the circle by {}", r - 0.4);
        assert!((wrap_angle(p.theta - 0.5 * t)).abs() < 1e-9);
    }
}

#[test]
fn the_world_twist_is_rotated_by_the_heading() {
    let mut e = Estimator::new(G, Pose2::new(1.0, 2.0, FRAC_PI_2));
    let mut w = Wheels::default();
    let p = e.on_wheels(&w.sample(Twist2::new(0.3, 0.0, 0.0), 0.0), 0.0);
    assert!(p.twist.vx.abs() < 1e-12 && (p.twist.vy - 0.3).abs() < 1e-12);
    let p = e.on_wheels(&w.sample(Twist2::new(0.3, 0.0, 0.0), 1.0), 1.0);
    assert!(close(p.pose, Pose2::new(1.0, 2.3, FRAC_PI_2), 1e-12), "{p:?}");
}

#[test]
fn backward_and_huge_intervals_rebaseline() {
    let fwd = Twist2::new(0.2, 0.0, 0.0);
    let mut e = Estimator::new(G, Pose2::default());
    let mut w = Wheels::default();
    e.on_wheels(&w.sample(fwd, 5.0), 5.0);
    // The sender's clock jumped back: nothing is integrated, the new stamp is the baseline.
    let p = e.on_wheels(&w.sample(fwd, 4.0), 4.0);
    assert_eq!((p.pose, e.rebaselines()), (Pose2::default(), 1));
    let p = e.on_wheels(&w.sample(fwd, 4.5), 4.5);
    assert!(close(p.pose, Pose2::new(0.1, 0.0, 0.0), 1e-12), "counted from the new baseline");
    // Ten seconds without a report while the wheels turned: the angles say how far (a gap,
    // bridged, not lost).
    let p = e.on_wheels(&w.sample(fwd, 14.5), 14.5);
    assert!(close(p.pose, Pose2::new(2.1, 0.0, 0.0), 1e-12), "{p:?}");
    // (The first gap was the half second after the clock jumped back.)
    assert_eq!((e.rebaselines(), p.gaps, p.last_gap_s), (1, 2, 10.0));
    // A non-finite stamp neither integrates nor moves the time baseline.
    e.on_wheels(&w.sample(fwd, f64::NAN), f64::NAN);
    let p = e.on_wheels(&w.sample(fwd, 15.0), 15.0);
    assert!(close(p.pose, Pose2::new(2.2, 0.0, 0.0), 1e-12), "{p:?}");
    assert_eq!(e.rebaselines(), 2);
    // Non-finite omegas are held as zero (and the sample's angles not trusted).
    let mut bad = w.sample(fwd, 15.5);
    bad.omega[2] = f64::NAN;
    e.on_wheels(&bad, 15.5);
    assert_eq!(e.estimate().twist, Twist2::ZERO);
    assert_eq!(e.rebaselines(), 3);
    // The publisher restarted: sequence numbers and angles start again; re-baselined.
    let mut again = Wheels::default();
    let p = e.on_wheels(&again.sample(fwd, 16.0), 16.0);
    assert!(close(p.pose, Pose2::new(2.2, 0.0, 0.0), 1e-12), "{p:?}");
    assert_eq!(e.rebaselines(), 4);
    let p = e.on_wheels(&again.sample(fwd, 16.5), 16.5);
    assert!(close(p.pose, Pose2::new(2.3, 0.0, 0.0), 1e-12), "{p:?}");
    // Angles back at zero under a growing sequence number: a restart the sequence missed, not
    // wheels that turned a minute's drive backwards in 20 ms.
    let mut e = Estimator::new(G, Pose2::default());
    let mut w = Wheels::default();
    e.on_wheels(&w.sample(fwd, 0.0), 0.0);
    let p = e.on_wheels(&w.sample(fwd, 60.0), 60.0);
    let mut reborn = w.sample(fwd, 60.02);
    reborn.angle_rad = [0.0; 4];
    assert_eq!(e.on_wheels(&reborn, 60.02).pose, p.pose);
    assert_eq!(e.rebaselines(), 1);
    // Holding the newest omegas (advance_to, a guess, not a measurement) has a limit.
    let mut long = Estimator::new(G, Pose2::default());
    let mut w = Wheels::default();
    long.on_wheels(&w.sample(fwd, 0.0), 0.0);
    assert_eq!(long.advance_to(10.0).pose, Pose2::default());
    assert_eq!(long.rebaselines(), 1);
    let mut long = long.with_max_interval_s(100.0);
    assert!((long.advance_to(20.0).pose.x - 2.0).abs() < 1e-12);
}

#[test]
fn advance_to_is_a_repeated_sample_and_reset_moves_the_pose() {
    let turn = Twist2::new(0.1, 0.05, -0.7);
    let mut a = Estimator::new(G, Pose2::new(0.0, 0.0, PI));
    let mut b = a.clone();
    let (mut wa, mut wb) = (Wheels::default(), Wheels::default());
    a.on_wheels(&wa.sample(turn, 0.0), 0.0);
    b.on_wheels(&wb.sample(turn, 0.0), 0.0);
    a.advance_to(0.3);
    wa.hold(turn, 0.3);
    let pa = a.on_wheels(&wa.sample(Twist2::ZERO, 0.8), 0.8);
    b.on_wheels(&wb.sample(turn, 0.3), 0.3);
    let pb = b.on_wheels(&wb.sample(Twist2::ZERO, 0.8), 0.8);
    assert!(close(pa.pose, pb.pose, 1e-12));
    assert!(pa.pose.theta.abs() <= PI, "headings are wrapped");
    a.reset(Pose2::new(5.0, 5.0, 0.0));
    assert_eq!(a.advance_to(2.0).pose, Pose2::new(5.0, 5.0, 0.0), "at rest after the zero sample");
}

#[test]
fn lost_samples_are_one_gap_each_and_bridged_by_the_angles() {
    let fwd = Twist2::new(0.2, 0.0, 0.0);
    let mut e = Estimator::new(G, Pose2::default());
    let mut w = Wheels::default();
    e.on_wheels(&w.sample(fwd, 0.0), 0.0);
    let p = e.on_wheels(&w.sample(fwd, 0.02), 0.02);
    assert_eq!((p.gaps, p.last_gap_s), (0, 0.0));
    // Four samples published and lost (sequence numbers skip): the angles still carry them.
    for i in 2..6 {
        w.sample(fwd, 0.02 * f64::from(i));
    }
    let p = e.on_wheels(&w.sample(fwd, 0.12), 0.12);
    assert!(close(p.pose, Pose2::new(0.024, 0.0, 0.0), 1e-12), "{p:?}");
    assert_eq!(p.gaps, 1);
    assert!((p.last_gap_s - 0.1).abs() < 1e-12);
    // A miss event and its skip: one gap.
    e.on_missed(2);
    w.sample(fwd, 0.14);
    w.sample(fwd, 0.16);
    let p = e.on_wheels(&w.sample(fwd, 0.18), 0.18);
    assert_eq!(p.gaps, 2);
    assert!(close(p.pose, Pose2::new(0.036, 0.0, 0.0), 1e-12), "{p:?}");
    // Silent for 0.6 s (no skip the sequence numbers show): a gap, bridged.
    let p = e.on_wheels(&w.sample(fwd, 0.78), 0.78);
    assert_eq!(p.gaps, 3);
    assert!((p.last_gap_s - 0.6).abs() < 1e-12);
    assert!(close(p.pose, Pose2::new(0.156, 0.0, 0.0), 1e-12), "{p:?}");
    // Silent for 3 s, longer than any cache: the angles still say how far, nothing is lost.
    let p = e.on_wheels(&w.sample(fwd, 3.78), 3.78);
    assert_eq!((p.gaps, e.rebaselines()), (4, 0));
    assert!((p.last_gap_s - 3.0).abs() < 1e-12);
    assert!(close(p.pose, Pose2::new(0.756, 0.0, 0.0), 1e-12), "{p:?}");
}

#[test]
fn a_restarted_sender_never_integrates_a_jump() {
    let fwd = Twist2::new(0.2, 0.0, 0.0);
    let mut e = Estimator::new(G, Pose2::default());
    let mut w = Wheels::default();
    for i in 0..50 {
        e.on_wheels(&w.sample(fwd, 0.02 * f64::from(i)), 0.02 * f64::from(i));
    }
    let before = e.estimate().pose;
    // The bridge restarts 0.1 s later: angles and sequence numbers from zero.
    let mut again = Wheels::default();
    let p = e.on_wheels(&again.sample(fwd, 1.08), 1.08);
    assert!(close(p.pose, before, 1e-12), "{p:?} vs {before:?}");
    assert_eq!((e.rebaselines(), p.gaps), (1, 0), "a restart is not a gap");
    let p = e.on_wheels(&again.sample(fwd, 1.1), 1.1);
    assert!(close(p.pose, Pose2::new(before.x + 0.004, 0.0, 0.0), 1e-12), "{p:?}");
}

#[test]
fn resuming_skips_what_the_pose_holds_and_integrates_the_rest() {
    let turn = Twist2::new(0.1, 0.05, 0.4);
    let mut w = Wheels::default();
    let mut first = Estimator::new(G, Pose2::default());
    let mut history = Vec::new();
    for i in 0..100 {
        let t = 0.02 * f64::from(i);
        let s = w.sample(turn, t);
        history.push((s, t));
        first.on_wheels(&s, t);
    }
    // The first estimator published its pose at sample 60, then died.
    let mut died = Estimator::new(G, Pose2::default());
    for (s, t) in &history[..=60] {
        died.on_wheels(s, *t);
    }
    let mut last = died.estimate();
    last.gaps = 2;
    last.last_gap_s = 0.5;
    // The new one replays the cache's history (samples 20..100).
    let mut resumed = Estimator::new(G, Pose2::default()).resume_from(&last, history[60].1);
    for (s, t) in &history[20..=60] {
        assert!(resumed.in_pose(*t), "up to the pose: skipped");
        resumed.on_wheels(s, *t);
    }
    for (s, t) in &history[61..] {
        assert!(!resumed.in_pose(*t));
        resumed.on_wheels(s, *t);
    }
    let (a, b) = (resumed.estimate(), first.estimate());
    assert!(close(a.pose, b.pose, 1e-9), "{a:?} vs {b:?}");
    assert_eq!((a.gaps, a.last_gap_s), (2, 0.5), "counts carried on, no new gap");
    assert_eq!(resumed.rebaselines(), 0);

    // The wheel states after the pose are gone from the cache (the estimator was down longer
    // than it holds): the pose's own mark bridges to the first one there is. One gap, counted,
    // and nothing lost: the angles say what the wheels turned.
    let mut late = Estimator::new(G, Pose2::default()).resume_from(&last, history[60].1);
    let p = late.on_wheels(&history[70].0, history[70].1);
    assert_eq!((p.gaps, late.rebaselines()), (3, 0), "bridged, and said so");
    assert!((p.last_gap_s - 0.2).abs() < 1e-9, "{}", p.last_gap_s);
    for (s, t) in &history[71..] {
        late.on_wheels(s, *t);
    }
    let (a, b) = (late.estimate(), first.estimate());
    assert!(close(a.pose, b.pose, 1e-9), "{a:?} vs {b:?}");

    // A pose without its wheel state (not an estimator's): the first wheel state after it is
    // the baseline, and what the wheels did in between is lost, counted and said.
    let bare = PoseEstimate { through: None, ..last };
    let mut blind = Estimator::new(G, Pose2::default()).resume_from(&bare, history[60].1);
    blind.on_wheels(&history[70].0, history[70].1);
    let p = blind.on_wheels(&history[71].0, history[71].1);
    assert_eq!((p.gaps, blind.rebaselines()), (3, 1), "lost, and said so");
    assert!((p.last_gap_s - 0.2).abs() < 1e-9, "{}", p.last_gap_s);
}

#[test]
fn a_resume_across_a_sender_restart_rebaselines() {
    let fwd = Twist2::new(0.2, 0.0, 0.0);
    let mut w = Wheels::default();
    let mut died = Estimator::new(G, Pose2::default());
    for i in 0..10 {
        let t = 0.02 * f64::from(i);
        died.on_wheels(&w.sample(fwd, t), t);
    }
    let last = died.estimate();
    // The bridge restarted too: its sequence numbers and angles start again.
    let mut reborn = Wheels::default();
    let mut e = Estimator::new(G, Pose2::default()).resume_from(&last, 0.18);
    let p = e.on_wheels(&reborn.sample(fwd, 5.0), 5.0);
    assert_eq!(e.rebaselines(), 1, "{:?}", e.last_rebaseline());
    assert_eq!(p.pose, last.pose, "no jump");
}

/// With the wheels' lag (`robot.toml` `[drive] motor_lag_s`) the estimate follows the commands
/// as the plant's wheels do: behind while they speed up (by the lag's worth of the speed, once
/// steady), and where the commands put it once the wheels have run down. Sampled as the bridge
/// does and stepped as the lockstep does (`advance_to` then the sample at the same stamp), the
/// same, and always against the plant's own law.
#[test]
fn the_motor_lag_delays_the_motion_and_keeps_its_length() {
    let (tau, dt, w_rad_s) = (0.04, 0.05, 0.7);
    let turn = Twist2::new(0.0, 0.0, w_rad_s);
    // At rest first (the first sample only starts the clock, and the wheels are taken to be at
    // its speeds), then 19 periods of turning, then standing.
    let commands: Vec<Twist2> =
        (0..40).map(|k| if (1..20).contains(&k) { turn } else { Twist2::ZERO }).collect();
    let lag = omni_mecanum::MotorLag::new(tau);
    for lockstep in [false, true] {
        let mut e = Estimator::new(G, Pose2::default()).with_motor_lag(lag);
        let mut plain = Estimator::new(G, Pose2::default());
        let mut w = Wheels::default();
        let mut v = Wheels::default();
        // The plant's wheels' rotation rate under the same law, integrated on its own.
        let (mut wz, mut theta) = (0.0, 0.0);
        for (k, cmd) in commands.iter().enumerate() {
            let t = k as f64 * dt;
            if lockstep {
                e.advance_to(t);
            }
            let lagged = e.on_wheels(&w.sample(*cmd, t), t).pose;
            let commanded = plain.on_wheels(&v.sample(*cmd, t), t).pose;
            assert!((lagged.theta - theta).abs() < 1e-9, "tick {k}: {lagged:?} vs {theta}");
            if k == 19 {
                // Steady: behind the commands by the lag's worth of the speed, to 1 %.
                let behind = commanded.theta - lagged.theta;
                assert!((behind - w_rad_s * tau).abs() < 0.01 * w_rad_s * tau, "{behind}");
            }
            let step = lag.over(dt);
            theta += step.hold(&mut wz, cmd.wz) * dt;
            if k == 39 {
                assert!((commanded.theta - lagged.theta).abs() < 1e-6, "run down: {lagged:?}");
            }
        }
    }
}
