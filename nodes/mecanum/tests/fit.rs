//! The calibration fits recover known parameters from noisy synthetic measurements.

use omni_mecanum::Geometry;
use omni_mecanum::fit::{
    DutySample, GeometryWarning, MotionSample, WheelModel, fit_geometry, fit_wheel,
};
use std::f64::consts::TAU;

use omni_protocol::Twist2;

/// SplitMix64 with Box-Muller: seeded, so every run of the test sees the same noise.
struct Noise(u64);

impl Noise {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    /// Standard normal.
    fn gaussian(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }
}

const DUTY_STEP: f64 = 20.0;

/// The seed's protocol: duties 20..200 both ways, each held for about 5 s on video, revolutions
/// counted to +-0.1 (one sigma) and the clip timed to 0.5 %; a still wheel counts exactly 0.
fn wheel_data(gain: f64, dead_zone: f64, noise: &mut Noise) -> Vec<DutySample> {
    let mut data = Vec::new();
    for k in 1..=10 {
        for sign in [1.0, -1.0] {
            let duty = sign * f64::from(k) * DUTY_STEP;
            let omega = if duty.abs() > dead_zone {
                let seconds = 5.0;
                let revolutions = (gain * duty).abs() * seconds / TAU + 0.1 * noise.gaussian();
                let timed = seconds * (1.0 + 0.005 * noise.gaussian());
                sign * TAU * revolutions / timed
            } else {
                0.0
            };
            data.push(DutySample { duty, omega_rad_s: omega });
        }
    }
    data
}

#[test]
fn wheel_fits_recover_gain_and_dead_zone() {
    let mut noise = Noise(0x5eed_0001);
    for (gain, dead_zone) in [(0.141124, 0.0), (0.141124, 35.0), (0.09, 55.0), (0.2, 90.0)] {
        for trial in 0..50 {
            let fit = fit_wheel(&wheel_data(gain, dead_zone, &mut noise)).unwrap();
            let got = fit.dead_zone;
            let gain_error = (got.gain_rad_s_per_duty - gain).abs() / gain;
            assert!(gain_error < 0.02, "gain {gain}, trial {trial}: {got:?}");
            assert!(
                (got.dead_zone_duty - dead_zone).abs() <= DUTY_STEP,
                "dead zone {dead_zone}, trial {trial}: {got:?}"
            );
            let (still, turning) = got.dead_zone_bracket_duty;
            assert!(still <= dead_zone && dead_zone < turning, "trial {trial}: {got:?}");
            assert!(got.r_squared.unwrap() > 0.99);
            assert_eq!(fit.points, 20);
        }
    }
}

#[test]
fn noisy_still_wheels_do_not_fool_the_dead_zone_search() {
    // A tachometer instead of counted revolutions: every reading has absolute noise.
    let mut noise = Noise(0x5eed_0002);
    for trial in 0..50 {
        let mut data = wheel_data(0.14, 45.0, &mut noise);
        for s in &mut data {
            s.omega_rad_s += 0.1 * noise.gaussian();
        }
        let got = fit_wheel(&data).unwrap().dead_zone;
        assert!((got.gain_rad_s_per_duty - 0.14).abs() / 0.14 < 0.02, "{trial}: {got:?}");
        assert_eq!(got.dead_zone_bracket_duty, (40.0, 60.0), "{trial}: {got:?}");
    }
}

#[test]
fn the_better_model_wins() {
    let mut noise = Noise(0x5eed_0003);
    // A motor whose friction eats the first 40 duty units: affine data.
    let data: Vec<DutySample> = (1..=10)
        .flat_map(|k| [1.0, -1.0].map(|s| s * f64::from(k) * DUTY_STEP))
        .map(|duty: f64| DutySample {
            duty,
            omega_rad_s: if duty.abs() > 40.0 {
                0.17 * (duty - duty.signum() * 40.0) + 0.02 * noise.gaussian()
            } else {
                0.0
            },
        })
        .collect();
    let fit = fit_wheel(&data).unwrap();
    let affine = fit.affine.unwrap();
    assert_eq!(fit.better(), WheelModel::Affine);
    assert!((affine.gain_rad_s_per_duty - 0.17).abs() / 0.17 < 0.02, "{affine:?}");
    assert!((affine.offset_duty - 40.0).abs() < 2.0, "{affine:?}");
    assert!(affine.rms_rad_s < fit.dead_zone.rms_rad_s / 5.0);

    let seed_like = fit_wheel(&wheel_data(0.14, 30.0, &mut noise)).unwrap();
    assert_eq!(seed_like.better(), WheelModel::DeadZone, "{seed_like:?}");
}

