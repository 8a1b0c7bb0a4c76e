//! The sweep's pure parts: duty lists, the plan, the template, the bridge's verdict.

use super::*;

#[test]
fn duties_expand_ellipses() {
    assert_eq!(
        parse_duties("20,40,...,200").unwrap(),
        (1..=10).map(|k| k * 20).collect::<Vec<i16>>()
    );
    assert_eq!(parse_duties("-50, 30").unwrap(), vec![-50, 30]);
    assert_eq!(parse_duties("200,150,...,0").unwrap(), vec![200, 150, 100, 50, 0]);
    assert_eq!(parse_duties("10,20,...,40,-10").unwrap(), vec![10, 20, 30, 40, -10]);
    for bad in [
        "",
        "20,...,200",
        "20,40,...",
        "20,40,...,210",
        "20,20,...,40",
        "300",
        "x",
        "40,20,...,100",
    ] {
        assert!(parse_duties(bad).is_err(), "{bad}");
    }
    assert!(parse_duties("20,40,...,210").unwrap_err().to_string().contains("does not reach 210"));
}

#[test]
fn plan_and_template() {
    let steps = plan(WheelChoice::All, &[20, -20]);
    assert_eq!(steps.len(), 8);
    assert_eq!(steps[2], SweepStep { wheel: Wheel::FrontRight, duty: 20 });
    let t = template(&steps[..2], 3.0);
    assert!(t.ends_with("wheel,duty,revolutions,seconds\nfl,20,,3\nfl,-20,,3\n"), "{t}");
}

#[test]
fn bridge_verdicts() {
    let step = SweepStep { wheel: Wheel::RearLeft, duty: 120 };
    let state = |d: i16| WheelState {
        header: Header::default(),
        omega: [0.0; 4],
        duty: [0, 0, d, 0],
        angle_rad: [0.0; 4],
    };
    assert_eq!(bridge_verdict(step, &state(120)), BridgeVerdict::Obeying);
    assert_eq!(bridge_verdict(step, &state(100)), BridgeVerdict::Obeying, "clamped by max_duty");
    assert_eq!(bridge_verdict(step, &state(0)), BridgeVerdict::Ignoring { reported: 0 });
    assert_eq!(bridge_verdict(step, &state(-120)), BridgeVerdict::Ignoring { reported: -120 });
}
