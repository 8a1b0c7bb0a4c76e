//! The core's decisions, step by step on a simulated clock.

use super::*;
use omni_mecanum::RobotConfig;

const UPDATE_S: f64 = 0.003125;
/// An update's time on the model's line, which runs at `LINE_RATE_SHARE` of the baud rate.
const MODEL_UPDATE_S: f64 = UPDATE_S / crate::config::LINE_RATE_SHARE;

fn config() -> BridgeConfig {
    BridgeConfig { settle_s: 0.0, request_version: false, ..BridgeConfig::default() }
}

fn core_with(config: BridgeConfig) -> BridgeCore {
    let robot = RobotConfig::seed();
    let gate =
        SafetyGate::new(robot.drive_model(), robot.safety, &robot.sources).allow_calibration(true);
    BridgeCore::new(gate, config, 0.0)
}

/// A bridge whose port is open and zeroed at t = 0.
fn serving(config: BridgeConfig) -> BridgeCore {
    let mut core = core_with(config);
    assert!(core.step(0.0, None).open);
    core.on_link_up(0.0);
    let first = core.step(0.0, None).write.unwrap();
    assert_eq!(first.reason, WriteReason::ZeroOnOpen);
    core
}

fn duties(u: &Update) -> [i16; 4] {
    u.commands.map(|(_, d)| d)
}

/// Runs the core from `from_s` to `to_s` the way the shell does (waking when it says), with
/// no new input; returns the updates written, with their times.
fn run(core: &mut BridgeCore, from_s: f64, to_s: f64) -> Vec<(f64, Update)> {
    let mut t = from_s;
    let mut out = Vec::new();
    for _ in 0..100_000 {
        if t > to_s {
            return out;
        }
        if let Some(u) = core.step(t, None).write {
            out.push((t, u));
        }
        let next = core.next_wake_s(t);
        assert!(next > t, "the core must not ask to be woken again at once");
        t = next;
    }
    panic!("the core never got to {to_s}");
}

#[test]
fn zero_on_open_then_after_settling_then_serve() {
    let mut core = core_with(BridgeConfig { settle_s: 1.0, ..BridgeConfig::default() });
    let step = core.step(0.0, None);
    assert!(step.open && step.write.is_none());
    core.on_link_up(0.0);
    let first = core.step(0.0, None).write.unwrap();
    assert_eq!((first.reason, duties(&first)), (WriteReason::ZeroOnOpen, [0; 4]));
    assert_eq!(first.bytes.len(), 36);
    // A twist during the settle time is held back (the board may be resetting) ...
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.5).unwrap();
    assert_eq!(core.step(0.5, None).write, None);
    assert_eq!(core.gate_state(), GateState::Driving);
    // ... and has timed out when the settle time ends.
    let writes = run(&mut core, 0.5, 1.0);
    assert_eq!(core.gate_state(), GateState::Deadman);
    assert_eq!(writes.len(), 1);
    let (t, zero) = &writes[0];
    assert_eq!((*t, zero.reason, duties(zero)), (1.0, WriteReason::ZeroOnOpen, [0; 4]));
    // The version request rides behind the zeros, once.
    assert_eq!(&zero.bytes[..36], &wire::motor_update(&zero.commands));
    assert_eq!(&zero.bytes[36..], &wire::version_request(0));
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 1.1).unwrap();
    let u = core.step(1.1, None).write.unwrap();
    assert_eq!((u.reason, u.bytes.len()), (WriteReason::Command, 36));
    assert_ne!(duties(&u), [0; 4]);
}

#[test]
fn twists_map_to_wired_frames() {
    let mut core = serving(config());
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
    let u = core.step(0.01, None).write.unwrap();
    // 0.2 / 0.0305 / 0.141124 = 46.47 -> 46 on every wheel; left wheels reversed.
    assert_eq!(u.commands, [(3, -46), (2, 46), (11, -46), (10, 46)]);
    assert_eq!(u.bytes, wire::motor_update(&u.commands).to_vec());
    assert_eq!(u.report.duty, [46; 4]);
    assert!((u.report.omega[0] - 46.0 * 0.141124).abs() < 1e-12);
}

#[test]
fn only_the_newest_command_is_written_at_the_link_rate() {
    let mut core = serving(config());
    // The opening zeros occupy the link until 3.125 ms; twists arrive every 0.5 ms.
    let mut written = Vec::new();
    let mut newest = 0;
    for i in 1..=200 {
        let t = i as f64 * 0.0005;
        newest = i;
        core.on_twist("controller", Twist2::new(0.001 * f64::from(i % 100), 0.0, 0.0), t).unwrap();
        if let Some(u) = core.step(t, None).write {
            written.push((t, newest, u));
        }
    }
    // 0.1 s of link time is 32 updates; pacing at 0.5 ms resolution writes about 28.
    assert!((25..=33).contains(&written.len()), "{}", written.len());
    for pair in written.windows(2) {
        let gap = pair[1].0 - pair[0].0;
        assert!(gap >= UPDATE_S * 0.5 - 1e-9, "never more than one update queued: {gap}");
    }
    let (_, last_seq, last) = written.last().unwrap();
    assert!(newest - last_seq < 8, "the last write carries a recent twist");
    assert_eq!(last.reason, WriteReason::Command);
}

