//! One intake: the same table of raw samples (garbage included) through the motor bridge's
//! core and the simulator's core gives the same wheels and the same `state/bridge` at every
//! step, because both decode and arbitrate with the one `omni_mecanum::Intake`.

use omni_mecanum::{Heard, RobotConfig, SafetyGate};
use omni_motor_bridge::BridgeConfig;
use omni_motor_bridge::core::BridgeCore;
use omni_protocol::codec::Message;
use omni_protocol::{
    BridgeStatus, EStop, EStopRelease, Header, Pose2, PoseEstimate, Twist2, TwistCmd, encode,
};
use omni_simulator::{PlantConfig, SimulatorCore};

fn twist(vx: f64, vy: f64, wz: f64) -> (Vec<u8>, &'static str) {
    (
        encode(&TwistCmd { header: Header::default(), twist: Twist2::new(vx, vy, wz) }),
        TwistCmd::ENCODING,
    )
}

/// (time, topic, payload, encoding, the wheels must be stopped after it).
type Row = (f64, &'static str, Vec<u8>, &'static str, Option<bool>);

fn table() -> Vec<Row> {
    let (fwd, enc) = twist(0.2, 0.0, 0.0);
    let (left, _) = twist(0.0, 0.2, 0.0);
    let (absurd, _) = twist(9.0, 0.0, 0.0);
    let mut nan = fwd.clone();
    let n = nan.len();
    nan[n - 8..].copy_from_slice(&f64::NAN.to_le_bytes());
    let pose = encode(&PoseEstimate {
        header: Header::default(),
        pose: Pose2::default(),
        twist: Twist2::ZERO,
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: None,
    });
    let estop = encode(&EStop::new(Header::default(), "table"));
    let release = encode(&EStopRelease::new(Header::default(), "table"));
    vec![
        (0.10, "cmd/twist/controller", fwd.clone(), enc, Some(false)),
        (0.15, "cmd/twist/teleop", left.clone(), enc, Some(false)),
        // The controller is ignored while teleop is fresh, never mixed in.
        (0.20, "cmd/twist/controller", fwd.clone(), enc, Some(false)),
        // Garbage from teleop: teleop commands zero, and it still outranks the controller.
        (0.25, "cmd/twist/teleop", vec![0xff; 5], enc, Some(true)),
        (0.30, "cmd/twist/controller", fwd.clone(), enc, Some(true)),
        (0.60, "cmd/twist/controller", fwd.clone(), enc, Some(false)),
        (0.65, "cmd/twist/controller", nan, enc, Some(true)),
        (0.70, "cmd/twist/controller", fwd.clone(), enc, Some(false)),
        (0.75, "cmd/twist/controller", absurd, enc, Some(true)),
        (0.80, "cmd/twist/controller", pose, PoseEstimate::ENCODING, Some(true)),
        (0.85, "cmd/twist/controller", fwd.clone(), enc, Some(false)),
        (0.90, "cmd/twist/joystick", left.clone(), enc, Some(false)),
        // Any sample on the e-stop key latches; nothing moves until a valid release.
        (0.95, "cmd/estop", b"garbage".to_vec(), EStop::ENCODING, Some(true)),
        (1.00, "cmd/twist/controller", fwd.clone(), enc, Some(true)),
        (1.05, "cmd/estop_release", b"junk".to_vec(), EStopRelease::ENCODING, Some(true)),
        (1.10, "cmd/twist/controller", fwd.clone(), enc, Some(true)),
        (1.15, "cmd/estop_release", release, EStopRelease::ENCODING, Some(true)),
        (1.20, "cmd/twist/teleop", left, enc, Some(false)),
        (1.25, "cmd/estop", estop, EStop::ENCODING, Some(true)),
        (1.30, "cmd/other", fwd, enc, Some(true)),
        // The deadman: nothing fresh by now.
        (2.00, "cmd/other", vec![], enc, None),
    ]
}

/// What `state/bridge` says about the intake (the link's part differs by design).
fn gist(s: &BridgeStatus) -> BridgeStatus {
    BridgeStatus {
        node: String::new(),
        link: omni_protocol::LinkStatus::Closed,
        link_error: None,
        firmware: None,
        updates_per_s: 0.0,
        header: Header::default(),
        ..s.clone()
    }
}

#[test]
fn the_bridge_and_the_simulator_obey_the_same_table_identically() {
    let robot = RobotConfig::seed();
    let gate = SafetyGate::new(robot.drive_model(), robot.safety, &robot.sources);
    let config = BridgeConfig { settle_s: 0.0, request_version: false, ..BridgeConfig::default() };
    let mut bridge = BridgeCore::new(gate, config, 0.0);
    assert!(bridge.step(0.0, None).open);
    bridge.on_link_up(0.0);
    bridge.step(0.0, None);
    let mut sim = SimulatorCore::new(&robot, &PlantConfig::default(), Pose2::default());
    let mut last_t = 0.0;
    for (i, (t, topic, payload, encoding, stopped)) in table().into_iter().enumerate() {
        let a = bridge.on_sample(topic, encoding, &payload, t);
        let b = sim.on_sample(topic, encoding, &payload, t);
        assert_eq!(
            std::mem::discriminant(&a),
            std::mem::discriminant(&b),
            "row {i}: {a:?} vs {b:?}"
        );
        if topic == "cmd/other" {
            assert_eq!(a, Heard::NotACommand);
        }
        // Both act on it: the bridge writes when its link can take it (well within 5 ms).
        let after = t + 0.005;
        let mut s = t;
        while s < after {
            bridge.step(s, None);
            s = bridge.next_wake_s(s).min(after);
        }
        bridge.step(after, None);
        let sim_step = sim.advance(after, after - last_t);
        last_t = after;
        let (duty_bridge, duty_sim) = (bridge.report().duty, sim_step.wheels.duty);
        assert_eq!(duty_bridge, duty_sim, "row {i} ({topic}): wheels differ");
        if let Some(stopped) = stopped {
            assert_eq!(duty_sim == [0; 4], stopped, "row {i} ({topic}): {duty_sim:?}");
        }
        assert_eq!(gist(&bridge.status(after)), gist(&sim.status()), "row {i} ({topic}): status");
    }
    let end = sim.status();
    assert!(end.estop.is_some() && end.source.is_none() && end.refused == 7, "{end:?}");
}
