//! The motor bridge as a real `omni motor-bridge` process, against the MegaPi emulator on a pty
//! (in this process, so its records and the test share one clock). Each test has its own
//! router port, robot name and pty link path, and kills its children on every path.

mod common;

use common::*;

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use omni_mecanum::RobotConfig;
use omni_protocol::codec::{Message, encode};
use omni_protocol::{Header, Pose2, PoseEstimate, Twist2, TwistCmd, WheelState};
use omni_tests::eventually;

/// The seed's `robot_follow_point`, by hand: `Omega = A v * calibration_parameters`, then
/// `setFourMotors(-Omega[2], Omega[1], -Omega[0], Omega[3])` on a class that sends its four
/// arguments to ports 11, 2, 3, 10, rounded. Port -> duty.
fn seed_frames(vx: f64, vy: f64, omega: f64) -> BTreeMap<u8, i16> {
    let (l, r) = (0.1354, 0.0305);
    let a = [[1.0, -1.0, -l], [1.0, 1.0, l], [1.0, 1.0, -l], [1.0, -1.0, l]];
    let calibration_parameters = 100.0 / 14.1124;
    let big: Vec<f64> = a
        .iter()
        .map(|row| (row[0] * vx + row[1] * vy + row[2] * omega) / r * calibration_parameters)
        .collect();
    let args = [-big[2], big[1], -big[0], big[3]];
    SEED_PORTS.iter().zip(args).map(|(&p, d)| (p, d.round() as i16)).collect()
}

#[test]
fn frames_on_the_wire_are_what_the_seed_sends() {
    let rig = Rig::new("seed", &[]);
    for (vx, vy, wz) in [
        (0.3, 0.0, 0.0),
        (0.0, 0.2, 0.0),
        (0.0, 0.0, 0.698),
        (0.1, -0.15, 0.3),
        (-0.2, 0.05, -0.5),
        (0.12, 0.12, 0.0),
    ] {
        let expected = seed_frames(vx, vy, wz);
        rig.zenoh.drive(Some(Twist2::new(vx, vy, wz)));
        let (ok, records) = rig.emu().wait_for(TIMEOUT, |r| {
            let n = r.len();
            n >= 4 && duties_after(r, n - 4) == expected
        });
        let n = records.len();
        assert!(
            ok,
            "twist ({vx}, {vy}, {wz}): got {:?}, seed {expected:?}",
            duties_after(&records, n.saturating_sub(4))
        );
    }
}

/// How far past command_timeout the deadman tests let the zeros come: far beyond any
/// scheduling delay seen under load (75 ms), short of the timer's 0.5 s safety net.
const DEADMAN_CATCH_S: f64 = 0.25;

#[test]
fn deadman_zeroes_the_wire_after_the_twist_publisher_is_killed() {
    // No keepalive: then the last nonzero frame is the last twist's own write, and the time from
    // it to the zeros is the deadman's, measured on the board's side of the wire.
    let mut rig = Rig::new("deadman", &["--keepalive-ms", "0"]);
    let timeout_s = RobotConfig::seed().safety.command_timeout_s;
    let common = rig.stack.common_args();
    let mut args = vec!["drive", "--vx", "0.2", "--duration", "60", "--rate", "50"];
    args.extend(common.iter().map(String::as_str));
    let mut drive = omni_tests::spawn("drive", &args, &[]);
    let start = rig.emu().records().len();
    let (ok, _) = rig.emu().wait_for(STARTUP, |r| any_nonzero(r, start));
    assert!(ok, "omni drive never moved the motors:\n{}", drive.log());
    // Several twists' worth of frames, then kill -9: no goodbye zero from the publisher.
    let moving = rig.emu().records().len();
    assert!(rig.emu().wait_for(TIMEOUT, |r| r.len() >= moving + 20).0);
    let killed_at = Instant::now();
    drive.kill9();
    let (ok, records) = rig.emu().wait_for(TIMEOUT, |r| deadman_gap(r).is_some());
    assert!(ok, "the motors were never zeroed:\n{}", rig.bridge().log());
    let gap_s = deadman_gap(&records).expect("waited for").as_secs_f64();
    let after_kill = records.last().expect("zeros").at.saturating_duration_since(killed_at);
    // The bridge logs the firing after its write returned: the board may see the zeros first.
    let bridge = rig.bridge();
    eventually("the bridge's deadman line in its log", TIMEOUT, || {
        !deadman_lateness_s(&bridge.log()).is_empty()
    });
    let log = bridge.log();
    let late_s = deadman_lateness_s(&log);
    eprintln!(
        "deadman: zeros {gap_s:.4} s after the last command frame, {:.4} s after kill -9; the \
         bridge's zeros {:?} s after its deadline",
        after_kill.as_secs_f64(),
        late_s
    );
    // Not early: command_timeout of silence comes first (half of it here, as the last command
    // frame itself can reach the board late on a loaded machine).
    assert!(gap_s >= timeout_s * 0.5, "zeros only {gap_s:.4} s after the last command");
    // The zeros are the deadman's, reported by the bridge as such.
    assert_eq!(late_s.len(), 1, "one deadman line in the log:\n{log}");
    // How late is a timing figure, not a test's business on a shared machine: the bound to hold
    // is 20 ms, measured under load by `cargo bench -p omni-motor-bridge --bench deadman`
    // (BENCHMARKS.md), and the core's mock-clock test pins the wake to the deadline. This only
    // catches a deadman that waits for something else (the next command, the timer's 0.5 s
    // safety net), which no scheduling hiccup explains.
    assert!(
        gap_s <= timeout_s + DEADMAN_CATCH_S,
        "zeros {gap_s:.4} s after the last command: the deadman did not fire at its deadline \
         (the bridge says {late_s:?} s late)"
    );
    assert!(rig.bridge().is_running());
}

