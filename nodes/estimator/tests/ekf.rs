//! The EKF in the estimator: dead reckoning to the bit without detections, convergence with
//! them, the gate, late detections fused where they belong, a covariance that stays a
//! covariance.

use std::f64::consts::FRAC_PI_2;

use nalgebra::Matrix3;
use omni_estimator::{EkfConfig, Estimator, Measurement};
use omni_landmarks::{CameraMount, Landmark, LandmarkMap, observe};
use omni_mecanum::{integrate_body_twist, wrap_angle};
use omni_protocol::{Pose2, PoseEstimate, Twist2, WheelState};

mod common;

use common::{G, Wheels};

/// A small deterministic generator (xorshift64*): the same sequence every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// Dead reckoning exactly as the estimator did it before the EKF (d41a5a8's `moved` and
/// `advance_to`, the well-behaved path), for the bit-for-bit comparison.
#[derive(Default)]
struct OldDeadReckoning {
    pose: Pose2,
    omega: [f64; 4],
    angle_rad: [f64; 4],
    stamp_s: Option<f64>,
}

impl OldDeadReckoning {
    fn on_wheels(&mut self, w: &WheelState, t: f64) {
        if let Some(t0) = self.stamp_s {
            let turned: [f64; 4] = std::array::from_fn(|i| w.angle_rad[i] - self.angle_rad[i]);
            if turned.iter().any(|a| a.abs() > 1e-9) {
                self.pose = self.moved(turned, w.omega, t - t0);
            }
        }
        (self.stamp_s, self.omega, self.angle_rad) = (Some(t), w.omega, w.angle_rad);
    }

    fn moved(&self, turned: [f64; 4], w1: [f64; 4], dt_s: f64) -> Pose2 {
        let w0 = self.omega;
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..4 {
            num += (turned[i] - w1[i] * dt_s) * (w0[i] - w1[i]);
            den += (w0[i] - w1[i]).powi(2);
        }
        if dt_s > 0.0 && den > 1e-12 {
            let a = (num / den).clamp(0.0, dt_s);
            let fits = (0..4).all(|i| {
                let model = w0[i] * a + w1[i] * (dt_s - a);
                (model - turned[i]).abs() <= 1e-6 + 1e-3 * turned[i].abs()
            });
            if fits {
                let p = integrate_body_twist(self.pose, G.forward(w0), a);
                return integrate_body_twist(p, G.forward(w1), dt_s - a);
            }
        }
        integrate_body_twist(self.pose, G.forward(turned), 1.0)
    }

    fn advance_to(&mut self, now_s: f64) {
        if let Some(t) = self.stamp_s
            && now_s - t > 0.0
        {
            self.pose = integrate_body_twist(self.pose, G.forward(self.omega), now_s - t);
            for (a, w) in self.angle_rad.iter_mut().zip(self.omega) {
                *a += w * (now_s - t);
            }
        }
        self.stamp_s = Some(now_s);
    }
}

fn random_twist(rng: &mut Rng) -> Twist2 {
    match (rng.next() * 5.0) as u32 {
        0 => Twist2::ZERO,
        _ => Twist2::new(rng.range(-0.3, 0.3), rng.range(-0.2, 0.2), rng.range(-0.7, 0.7)),
    }
}

#[test]
fn without_detections_the_mean_is_dead_reckoning_to_the_bit() {
    let mut rng = Rng(0x0005_eed0_f0dd);
    let start = Pose2::new(0.3, -1.2, 2.9);
    let map = LandmarkMap::new(&[tag(1, 1.0, 0.5, -FRAC_PI_2)]);
    let mut ekf = Estimator::new(G, start).with_landmarks(&map, CameraMount::CENTRE);
    let mut old = OldDeadReckoning { pose: start, ..Default::default() };
    let mut w = Wheels::default();
    let (mut t, mut body) = (0.0, Twist2::ZERO);
    let first = w.sample(body, t);
    ekf.on_wheels(&first, t);
    old.on_wheels(&first, t);
    for step in 0..20_000 {
        let dt = rng.range(0.005, 0.08);
        t += dt;
        if rng.next() < 0.05 {
            body = random_twist(&mut rng);
        }
        let s = w.sample(body, t);
        match (rng.next() * 20.0) as u32 {
            // Lost on the way (a gap, bridged by the angles).
            0 => continue,
            // A caller with its own clock asks for the pose in between.
            1 => {
                let mid = t - 0.3 * dt;
                ekf.advance_to(mid);
                old.advance_to(mid);
            }
            _ => {}
        }
        let p = ekf.on_wheels(&s, t);
        old.on_wheels(&s, t);
        assert_eq!(p.pose, old.pose, "step {step}: not dead reckoning to the bit");
    }
    assert!(ekf.gaps().count() > 100, "the drive had gaps: {}", ekf.gaps().count());
    let e = ekf.estimate();
    assert!(e.covariance[0] > 0.01 && e.covariance[3] > 0.01, "{:?}", e.covariance);
}