/// Runs of each kind at several speeds: wheel speeds from the inverse kinematics with 2 %
/// per-wheel mismatch, body motion measured with 0.5 % error (2 m to +-1 cm, four turns to
/// +-7 degrees).
fn runs(g: Geometry, kinds: &[&str], noise: &mut Noise) -> Vec<MotionSample> {
    let mut out = Vec::new();
    for kind in kinds {
        for speed in [-0.3, -0.15, 0.1, 0.2, 0.3] {
            let twist = match *kind {
                "straight" => Twist2::new(speed, 0.0, 0.0),
                "sideways" => Twist2::new(0.0, speed, 0.0),
                _ => Twist2::new(0.0, 0.0, speed * 5.0),
            };
            let ideal = g.inverse(twist);
            let omega = ideal.map(|w| w * (1.0 + 0.02 * noise.gaussian()));
            // What the robot really does with those wheel speeds, then measured.
            let truth = g.forward(omega);
            let error = 1.0 + 0.005 * noise.gaussian();
            let measure = |v: f64| v * error;
            out.push(match *kind {
                "straight" => MotionSample {
                    omega_rad_s: omega,
                    vx_m_s: Some(measure(truth.vx)),
                    ..Default::default()
                },
                "sideways" => MotionSample {
                    omega_rad_s: omega,
                    vy_m_s: Some(measure(truth.vy)),
                    ..Default::default()
                },
                _ => MotionSample {
                    omega_rad_s: omega,
                    vx_m_s: Some(truth.vx + 0.002 * noise.gaussian()),
                    vy_m_s: Some(truth.vy + 0.002 * noise.gaussian()),
                    wz_rad_s: Some(measure(truth.wz)),
                },
            });
        }
    }
    out
}

#[test]
fn geometry_fits_recover_r_and_l() {
    let mut noise = Noise(0x5eed_0004);
    let geometries = [
        Geometry::SEED,
        Geometry { wheel_radius_m: 0.05, lx_plus_ly_m: 0.25 },
        Geometry { wheel_radius_m: 0.03, lx_plus_ly_m: 0.1 },
    ];
    for g in geometries {
        for trial in 0..30 {
            let data = runs(g, &["straight", "sideways", "rotation"], &mut noise);
            let fit = fit_geometry(&data, None).unwrap();
            let r = fit.wheel_radius_m.unwrap().value;
            let l = fit.lx_plus_ly_m.unwrap().value;
            assert!((r - g.wheel_radius_m).abs() / g.wheel_radius_m < 0.01, "{trial}: {fit:?}");
            assert!((l - g.lx_plus_ly_m).abs() / g.lx_plus_ly_m < 0.01, "{trial}: {fit:?}");
            assert!(fit.warnings.is_empty(), "{trial}: {:?}", fit.warnings);
            assert_eq!(fit.residuals.len(), data.len());
            assert!(fit.translation_rms_m_s.unwrap() < 0.01);
        }
    }
}

#[test]
fn geometry_warns_about_what_the_data_cannot_determine() {
    let mut noise = Noise(0x5eed_0005);
    let g = Geometry::SEED;
    let fit = fit_geometry(&runs(g, &["straight", "sideways"], &mut noise), None).unwrap();
    assert!(fit.lx_plus_ly_m.is_none());
    assert!((fit.wheel_radius_m.unwrap().value - g.wheel_radius_m).abs() < 0.01 * 0.0305);
    assert_eq!(fit.warnings, vec![GeometryWarning::LengthUndetermined]);

    // Rotation runs measure vx and vy too (near zero): that must not pass for a radius.
    let spins = runs(g, &["rotation"], &mut noise);
    let fit = fit_geometry(&spins, None).unwrap();
    assert!(fit.wheel_radius_m.is_none() && fit.lx_plus_ly_m.is_none());
    assert_eq!(fit.warnings, vec![GeometryWarning::RadiusUndetermined]);
    let ratio = fit.radius_over_length.unwrap().value;
    assert!((ratio - g.wheel_radius_m / g.lx_plus_ly_m).abs() / ratio < 0.01);

    let fit = fit_geometry(&spins, Some(g.wheel_radius_m)).unwrap();
    assert!((fit.lx_plus_ly_m.unwrap().value - g.lx_plus_ly_m).abs() / g.lx_plus_ly_m < 0.01);
    assert!(fit.radius_given && fit.warnings.is_empty(), "{:?}", fit.warnings);
}

#[test]
fn sloppy_measurements_are_flagged() {
    let g = Geometry::SEED;
    let mut noise = Noise(0x5eed_0006);
    let mut data = runs(g, &["straight", "rotation"], &mut noise);
    for s in &mut data {
        if let Some(vx) = &mut s.vx_m_s {
            *vx *= 1.0 + 0.5 * noise.gaussian();
        }
    }
    let fit = fit_geometry(&data, None).unwrap();
    assert!(
        fit.warnings
            .iter()
            .any(|w| matches!(w, GeometryWarning::PoorlyDetermined { quantity: "r", .. })),
        "{:?}",
        fit.warnings
    );
}