#[test]
fn estop_latches_until_released() {
    let mut rig = Rig::new("estop", &[]);
    rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.1)));
    rig.wait_moving(4);
    let before = rig.emu().records().len();
    rig.omni(&["estop", "--reason", "test"]);
    let (ok, records) = rig.emu().wait_for(TIMEOUT, |r| all_zero(&duties_after(r, before)));
    assert!(ok, "e-stop did not zero the motors");
    // Twists keep coming (every 20 ms): they are ignored while latched.
    let zeroed = records.len();
    let sent = rig.zenoh.twists_sent.load(Ordering::Relaxed);
    let (moved, records) =
        rig.emu().wait_for(Duration::from_millis(600), |r| any_nonzero(r, zeroed));
    assert!(!moved, "a twist moved a motor through a latched e-stop");
    assert!(rig.zenoh.twists_sent.load(Ordering::Relaxed) >= sent + 5, "twists kept coming");
    assert!(records.len() > zeroed, "the keepalive repeats the zeros");
    let log = rig.bridge().log();
    assert_eq!(log.matches("E-STOP engaged").count(), 1, "logged once, repeats ignored: {log}");
    rig.omni(&["estop", "--release"]);
    rig.wait_moving(records.len());
    assert!(rig.bridge().is_running());
    // An e-stop nobody hears is an error, not a success.
    let (code, _, err) = omni_tests::run(
        &["estop", "--wait", "0.5", "--robot", "nobody-here", "--connect", &rig.stack.endpoint()],
        TIMEOUT,
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("NOT known to be engaged"), "{err}");
}

#[test]
fn omni_drive_jogs_then_leaves_the_motors_at_zero() {
    let rig = Rig::new("drive", &[]);
    rig.omni(&["drive", "--vx", "0.1", "--vy", "-0.1", "--duration", "0.3"]);
    let expected = seed_frames(0.1, -0.1, 0.0);
    let (ok, records) = rig.emu().wait_for(TIMEOUT, |r| {
        r.windows(4).any(|w| duties_after(w, 0) == expected)
            && all_zero(&duties_after(r, r.len() - 4))
    });
    assert!(ok, "{:?}", duties_after(&records, records.len() - 4));
}

#[test]
fn every_stop_signal_leaves_zeros_last_on_the_wire() {
    // SIGHUP: what a bridge started over SSH gets when the session drops.
    for (sig, name) in [
        (libc::SIGTERM, "SIGTERM"),
        (libc::SIGINT, "SIGINT"),
        (libc::SIGHUP, "SIGHUP"),
        (libc::SIGQUIT, "SIGQUIT"),
    ] {
        let mut rig = Rig::new(&format!("stop-{name}"), &[]);
        rig.zenoh.drive(Some(Twist2::new(0.25, 0.0, 0.0)));
        rig.wait_moving(4);
        rig.bridge().signal(sig);
        let status = rig
            .bridge()
            .wait_exit(TIMEOUT)
            .unwrap_or_else(|| panic!("the bridge did not stop on {name}"));
        assert!(status.success(), "{name}: {status}\n{}", rig.bridge().log());
        // Once the board has seen the port close it has read everything written before.
        assert!(rig.emu().wait_for_close(TIMEOUT), "{name}");
        let records = rig.emu().records();
        let n = records.len();
        let last: Vec<(u8, i16)> = records[n - 4..].iter().map(|r| (r.port, r.duty)).collect();
        assert_eq!(last, vec![(3, 0), (2, 0), (11, 0), (10, 0)], "{name}: zeros last on the wire");
        let log = rig.bridge().log();
        assert!(log.contains("motors zeroed, port closed") && log.contains(name), "{name}: {log}");
    }
}