fn tag(id: u32, x_m: f64, y_m: f64, yaw_rad: f64) -> Landmark {
    Landmark { id, x_m, y_m, yaw_rad, size_m: 0.16 }
}

fn close(a: Pose2, b: Pose2, eps: f64) -> bool {
    (a.x - b.x).abs() < eps && (a.y - b.y).abs() < eps && wrap_angle(a.theta - b.theta).abs() < eps
}

/// What a camera on the centre sees of `tags` from `truth`, exactly: the ones in a 70 deg
/// field of view between 0.15 and 2.5 m.
fn seen(truth: Pose2, tags: &[Landmark]) -> Vec<Measurement> {
    tags.iter()
        .map(|l| Measurement {
            id: l.id,
            obs: observe(truth, CameraMount::CENTRE, l),
            sigma: [0.0; 3],
        })
        .filter(|m| {
            m.obs.bearing_rad.abs() < 35f64.to_radians() && (0.15..2.5).contains(&m.obs.range_m)
        })
        .collect()
}

fn two_tags() -> Vec<Landmark> {
    vec![tag(1, 1.0, 0.5, -FRAC_PI_2), tag(2, 2.0, -0.5, FRAC_PI_2)]
}

fn wrong_start() -> (Pose2, EkfConfig) {
    let cfg =
        EkfConfig { initial_sigma_xy_m: 0.1, initial_sigma_theta_rad: 0.1, ..EkfConfig::default() };
    (Pose2::new(0.05, -0.04, 0.03), cfg)
}

fn trace(e: &PoseEstimate) -> f64 {
    e.covariance[0] + e.covariance[3] + e.covariance[5]
}

#[test]
fn a_wrong_start_converges_past_two_tags_and_the_covariance_shrinks() {
    let tags = two_tags();
    let map = LandmarkMap::new(&tags);
    let (start, cfg) = wrong_start();
    let mut e = Estimator::new(G, start).with_ekf(cfg).with_landmarks(&map, CameraMount::CENTRE);
    let mut blind = Estimator::new(G, start).with_ekf(cfg);
    let mut w = Wheels::default();
    let body = Twist2::new(0.2, 0.0, 0.0);
    let mut truth = Pose2::default();
    let initial_trace = trace(&e.estimate());
    let mut errors = Vec::new();
    for k in 0..=250 {
        let t = 0.02 * f64::from(k);
        if k > 0 {
            truth = integrate_body_twist(truth, body, 0.02);
        }
        let s = w.sample(body, t);
        e.on_wheels(&s, t);
        blind.on_wheels(&s, t);
        if k % 5 == 0 {
            let before = trace(&e.estimate());
            let p = e.on_landmarks(t, &seen(truth, &tags));
            assert!(trace(&p) <= before + 1e-15, "a detection never adds uncertainty");
            errors.push((p.pose.x - truth.x).hypot(p.pose.y - truth.y));
        }
    }
    let (p, dr) = (e.estimate(), blind.estimate());
    assert!(close(p.pose, truth, 1e-3), "{:?} vs {truth:?}", p.pose);
    assert!((dr.pose.x - truth.x).hypot(dr.pose.y - truth.y) > 0.05, "dead reckoning stays off");
    assert!(trace(&p) < 0.05 * initial_trace, "{} vs {initial_trace}", trace(&p));
    assert!(trace(&p) < 0.01 * trace(&dr), "{} vs dead reckoning {}", trace(&p), trace(&dr));
    // 6.4 cm off at the start; the first two detections alone take most of it.
    assert!(errors[0] < 0.02 && errors.last().is_some_and(|&x| x < 1e-3), "{errors:?}");
    let c = e.landmark_counts();
    assert!(c.used > 40 && (c.rejected, c.unknown, c.too_late) == (0, 0, 0), "{c:?}");
}

