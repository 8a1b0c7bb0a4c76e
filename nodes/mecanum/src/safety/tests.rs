use super::*;
use crate::robot::RobotConfig;

fn gate() -> SafetyGate {
    let robot = RobotConfig::seed();
    SafetyGate::new(robot.drive_model(), robot.safety, &robot.sources)
}

const FWD: Twist2 = Twist2::new(0.2, 0.0, 0.0);
const LEFT: Twist2 = Twist2::new(0.0, 0.2, 0.0);

#[test]
fn deadman_zeroes_after_the_timeout() {
    let mut g = gate();
    assert_eq!(g.output(0.0), DriveOutput::STOP);
    g.on_twist("controller", FWD, 1.0).unwrap();
    assert_ne!(g.output(1.29).duty, [0; 4]);
    assert_eq!(g.deadline_s(), Some(1.3));
    assert!(!g.stopped_at(1.29) && g.stopped_at(1.31));
    assert_eq!(g.output(1.31), DriveOutput::STOP);
    assert_eq!(g.state(), GateState::Deadman);
    assert_eq!(g.obeyed_source(), None);
    g.on_twist("controller", FWD, 2.0).unwrap();
    assert_eq!(g.state(), GateState::Driving);
}

#[test]
fn the_highest_fresh_source_wins_and_control_returns_after_its_timeout() {
    let mut g = gate();
    let m = RobotConfig::seed().drive_model();
    let (fwd, left) = (m.drive(FWD).unwrap(), m.drive(LEFT).unwrap());
    g.on_twist("controller", FWD, 0.0).unwrap();
    assert_eq!((g.output(0.0), g.obeyed_source()), (fwd, Some("controller")));
    // teleop speaks: obeyed at once, the controller ignored while teleop is fresh.
    g.on_twist("teleop", LEFT, 0.1).unwrap();
    assert_eq!((g.output(0.1), g.obeyed_source()), (left, Some("teleop")));
    for i in 0..5 {
        let t = 0.15 + 0.05 * i as f64;
        g.on_twist("controller", FWD, t).unwrap();
        assert_eq!(g.output(t), left, "never a mix");
    }
    assert_eq!(g.deadline_s(), Some(0.4), "teleop's timeout");
    // teleop silent past its timeout: the controller, still fresh, is obeyed again.
    assert_eq!((g.output(0.41), g.obeyed_source()), (fwd, Some("controller")));
    // ...until it too falls silent.
    assert_eq!(g.output(0.36 + 0.3), DriveOutput::STOP);
    assert_eq!(g.state(), GateState::Deadman);
}

#[test]
fn a_lower_source_cannot_unstop_a_refused_higher_one() {
    let mut g = gate();
    g.on_twist("teleop", FWD, 0.0).unwrap();
    assert!(g.on_undecodable("teleop", "garbage", 0.1).to_string().contains("garbage"));
    assert_eq!(g.output(0.1), DriveOutput::STOP);
    assert_eq!(g.state(), GateState::Rejected);
    g.on_twist("controller", FWD, 0.2).unwrap();
    assert_eq!(g.output(0.2), DriveOutput::STOP, "teleop's zero still rules");
    assert_ne!(g.output(0.45).duty, [0; 4], "then the controller");
}

#[test]
fn unknown_sources_are_refused_and_counted() {
    let mut g = gate();
    let err = g.on_twist("joystick", FWD, 0.0).unwrap_err().to_string();
    assert!(err.contains("joystick") && err.contains("teleop, controller"), "{err}");
    assert_eq!(g.output(0.0), DriveOutput::STOP);
    assert_eq!((g.refused(), g.last_refusal()), (1, Some(err.as_str())));
}

#[test]
fn estop_latches_until_released() {
    let mut g = gate();
    g.on_twist("controller", FWD, 0.0).unwrap();
    assert!(g.engage("test"));
    assert!(!g.engage("again"), "a repeat");
    assert_eq!(g.estop(), Some("again"), "the newest engage's reason is shown");
    assert_eq!(g.output(0.01), DriveOutput::STOP);
    assert!(matches!(g.on_twist("teleop", FWD, 0.02), Err(GateError::EStopped(_))));
    assert_eq!(g.output(0.03), DriveOutput::STOP);
    assert_eq!(g.deadline_s(), None);
    assert!(g.release());
    assert!(!g.release());
    assert_eq!(g.output(0.04), DriveOutput::STOP, "the old command is forgotten");
    g.on_twist("controller", FWD, 0.05).unwrap();
    assert_ne!(g.output(0.06).duty, [0; 4]);
}

#[test]
fn bad_twists_zero_the_wheels() {
    let mut g = gate();
    for bad in [
        Twist2::new(f64::NAN, 0.0, 0.0),
        Twist2::new(0.0, f64::INFINITY, 0.0),
        Twist2::new(3.0, 0.0, 0.0),
        Twist2::new(0.0, 0.0, -50.0),
    ] {
        g.on_twist("controller", FWD, 0.0).unwrap();
        assert!(g.on_twist("controller", bad, 0.1).is_err(), "{bad:?}");
        assert_eq!(g.output(0.1), DriveOutput::STOP);
        assert_eq!(g.state(), GateState::Rejected);
    }
}

#[test]
fn raw_duties_need_calibration_mode() {
    let mut g = gate();
    assert_eq!(g.on_wheel_duty(Wheel::FrontLeft, 80, 0.0), Err(GateError::CalibrationNotAllowed));
    let mut g = gate().allow_calibration(true);
    g.on_wheel_duty(Wheel::FrontLeft, 80, 0.0).unwrap();
    assert_eq!(g.output(0.1).duty, [80, 0, 0, 0]);
    assert_eq!(g.obeyed_source(), Some(CALIBRATION_SOURCE));
    assert_eq!(g.output(0.5).duty, [0; 4], "the deadman covers raw duties too");
    // The calibration slot outranks every source: no twist can speak as it.
    assert!(g.on_twist(CALIBRATION_SOURCE, FWD, 0.6).is_err());
    assert_eq!(g.output(0.6).duty, [0; 4]);
}
