//! A panic anywhere in the bridge's process writes zeros on the wire before the process ends.
//!
//! The test re-runs its own binary as the "bridge": a child that installs the panic hook,
//! drives the emulated board (which lives here, in the parent) and then panics.

use std::process::Command;
use std::time::{Duration, Instant};

use omni_mecanum::{RobotConfig, SafetyGate};
use omni_megapi::emulator::{Emulator, EmulatorConfig};
use omni_motor_bridge::serial::{self, SerialBridge};
use omni_motor_bridge::{BridgeConfig, BridgeCore};
use omni_protocol::Twist2;
use omni_runtime::Clock;

const CHILD_PORT: &str = "OMNI_PANIC_TEST_PORT";
const TEST: &str = "a_panic_zeroes_the_motors_before_the_process_ends";

/// The child: drive, then panic on another thread (as a bug in a callback would).
fn child(port: &str) -> ! {
    serial::install_panic_hook();
    let robot = RobotConfig::seed();
    let clock = Clock::new();
    let gate = SafetyGate::new(robot.drive_model(), robot.safety, &robot.sources);
    let config = BridgeConfig { settle_s: 0.0, ..BridgeConfig::default() };
    let core = BridgeCore::new(gate, config, clock.now_s());
    let bridge =
        SerialBridge::start(core, port.as_ref(), 115_200, clock, Box::new(|_| {})).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while bridge.stats().updates_written.load(std::sync::atomic::Ordering::Relaxed) < 3 {
        assert!(Instant::now() < deadline, "the child bridge never wrote");
        bridge.twist("controller", Twist2::new(0.3, 0.0, 0.0), Instant::now()).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    // Commands keep coming while the panic is reported: none may reach the wire after the
    // hook's zeros.
    let bridge = std::sync::Arc::new(bridge);
    let spammer = bridge.clone();
    std::thread::spawn(move || {
        for i in 0.. {
            let _ = spammer.twist(
                "controller",
                Twist2::new(0.1 + f64::from(i % 10) * 0.01, 0.0, 0.0),
                Instant::now(),
            );
            std::thread::sleep(Duration::from_micros(500));
        }
    });
    std::thread::sleep(Duration::from_millis(20));
    let _ = std::thread::spawn(|| panic!("a bug in the bridge")).join();
    unreachable!("the panic hook ends the process");
}

#[test]
fn a_panic_zeroes_the_motors_before_the_process_ends() {
    if let Ok(port) = std::env::var(CHILD_PORT) {
        child(&port);
    }
    let emu = Emulator::start(EmulatorConfig::default()).unwrap();
    let out = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", TEST, "--nocapture", "--test-threads", "1"])
        .env(CHILD_PORT, emu.slave_path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(101), "{stderr}");
    assert!(stderr.contains("a bug in the bridge") && stderr.contains("motors zeroed"), "{stderr}");
    let zeros = vec![(3, 0), (2, 0), (11, 0), (10, 0)];
    let (ok, records) = emu.wait_for(Duration::from_secs(5), |r| {
        r.iter().any(|m| m.duty != 0)
            && r.len() >= 4
            && r[r.len() - 4..].iter().map(|m| (m.port, m.duty)).collect::<Vec<_>>() == zeros
    });
    assert!(ok, "not zeros last on the wire: {records:?}");
}