#[test]
fn the_gate_rejects_outliers_and_wrong_ids_and_counts_them() {
    let tags = two_tags();
    let map = LandmarkMap::new(&tags);
    let truth = Pose2::new(0.2, 0.0, 0.0);
    let mut e = Estimator::new(G, truth).with_landmarks(&map, CameraMount::CENTRE);
    let mut w = Wheels::default();
    e.on_wheels(&w.sample(Twist2::ZERO, 0.0), 0.0);
    let good = seen(truth, &tags);
    assert_eq!(good.len(), 2);
    let before = e.estimate();
    // Tag 1's view labelled as tag 2 (a wrong id that is in the map), a range 30 cm off, a
    // bearing 10 deg off, a tag facing the other way: outside the 99 % gate.
    let mut bad = [good[0]; 4];
    bad[0].id = 2;
    bad[1].obs.range_m += 0.3;
    bad[2].obs.bearing_rad += 10f64.to_radians();
    bad[3].obs.yaw_rad = wrap_angle(bad[3].obs.yaw_rad + 1.0);
    let p = e.on_landmarks(0.0, &bad);
    assert_eq!((p.pose, p.covariance), (before.pose, before.covariance), "nothing fused");
    let c = e.landmark_counts();
    assert_eq!((c.used, c.rejected, c.unknown), (0, 4, 0));
    // An id the map does not have: counted apart.
    let mut stranger = good[0];
    stranger.id = 99;
    e.on_landmarks(0.0, &[stranger]);
    // The true views pass, and so does a small error within the noise.
    let mut slightly = good[1];
    slightly.obs.range_m += 0.01;
    let p = e.on_landmarks(0.0, &[good[0], good[1], slightly]);
    let c = e.landmark_counts();
    assert_eq!((c.used, c.rejected, c.unknown, c.too_late), (3, 4, 1, 0));
    assert!(trace(&p) < trace(&before));
}

/// The converging drive of the test above, with turns, its detections captured at 10 Hz off
/// the wheel states' 50 Hz grid, each delivered `latency_s` after its capture (0: at once, the
/// estimator advanced to the capture instant first).
fn drive_with_detections(latency_s: f64) -> (Estimator, Pose2) {
    let tags = [two_tags(), vec![tag(3, 1.5, 1.5, -2.0), tag(4, 0.5, 1.2, -1.5)]].concat();
    let map = LandmarkMap::new(&tags);
    let (start, cfg) = wrong_start();
    let mount = CameraMount { x_m: 0.08, y_m: 0.01, yaw_rad: 0.05 };
    let mut e = Estimator::new(G, start).with_ekf(cfg).with_landmarks(&map, mount);
    let mut w = Wheels::default();
    let mut truth = Pose2::default();
    let mut pending: Vec<(f64, Vec<Measurement>)> = Vec::new();
    let mut next_capture = 0.013;
    let twist = |t: f64| match (t / 1.5) as u32 % 3 {
        0 => Twist2::new(0.2, 0.0, 0.0),
        1 => Twist2::new(0.1, 0.05, 0.6),
        _ => Twist2::new(0.15, -0.05, -0.3),
    };
    for k in 0..=300 {
        let t = 0.02 * f64::from(k);
        let body = twist(t);
        // Captures inside the interval that ends at `t` (the wheels held the previous twist).
        // (None in the last 0.5 s: every late one is delivered before the end.)
        while next_capture <= t && next_capture < 5.5 {
            let held = twist(t - 0.02);
            let at = integrate_body_twist(truth, held, next_capture - (t - 0.02));
            let view: Vec<_> = tags
                .iter()
                .map(|l| Measurement { id: l.id, obs: observe(at, mount, l), sigma: [0.0; 3] })
                .filter(|m| m.obs.bearing_rad.abs() < 0.6 && m.obs.range_m < 2.5)
                .collect();
            if latency_s == 0.0 {
                e.advance_to(next_capture);
                e.on_landmarks(next_capture, &view);
            } else {
                pending.push((next_capture, view));
            }
            next_capture += 0.1;
        }
        if k > 0 {
            truth = integrate_body_twist(truth, twist(t - 0.02), 0.02);
        }
        e.on_wheels(&w.sample(body, t), t);
        pending.retain(|(captured, view)| {
            let due = captured + latency_s <= t + 1e-9;
            if due {
                e.on_landmarks(*captured, view);
            }
            !due
        });
    }
    (e, truth)
}

