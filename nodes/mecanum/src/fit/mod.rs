//! Least-squares calibration fits, pure functions (no I/O):
//!
//! * [`fit_wheel`]: one wheel's response to the MegaPi duty, seed eq. (1)
//!   `omega = gain * duty` if `|duty| > dead_zone`, else 0, plus the affine alternative
//!   `omega = gain * (duty - sign(duty) * offset)` (zero inside `|duty| <= offset`).
//! * [`fit_geometry`]: the wheel radius r and `lx + ly` from measured wheel speeds and body
//!   motion, seed eq. (2).

mod geometry;
mod wheel;

pub use geometry::*;
pub use wheel::*;

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(gain: f64, dead_zone: f64, duties: &[f64]) -> Vec<DutySample> {
        duties
            .iter()
            .map(|&duty| DutySample {
                duty,
                omega_rad_s: if duty.abs() > dead_zone { gain * duty } else { 0.0 },
            })
            .collect()
    }

    #[test]
    fn exact_data_is_recovered_exactly() {
        let duties: Vec<f64> = (1..=10).map(|k| f64::from(k) * 20.0).collect();
        let fit = fit_wheel(&samples(0.14, 50.0, &duties)).unwrap();
        assert!((fit.dead_zone.gain_rad_s_per_duty - 0.14).abs() < 1e-12);
        assert_eq!(fit.dead_zone.dead_zone_bracket_duty, (40.0, 60.0));
        assert_eq!(fit.dead_zone.dead_zone_duty, 50.0);
        assert!(fit.dead_zone.rms_rad_s < 1e-12);
        assert!((fit.dead_zone.r_squared.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(fit.better(), WheelModel::DeadZone);
    }

    #[test]
    fn no_dead_zone_in_the_data_means_zero() {
        let fit = fit_dead_zone(&samples(0.1, 0.0, &[-100.0, 50.0, 100.0, 150.0])).unwrap();
        assert_eq!(fit.dead_zone_duty, 0.0);
        assert_eq!(fit.dead_zone_bracket_duty, (0.0, 50.0));
    }

    #[test]
    fn affine_data_prefers_the_affine_model() {
        let data: Vec<DutySample> = [20.0, 40.0, 60.0, 80.0, 100.0, -60.0, -100.0]
            .iter()
            .map(|&d: &f64| DutySample {
                duty: d,
                omega_rad_s: if d.abs() > 30.0 { 0.2 * (d - d.signum() * 30.0) } else { 0.0 },
            })
            .collect();
        let fit = fit_wheel(&data).unwrap();
        let affine = fit.affine.unwrap();
        assert!((affine.gain_rad_s_per_duty - 0.2).abs() < 1e-9, "{affine:?}");
        assert!((affine.offset_duty - 30.0).abs() < 1e-9);
        assert!(affine.rms_rad_s < 1e-9);
        assert_eq!(fit.better(), WheelModel::Affine);
    }

    #[test]
    fn bad_wheel_data_is_refused() {
        assert_eq!(
            fit_wheel(&samples(0.1, 0.0, &[10.0, 20.0])),
            Err(WheelFitError::TooFewPoints { got: 2, need: 3 })
        );
        assert_eq!(
            fit_wheel(&samples(0.1, 100.0, &[10.0, 20.0, 30.0])),
            Err(WheelFitError::AllInDeadZone)
        );
        assert_eq!(
            fit_wheel(&samples(0.1, 25.0, &[10.0, 20.0, 30.0])),
            Err(WheelFitError::TooFewTurning { turning: 1, need: 2 })
        );
        assert!(matches!(
            fit_wheel(&samples(-0.1, 0.0, &[10.0, 20.0, 30.0])),
            Err(WheelFitError::NonPositiveGain { .. })
        ));
        let mut nan = samples(0.1, 0.0, &[10.0, 20.0, 30.0]);
        nan[1].omega_rad_s = f64::NAN;
        assert_eq!(fit_wheel(&nan), Err(WheelFitError::NotFinite { index: 1, what: "omega" }));
    }

    fn run(omega: [f64; 4], vx: Option<f64>, vy: Option<f64>, wz: Option<f64>) -> MotionSample {
        MotionSample { omega_rad_s: omega, vx_m_s: vx, vy_m_s: vy, wz_rad_s: wz }
    }

    #[test]
    fn exact_runs_give_the_seed_geometry() {
        let g = crate::Geometry::SEED;
        let mut runs = Vec::new();
        for (vx, vy, wz) in [(0.3, 0.0, 0.0), (0.0, -0.2, 0.0), (0.0, 0.0, 1.0), (0.1, 0.1, 0.5)] {
            let w = g.inverse(omni_protocol::Twist2::new(vx, vy, wz));
            runs.push(run(w, Some(vx), Some(vy), Some(wz)));
        }
        let fit = fit_geometry(&runs, None).unwrap();
        assert!((fit.wheel_radius_m.unwrap().value - 0.0305).abs() < 1e-12);
        assert!((fit.lx_plus_ly_m.unwrap().value - 0.1354).abs() < 1e-12);
        assert!(fit.warnings.is_empty(), "{:?}", fit.warnings);
        assert!(fit.translation_rms_m_s.unwrap() < 1e-12);
    }

    #[test]
    fn missing_kinds_of_run_leave_a_quantity_undetermined() {
        let g = crate::Geometry::SEED;
        let straight =
            |v: f64| run(g.inverse(omni_protocol::Twist2::new(v, 0.0, 0.0)), Some(v), None, None);
        let spin = |w: f64| {
            let mut omega = g.inverse(omni_protocol::Twist2::new(0.0, 0.0, w));
            omega[0] += 0.01; // noise: a little translation
            run(omega, Some(0.0), Some(0.0), Some(w))
        };
        let fit = fit_geometry(&[straight(0.2), straight(0.3)], None).unwrap();
        assert!(fit.lx_plus_ly_m.is_none());
        assert_eq!(fit.warnings, vec![GeometryWarning::LengthUndetermined]);

        let spins = [spin(1.0), spin(-0.5)];
        let fit = fit_geometry(&spins, None).unwrap();
        assert!(fit.wheel_radius_m.is_none() && fit.lx_plus_ly_m.is_none());
        assert!((fit.radius_over_length.unwrap().value - 0.0305 / 0.1354).abs() < 1e-3);
        assert_eq!(fit.warnings, vec![GeometryWarning::RadiusUndetermined]);
        let fit = fit_geometry(&spins, Some(0.0305)).unwrap();
        assert!((fit.lx_plus_ly_m.unwrap().value - 0.1354).abs() < 1e-3);
        assert!(fit.warnings.is_empty());

        let still = [run([0.0; 4], Some(0.0), None, Some(0.0))];
        assert_eq!(fit_geometry(&still, None), Err(GeometryFitError::NothingDetermined));
        assert_eq!(fit_geometry(&[], None), Err(GeometryFitError::NoSamples));
        let backwards = [run([1.0; 4], Some(-0.03), None, None)];
        assert!(matches!(
            fit_geometry(&backwards, None),
            Err(GeometryFitError::NotPositive { quantity: "r", .. })
        ));
    }
}
