//! The serial bridge against the emulator on a pty: zeros first and last, reconnection.

use std::sync::Mutex as StdMutex;

use omni_mecanum::{RobotConfig, SafetyGate};

use super::*;
use crate::core::BridgeConfig;
use omni_megapi::emulator::{Emulator, EmulatorConfig, MotorRecord};

const TIMEOUT: Duration = Duration::from_secs(5);

fn bridge(path: &Path) -> (SerialBridge, Arc<StdMutex<Vec<Report>>>) {
    let robot = RobotConfig::seed();
    let gate = SafetyGate::new(robot.drive_model(), robot.safety, &robot.sources);
    let clock = Clock::new();
    let config = BridgeConfig { settle_s: 0.0, ..BridgeConfig::default() };
    let core = BridgeCore::new(gate, config, clock.now_s());
    let reports = Arc::new(StdMutex::new(Vec::new()));
    let sink = reports.clone();
    let publish: Publish = Box::new(move |r| sink.lock().unwrap().push(r));
    (SerialBridge::start(core, path, 115_200, clock, publish).unwrap(), reports)
}

fn last_four(records: &[MotorRecord]) -> Vec<(u8, i16)> {
    records.iter().rev().take(4).rev().map(|r| (r.port, r.duty)).collect()
}

#[test]
fn zeroes_on_open_drives_and_zeroes_on_shutdown() {
    let emu = Emulator::start(EmulatorConfig::default()).unwrap();
    let (bridge, reports) = bridge(emu.path());
    let (ok, records) = emu.wait_for(TIMEOUT, |r| r.len() >= 4);
    assert!(ok, "{records:?}");
    assert_eq!(last_four(&records[..4]), vec![(3, 0), (2, 0), (11, 0), (10, 0)]);
    bridge.twist("controller", Twist2::new(0.2, 0.0, 0.0), Instant::now()).unwrap();
    let (ok, _) = emu.wait_for(TIMEOUT, |r| r.iter().any(|m| m.duty == 46));
    assert!(ok);
    // The board acks each frame; the reader thread counts them in its own time.
    let deadline = Instant::now() + TIMEOUT;
    while bridge.stats().acks.load(Ordering::Relaxed) == 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(bridge.stats().acks.load(Ordering::Relaxed) > 0, "acks are read");
    bridge.shutdown("test");
    let zeros = vec![(3, 0), (2, 0), (11, 0), (10, 0)];
    let (ok, records) = emu.wait_for(TIMEOUT, |r| last_four(r) == zeros);
    assert!(ok, "{records:?}");
    let reports = reports.lock().unwrap();
    let wheels: Vec<&WheelReport> = reports
        .iter()
        .filter_map(|r| if let Report::Wheels(w) = r { Some(w) } else { None })
        .collect();
    assert!(wheels.iter().any(|r| r.duty == [46; 4]));
    let last = wheels.last().unwrap();
    assert_eq!((last.duty, last.omega), ([0; 4], [0.0; 4]));
    assert!(last.angle_rad.iter().all(|a| *a > 0.0), "the wheels turned: {last:?}");
    let Some(Report::Status(closed)) = reports.last() else { panic!("{:?}", reports.last()) };
    assert_eq!(closed.link, omni_protocol::LinkStatus::Closed);
}

#[test]
fn reconnects_to_a_new_board_and_zeroes_first() {
    let dir = std::env::temp_dir().join(format!("omni-serial-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("ttyMEGAPI");
    let config = EmulatorConfig { link_path: Some(link.clone()), ..EmulatorConfig::default() };
    let first = Emulator::start(config.clone()).unwrap();
    let (bridge, _) = bridge(&link);
    assert!(first.wait_for(TIMEOUT, |r| r.len() >= 4).0);
    // Keep a twist alive all along.
    let keep = |b: &SerialBridge| {
        b.twist("controller", Twist2::new(0.2, 0.0, 0.0), Instant::now()).unwrap()
    };
    keep(&bridge);
    assert!(first.wait_for(TIMEOUT, |r| r.iter().any(|m| m.duty == 46)).0);
    drop(first);
    let deadline = Instant::now() + TIMEOUT;
    while !matches!(bridge.link(), LinkState::Down { .. }) && Instant::now() < deadline {
        keep(&bridge);
        std::thread::yield_now();
    }
    assert!(matches!(bridge.link(), LinkState::Down { .. }));
    let second = Emulator::start(config).unwrap();
    let deadline = Instant::now() + TIMEOUT;
    let driving = |r: &[MotorRecord]| r.len() >= 8 && r.iter().any(|m| m.duty == 46);
    while !driving(&second.records()) && Instant::now() < deadline {
        keep(&bridge);
        second.wait_for(Duration::from_millis(20), |r| !r.is_empty());
    }
    let records = second.records();
    assert!(records.len() >= 8, "{records:?}");
    assert_eq!(last_four(&records[..4]), vec![(3, 0), (2, 0), (11, 0), (10, 0)]);
    assert!(records.iter().any(|m| m.duty == 46), "then it drives again");
    assert_eq!(bridge.stats().link_losses.load(Ordering::Relaxed), 1);
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}