#[test]
fn a_detection_300_ms_late_is_fused_where_it_was_captured() {
    let (on_time, truth) = drive_with_detections(0.0);
    let (late, _) = drive_with_detections(0.3);
    let (a, b) = (on_time.estimate(), late.estimate());
    assert!(close(a.pose, b.pose, 1e-9), "{:?} vs {:?}", a.pose, b.pose);
    for (x, y) in a.covariance.iter().zip(b.covariance) {
        assert!((x - y).abs() < 1e-12, "{:?} vs {:?}", a.covariance, b.covariance);
    }
    let (ca, cb) = (on_time.landmark_counts(), late.landmark_counts());
    assert_eq!(ca, cb);
    assert!(ca.used > 50 && ca.too_late == 0, "{ca:?}");
    // And they did their job: from 6 cm off to the truth.
    assert!(close(a.pose, truth, 1e-3), "{:?} vs {truth:?}", a.pose);
}

#[test]
fn detections_older_than_the_history_are_too_late_and_counted() {
    let tags = two_tags();
    let map = LandmarkMap::new(&tags);
    let cfg = EkfConfig { history_len: 16, ..EkfConfig::default() };
    let mut e =
        Estimator::new(G, Pose2::default()).with_ekf(cfg).with_landmarks(&map, CameraMount::CENTRE);
    let mut w = Wheels::default();
    let body = Twist2::new(0.1, 0.0, 0.0);
    for k in 0..200 {
        let t = 0.02 * f64::from(k);
        e.on_wheels(&w.sample(body, t), t);
    }
    let now = 0.02 * 199.0;
    let view = seen(Pose2::new(0.1 * (now - 0.2), 0.0, 0.0), &tags);
    assert!(!view.is_empty());
    // 16 intervals of 20 ms: 0.32 s of history. 0.2 s late is fine, 0.5 s is not, nor 3 s
    // (beyond max_latency_s whatever the history).
    e.on_landmarks(now - 0.2, &view);
    assert_eq!(e.landmark_counts().used, view.len() as u64);
    let p = e.estimate();
    e.on_landmarks(now - 0.5, &view);
    e.on_landmarks(now - 3.0, &view);
    assert_eq!(e.landmark_counts().too_late, 2 * view.len() as u64);
    assert_eq!(e.estimate().pose, p.pose);
    // A reset forgets: nothing captured before it is fused.
    e.reset(Pose2::new(1.0, 1.0, 0.0));
    e.on_landmarks(now - 0.01, &view);
    assert_eq!(e.landmark_counts().too_late, 3 * view.len() as u64);
}

fn assert_covariance(e: &PoseEstimate, what: &str) {
    let u = e.covariance;
    let p = Matrix3::new(u[0], u[1], u[2], u[1], u[3], u[4], u[2], u[4], u[5]);
    assert!(u.iter().all(|v| v.is_finite()), "{what}: {u:?}");
    let eig = p.symmetric_eigen().eigenvalues;
    let scale = p.trace().max(1e-12);
    assert!(eig.iter().all(|&l| l >= -1e-12 * scale), "{what}: eigenvalues {eig:?}");
}

