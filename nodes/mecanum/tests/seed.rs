//! The drive mapping with `configs/robot.toml` sends what the seed's own code sends.

use omni_mecanum::RobotConfig;
use omni_protocol::Twist2;

/// The seed's `robot_follow_point`, by hand: `Omega = A v * calibration_parameters`, then
/// `setFourMotors(-Omega[2], Omega[1], -Omega[0], Omega[3])` on a class that sends its four
/// arguments to ports 11, 2, 3, 10. Returns (port, duty) pairs, duties rounded.
fn seed_frames(vx: f64, vy: f64, omega: f64) -> Vec<(u8, i16)> {
    let (l, r) = (0.1354, 0.0305);
    let a = [[1.0, -1.0, -l], [1.0, 1.0, l], [1.0, 1.0, -l], [1.0, -1.0, l]];
    let calibration_parameters = 100.0 / 14.1124;
    let big_omega: Vec<f64> = a
        .iter()
        .map(|row| (row[0] * vx + row[1] * vy + row[2] * omega) / r * calibration_parameters)
        .collect();
    let args = [-big_omega[2], big_omega[1], -big_omega[0], big_omega[3]];
    let mut frames: Vec<(u8, i16)> =
        [11u8, 2, 3, 10].iter().zip(args).map(|(&p, d)| (p, d.round() as i16)).collect();
    frames.sort();
    frames
}

#[test]
fn drive_mapping_reproduces_the_seed() {
    let model = RobotConfig::seed().drive_model();
    for (vx, vy, wz) in [
        (0.3, 0.0, 0.0),
        (0.0, 0.2, 0.0),
        (0.0, 0.0, 0.698),
        (0.1, -0.15, 0.3),
        (-0.2, 0.05, -0.5),
        (0.12, 0.12, 0.0),
    ] {
        let out = model.drive(Twist2::new(vx, vy, wz)).unwrap();
        assert_eq!(out.scale, 1.0, "the seed never saturates these");
        let mut ours = model.motor_commands(out.duty).to_vec();
        ours.sort();
        assert_eq!(ours, seed_frames(vx, vy, wz), "twist ({vx}, {vy}, {wz})");
    }
}
