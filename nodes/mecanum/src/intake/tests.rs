use omni_protocol::{Header, Twist2, encode};

use super::*;
use crate::robot::RobotConfig;

fn intake() -> Intake {
    let robot = RobotConfig::seed();
    Intake::new(SafetyGate::new(robot.drive_model(), robot.safety, &robot.sources))
}

fn twist(vx: f64) -> (Vec<u8>, &'static str) {
    (
        encode(&TwistCmd { header: Header::default(), twist: Twist2::new(vx, 0.0, 0.0) }),
        TwistCmd::ENCODING,
    )
}

#[test]
fn any_sample_on_the_estop_key_engages() {
    let estop = encode(&EStop::new(Header::default(), "button"));
    for (encoding, payload, undecodable) in [
        (EStop::ENCODING, estop.clone(), false),
        (EStop::ENCODING, b"garbage".to_vec(), true),
        ("application/x-omni-bincode;omni.EStop/1", estop.clone(), true),
        ("text/plain", b"stop".to_vec(), true),
        (EStop::ENCODING, vec![], true),
    ] {
        let mut i = intake();
        let (bytes, enc) = twist(0.2);
        i.on_sample("cmd/twist/controller", enc, &bytes, 0.0);
        let heard = i.on_sample("cmd/estop", encoding, &payload, 0.01);
        let Heard::Engaged { first: true, undecodable: u, reason } = heard else {
            panic!("{encoding} {payload:?}: {heard:?}")
        };
        assert_eq!(u.is_some(), undecodable, "{reason}");
        assert!(i.gate().estop_engaged());
        assert_eq!(i.gate_mut().output(0.02).duty, [0; 4]);
    }
}

#[test]
fn only_a_valid_release_releases() {
    let mut i = intake();
    i.on_sample("cmd/estop", EStop::ENCODING, &encode(&EStop::new(Header::default(), "x")), 0.0);
    let heard = i.on_sample("cmd/estop_release", EStopRelease::ENCODING, b"junk", 0.1);
    assert!(matches!(heard, Heard::BadRelease(_)), "{heard:?}");
    assert!(i.gate().estop_engaged());
    let release = encode(&EStopRelease::new(Header::default(), "checked"));
    let heard = i.on_sample("cmd/estop_release", EStopRelease::ENCODING, &release, 0.2);
    assert_eq!(heard, Heard::Released { reason: "checked".into(), was_latched: true });
    assert!(!i.gate().estop_engaged());
}

#[test]
fn twists_by_source_and_garbage_stops() {
    let mut i = intake();
    let (bytes, enc) = twist(0.2);
    assert_eq!(i.on_sample("cmd/twist/controller", enc, &bytes, 0.0), Heard::Command);
    assert_ne!(i.gate_mut().output(0.0).duty, [0; 4]);
    let heard = i.on_sample("cmd/twist/controller", enc, b"\x01\x02", 0.05);
    assert!(matches!(heard, Heard::Refused(GateError::Undecodable { .. })), "{heard:?}");
    assert_eq!(i.gate_mut().output(0.05).duty, [0; 4]);
    let heard = i.on_sample("cmd/twist/joystick", enc, &bytes, 0.1);
    assert!(matches!(heard, Heard::Refused(GateError::UnknownSource { .. })), "{heard:?}");
    assert_eq!(i.on_sample("cmd/other", enc, &bytes, 0.1), Heard::NotACommand);
    // The old schema's key, without a source: refused and counted, not silently ignored.
    let heard = i.on_sample("cmd/twist", enc, &bytes, 0.1);
    assert!(format!("{heard:?}").contains("names no source"), "{heard:?}");
    let status = i.status("test", LinkStatus::Simulated);
    assert_eq!((status.refused, status.source.as_deref()), (3, Some("controller")));
}

#[test]
fn status_is_paced_and_immediate_on_change() {
    let i = intake();
    let mut pacer = StatusPacer::new(0.5);
    let s = i.status("bridge", LinkStatus::Open);
    assert!(pacer.due(&s, 0.0));
    assert!(!pacer.due(&s, 0.2));
    let mut latched = s.clone();
    latched.estop = Some("button".into());
    assert!(pacer.due(&latched, 0.21), "a change goes out at once");
    assert!(!pacer.due(&latched, 0.3));
    assert!(pacer.due(&latched, 0.71));
    assert_eq!(pacer.next_due_s(), 1.21);
}