#[test]
fn the_covariance_stays_symmetric_and_positive_semidefinite() {
    let tags = [two_tags(), vec![tag(3, 0.0, 1.5, -FRAC_PI_2), tag(4, -1.0, 0.0, 0.0)]].concat();
    let map = LandmarkMap::new(&tags);
    for seed in 1..=8u64 {
        let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let mount = CameraMount {
            x_m: rng.range(-0.1, 0.1),
            y_m: rng.range(-0.05, 0.05),
            yaw_rad: rng.range(-0.5, 0.5),
        };
        let cfg = EkfConfig { use_yaw: seed % 2 == 0, ..EkfConfig::default() };
        let mut e = Estimator::new(G, Pose2::default()).with_ekf(cfg).with_landmarks(&map, mount);
        let mut w = Wheels::default();
        let (mut t, mut body, mut truth) = (0.0, Twist2::ZERO, Pose2::default());
        let mut late: Vec<(f64, Vec<Measurement>)> = Vec::new();
        for step in 0..1500 {
            if rng.next() < 0.05 {
                body = random_twist(&mut rng);
            }
            let dt = rng.range(0.01, 0.05);
            truth = integrate_body_twist(truth, body, dt);
            t += dt;
            let p = e.on_wheels(&w.sample(body, t), t);
            assert_covariance(&p, &format!("seed {seed} step {step} predict"));
            if rng.next() < 0.3 {
                let mut view: Vec<_> = tags
                    .iter()
                    .map(|l| Measurement {
                        id: l.id,
                        obs: observe(truth, mount, l),
                        sigma: [0.0; 3],
                    })
                    .filter(|m| m.obs.range_m < 3.0)
                    .collect();
                for m in &mut view {
                    m.obs.range_m += rng.range(-0.02, 0.02);
                    m.obs.bearing_rad += rng.range(-0.02, 0.02);
                    if rng.next() < 0.1 {
                        m.obs.range_m += rng.range(-1.0, 1.0);
                    }
                    if rng.next() < 0.3 {
                        // What a detector that knows its noise says (at least the 1.2 cm and
                        // 0.012 rad the uniform noise above has).
                        m.sigma = [rng.range(0.012, 0.05), rng.range(0.012, 0.05), 0.0];
                    }
                }
                // Captured now, delivered a random while later, not in order.
                late.push((t, view));
            }
            if rng.next() < 0.4
                && let Some((captured, view)) = late.pop()
            {
                let p = e.on_landmarks(captured, &view);
                assert_covariance(&p, &format!("seed {seed} step {step} update"));
                let c = p.covariance;
                assert!(c[0] < 1.0 && c[3] < 1.0, "seed {seed}: diverged {c:?}");
            }
        }
        let c = e.landmark_counts();
        assert!(c.used > 100 && c.rejected > 0, "seed {seed}: {c:?}");
        assert!(
            close(e.estimate().pose, truth, 0.1),
            "seed {seed}: {:?} vs {truth:?}",
            e.estimate().pose
        );
    }
}

#[test]
fn gaps_and_lost_motion_grow_the_covariance_and_a_resume_keeps_it() {
    let body = Twist2::new(0.2, 0.0, 0.3);
    let run = |skip: bool| {
        let mut e = Estimator::new(G, Pose2::default());
        let mut w = Wheels::default();
        for k in 0..=50 {
            let t = 0.02 * f64::from(k);
            let s = w.sample(body, t);
            if !(skip && (20..30).contains(&k)) {
                e.on_wheels(&s, t);
            }
        }
        e
    };
    let (plain, gapped) = (run(false), run(true));
    let (a, b) = (plain.estimate(), gapped.estimate());
    assert_eq!((a.gaps, b.gaps), (0, 1));
    assert!(close(a.pose, b.pose, 1e-9), "the angles bridge the gap");
    assert!(trace(&b) > trace(&a) * 1.2, "{} vs {}", trace(&b), trace(&a));
    // A restarted estimator carries the covariance on.
    let resumed = Estimator::new(G, Pose2::default()).resume_from(&b, 1.0);
    assert_eq!(resumed.estimate().covariance, b.covariance);
    // A pose without a covariance (all zeros) starts from the configured one.
    let bare = PoseEstimate { covariance: [0.0; 6], ..b };
    let fresh = Estimator::new(G, Pose2::default()).resume_from(&bare, 1.0);
    let c = EkfConfig::default();
    assert_eq!(fresh.estimate().covariance[0], c.initial_sigma_xy_m.powi(2));
    // A resumed pose without its wheel state, the wheel states after it gone: the motion in
    // between is lost, and the covariance says what the robot could have done in that time.
    let bare = PoseEstimate { through: None, ..b };
    let mut blind = Estimator::new(G, Pose2::default()).resume_from(&bare, 1.0);
    let mut w = Wheels::default();
    blind.on_wheels(&w.sample(body, 3.0), 3.0);
    let grown = blind.estimate().covariance;
    let xy = (c.lost_speed_m_s * 2.0).powi(2);
    assert!((grown[0] - b.covariance[0] - xy).abs() < 1e-12, "{grown:?}");
    assert!((grown[5] - b.covariance[5] - (c.lost_turn_rad_s * 2.0).powi(2)).abs() < 1e-12);
}