#[test]
fn pacer_keeps_at_most_one_update_behind_the_one_on_the_wire() {
    let mut core = serving(config());
    let mut t = 0.0;
    let mut queued_after_write = Vec::new();
    for i in 0..1000 {
        core.on_twist("controller", Twist2::new(0.001 * f64::from(i % 200), 0.0, 0.0), t).unwrap();
        if core.step(t, None).write.is_some() {
            queued_after_write.push(core.pacer.queued_s(t));
        }
        t = core.next_wake_s(t);
    }
    let max = queued_after_write.iter().cloned().fold(0.0, f64::max);
    assert!(max <= 1.5 * MODEL_UPDATE_S + 1e-9, "{max}");
    // Woken when the core says, the link never idles: one update per update period.
    let min = queued_after_write.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(min >= MODEL_UPDATE_S - 1e-9, "{min}");
}

#[test]
fn a_full_kernel_queue_holds_writes_back() {
    let mut core = serving(config());
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
    // The kernel still holds 100 bytes (8.7 ms at the baud rate, 9.1 ms on the model's line): wait.
    assert_eq!(core.step(0.01, Some(100)).write, None);
    let wake = core.next_wake_s(0.01);
    let byte_s = 1.0 / 11520.0 / crate::config::LINE_RATE_SHARE;
    assert!((wake - (0.01 + 100.0 * byte_s - 0.5 * UPDATE_S)).abs() < 1e-9, "{wake}");
    assert!(core.step(wake, Some(0)).write.is_some());
}

/// Runs the core as the shell does: woken by inputs (`twists`, time-ordered) and when it
/// asks. Returns (time, reason, duties) per write and the number of publications.
fn simulate(
    core: &mut BridgeCore,
    twists: &[(f64, Twist2)],
    from_s: f64,
    to_s: f64,
) -> (Vec<(f64, WriteReason, [i16; 4])>, usize) {
    let (mut writes, mut publishes) = (Vec::new(), 0);
    let mut inputs = twists.iter().peekable();
    let mut t = from_s;
    while t <= to_s {
        while let Some((_, twist)) = inputs.next_if(|(ti, _)| *ti <= t) {
            let _ = core.on_twist("controller", *twist, t);
        }
        let step = core.step(t, None);
        if let Some(u) = step.write {
            writes.push((t, u.reason, duties(&u)));
        }
        publishes += usize::from(step.publish.is_some());
        let wake = core.next_wake_s(t);
        let input = inputs.peek().map_or(f64::INFINITY, |(ti, _)| *ti);
        t = wake.min(input).max(t + 1e-9);
    }
    (writes, publishes)
}

#[test]
fn keepalive_repeats_and_state_is_published_while_idle() {
    let mut core = serving(BridgeConfig { keepalive_s: Some(0.1), ..config() });
    // A twist every 50 ms from 0 to 1 s, then silence.
    let twists: Vec<(f64, Twist2)> =
        (0..=20).map(|i| (f64::from(i) * 0.05, Twist2::new(0.2, 0.0, 0.0))).collect();
    let (writes, publishes) = simulate(&mut core, &twists, 0.0, 2.0);
    let commands: Vec<_> = writes.iter().filter(|w| w.1 == WriteReason::Command).collect();
    assert_eq!(commands.len(), 22, "one write per twist, then the deadman's zero");
    let (t_zero, _, zero) = commands[21];
    assert_eq!(*zero, [0; 4]);
    assert!((t_zero - 1.3).abs() < 1e-5, "{t_zero}");
    // No keepalive while twists come faster than it; after the last twist the duties are
    // repeated every 0.1 s, then the deadman's zeros are.
    let keepalives: Vec<(f64, [i16; 4])> =
        writes.iter().filter(|w| w.1 == WriteReason::Keepalive).map(|w| (w.0, w.2)).collect();
    assert_eq!(keepalives.len(), 8, "{keepalives:?}");
    assert!(keepalives[0].0 > 1.0);
    assert_ne!(keepalives[1].1, [0; 4]);
    assert!(keepalives[2..].iter().all(|k| k.0 > 1.3 && k.1 == [0; 4]), "{keepalives:?}");
    let after: Vec<f64> = writes.iter().map(|w| w.0).filter(|&t| t > 0.99).collect();
    for k in after.windows(2) {
        assert!((k[1] - k[0] - 0.1).abs() < 1e-6, "{after:?}");
    }
    // The state every 20 ms while the wheels turn (1.3 s), every 0.2 s once parked.
    assert!((65..=75).contains(&publishes), "{publishes}");
}

#[test]
fn deadman_zeroes_on_time_without_input() {
    let mut core = serving(BridgeConfig { keepalive_s: None, ..config() });
    core.on_twist("controller", Twist2::new(0.2, 0.1, 0.3), 1.0).unwrap();
    let writes = run(&mut core, 1.0, 2.0);
    assert_eq!(writes.len(), 2);
    assert_ne!(duties(&writes[0].1), [0; 4]);
    let (t, zero) = &writes[1];
    assert_eq!(duties(zero), [0; 4]);
    assert!(*t > 1.3 && *t < 1.3 + 1e-5, "{t}");
}