/// Undecodable or refused samples on `cmd/twist`, each with the right type's encoding unless
/// said otherwise.
fn garbage() -> Vec<(Vec<u8>, &'static str)> {
    let twist = |t: Twist2| encode(&TwistCmd { header: Header::default(), twist: t });
    let mut nan = twist(Twist2::new(0.3, 0.0, 0.0));
    let n = nan.len();
    nan[n - 8..].copy_from_slice(&f64::NAN.to_le_bytes());
    let pose = encode(&PoseEstimate {
        header: Header::default(),
        pose: Pose2::new(1.0, 2.0, 3.0),
        twist: Twist2::ZERO,
        gaps: 0,
        last_gap_s: 0.0,
        covariance: [0.0; 6],
        through: None,
    });
    let valid = twist(Twist2::new(0.3, 0.0, 0.0));
    vec![
        (vec![0xff; 7], TwistCmd::ENCODING),
        (vec![], TwistCmd::ENCODING),
        (valid[..valid.len() - 3].to_vec(), TwistCmd::ENCODING),
        (nan, TwistCmd::ENCODING),
        // Decodes, but absurd: refused by the sanity bound.
        (twist(Twist2::new(50.0, 0.0, 0.0)), TwistCmd::ENCODING),
        (twist(Twist2::new(0.0, 0.0, f64::INFINITY)), TwistCmd::ENCODING),
        // A pose on the twist key, and a twist under another type's name.
        (pose, PoseEstimate::ENCODING),
        (valid, WheelState::ENCODING),
    ]
}

#[test]
fn garbage_on_cmd_twist_gives_nothing_but_zeros() {
    let mut rig = Rig::new("garbage", &[]);
    let samples = garbage();
    for _ in 0..10 {
        for (bytes, encoding) in &samples {
            rig.zenoh.put_raw_twist(bytes.clone(), encoding);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    eventually("the bridge to log the bad samples", TIMEOUT, || {
        rig.bridge().log().contains("command refused")
    });
    let records = rig.emu().records();
    assert!(records.len() > 4, "the keepalive went on");
    assert!(records.iter().all(|r| r.duty == 0), "garbage moved a motor: {records:?}");
    assert!(rig.bridge().is_running());

    // While good twists flow (faster than the deadman), garbage still stops the motors.
    rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.0)));
    let moving = rig.wait_moving(records.len()).len();
    let (bytes, encoding) = samples[0].clone();
    let deadline = Instant::now() + TIMEOUT;
    loop {
        rig.zenoh.put_raw_twist(bytes.clone(), encoding);
        if rig.emu().wait_for(Duration::from_millis(50), |r| all_zero(&duties_after(r, moving))).0 {
            break;
        }
        assert!(Instant::now() < deadline, "garbage among good twists never stopped the motors");
    }
}

#[test]
fn unplugged_board_is_retried_and_zeroed_first_when_back() {
    let mut rig = Rig::new("unplug", &[]);
    rig.zenoh.drive(Some(Twist2::new(0.2, 0.0, 0.0)));
    rig.wait_moving(4);
    // Pull the cable: the pty master goes away.
    drop(rig.emu.take());
    eventually("the bridge to notice the unplugged board", TIMEOUT, || {
        rig.bridge().log().contains("serial link lost")
    });
    // It keeps publishing the wheel state, keeps running, keeps retrying.
    let states = rig.zenoh.wheel_states.load(Ordering::Relaxed);
    eventually("state/wheels while unplugged", TIMEOUT, || {
        rig.zenoh.wheel_states.load(Ordering::Relaxed) >= states + 5
    });
    assert!(rig.bridge().is_running());
    // Plug a board in at the same path: zeros first, then the live twist again.
    rig.emu = Some(emulator(&rig.link));
    let records = rig.wait_moving(0);
    let first: Vec<(u8, i16)> = records[..4].iter().map(|r| (r.port, r.duty)).collect();
    assert_eq!(first, vec![(3, 0), (2, 0), (11, 0), (10, 0)], "zeros first after reconnecting");
    assert!(rig.bridge().is_running());
    let log = rig.bridge().log();
    assert_eq!(log.matches("port open; zeroing the motors").count(), 2, "{log}");
}