#[test]
fn the_deadmans_zeros_report_how_late_they_went_out() {
    let mut core = serving(BridgeConfig { keepalive_s: None, ..config() });
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 1.0).unwrap();
    assert!(core.step(1.0, None).write.is_some());
    assert_eq!(core.on_write_done(1.0), None, "a command's write is not the deadman's");
    // The timer woke 40 ms late; the write returned 2 ms after that.
    assert_eq!(duties(&core.step(1.34, None).write.unwrap()), [0; 4]);
    let late_s = core.on_write_done(1.342).unwrap();
    assert!((late_s - 0.042).abs() < 1e-9, "{late_s}");
    assert_eq!(core.on_write_done(1.35), None, "reported once");
    // A source that fell silent at zero: nothing to report.
    core.on_twist("controller", Twist2::new(0.0, 0.0, 0.0), 2.0).unwrap();
    core.step(2.0, None);
    core.on_write_done(2.0);
    assert!(run(&mut core, 2.0, 3.0).is_empty());
    assert_eq!(core.on_write_done(3.0), None);
}

#[test]
fn estop_zeroes_at_once_and_latches() {
    let mut core = serving(config());
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
    assert_ne!(duties(&core.step(0.01, None).write.unwrap()), [0; 4]);
    core.engage("test");
    // The link is still busy with the last update: the zero goes as soon as it may.
    let writes = run(&mut core, 0.011, 0.02);
    assert_eq!(duties(&writes[0].1), [0; 4]);
    assert!(writes[0].0 <= 0.01 + UPDATE_S);
    assert!(core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.05).is_err());
    assert_eq!(duties(&core.step(0.05, None).write.unwrap()), [0; 4]);
    core.release();
    assert_eq!(duties(&core.step(0.06, None).write.unwrap()), [0; 4]);
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.07).unwrap();
    assert_ne!(duties(&core.step(0.07, None).write.unwrap()), [0; 4]);
}

#[test]
fn bad_commands_zero_the_wheels() {
    let mut core = serving(config());
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
    core.step(0.01, None);
    let heard = core.on_sample("cmd/twist/controller", "garbage", b"\x01", 0.02);
    assert!(matches!(heard, Heard::Refused(GateError::Undecodable { .. })), "{heard:?}");
    assert_eq!(duties(&core.step(0.02, None).write.unwrap()), [0; 4]);
    assert_eq!(core.gate_state(), GateState::Rejected);
    assert!(core.on_twist("controller", Twist2::new(f64::INFINITY, 0.0, 0.0), 0.03).is_err());
    assert!(core.on_twist("controller", Twist2::new(0.0, 0.0, 100.0), 0.03).is_err());
    let writes = run(&mut core, 0.03, 0.5);
    assert!(writes.iter().all(|(_, u)| duties(u) == [0; 4]));
}

#[test]
fn raw_wheel_duties_reach_one_port() {
    let mut core = serving(config());
    core.on_wheel_duty(Wheel::RearLeft, 80, 0.01).unwrap();
    let u = core.step(0.01, None).write.unwrap();
    assert_eq!(u.commands, [(3, 0), (2, 0), (11, -80), (10, 0)]);
    assert_eq!(u.report.duty, [0, 0, 80, 0]);
}

#[test]
fn link_faults_retry_with_backoff_and_zero_first_on_reopen() {
    let mut core = serving(config());
    core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), 0.01).unwrap();
    let u = core.step(0.01, None).write.unwrap();
    // The write failed: the port went away.
    let report = core.on_link_down(0.01, "test");
    assert_eq!(report.duty, u.report.duty, "the board keeps its last duties");
    let mut attempts = Vec::new();
    let mut t = 0.01;
    while t < 5.0 {
        core.on_twist("controller", Twist2::new(0.2, 0.0, 0.0), t).unwrap();
        let step = core.step(t, None);
        assert_eq!(step.write, None);
        if step.open {
            attempts.push(t);
            core.on_open_failed(t, "test");
        }
        t = core.next_wake_s(t);
    }
    let gaps: Vec<f64> = attempts.windows(2).map(|w| w[1] - w[0]).collect();
    for (gap, expected) in gaps.iter().zip([0.2, 0.4, 0.8, 1.6, 2.0]) {
        assert!((gap - expected).abs() < 1e-9, "{gaps:?}");
    }
    assert!((attempts[0] - 0.11).abs() < 1e-9);
    // Back: zeros first, although a twist is live.
    core.on_link_up(t);
    let first = core.step(t, None).write.unwrap();
    assert_eq!((first.reason, duties(&first)), (WriteReason::ZeroOnOpen, [0; 4]));
    let next = core.next_wake_s(t);
    let second = core.step(next, None).write.unwrap();
    assert_eq!(second.reason, WriteReason::Command);
    assert_ne!(duties(&second), [0; 4]);
}
