//! The MegaPi emulator through its pty, the way the bridge sees it: frames recorded, acks and
//! banners, a reset on every opening, reading at the baud rate, a symlink that follows the
//! newest board.

use std::io::{Read, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use omni_megapi::emulator::{Emulator, EmulatorConfig};
use omni_megapi::wire::{self, BoardEvent, FirmwareVersion, ReplyParser, Value};
use serialport::TTYPort;

const TIMEOUT: Duration = Duration::from_secs(5);

fn open(path: &Path) -> TTYPort {
    serialport::new(path.to_string_lossy(), wire::DEFAULT_BAUD)
        .timeout(Duration::from_millis(100))
        .open_native()
        .unwrap()
}

/// Reads board events until `n` have arrived (or the timeout).
fn read_events(port: &mut TTYPort, n: usize) -> Vec<BoardEvent> {
    let mut parser = ReplyParser::new();
    let mut events = Vec::new();
    let deadline = Instant::now() + TIMEOUT;
    let mut buf = [0u8; 256];
    while events.len() < n && Instant::now() < deadline {
        if let Ok(k) = port.read(&mut buf) {
            events.extend(parser.feed(&buf[..k]));
        }
    }
    events
}

#[test]
fn records_frames_acks_and_banners() {
    let emu = Emulator::start(EmulatorConfig::default()).unwrap();
    let mut port = open(emu.path());
    assert_eq!(
        read_events(&mut port, 1),
        vec![BoardEvent::Banner(FirmwareVersion::new("0e.01.018"))]
    );
    port.write_all(&wire::motor_update(&[(11, -50), (2, 50), (3, 300), (10, 0)])).unwrap();
    port.write_all(&wire::version_request(4)).unwrap();
    let (ok, records) = emu.wait_for(TIMEOUT, |r| r.len() == 4);
    assert!(ok);
    let got: Vec<(u8, i16, u64)> = records.iter().map(|r| (r.port, r.duty, r.opening)).collect();
    assert_eq!(got, vec![(11, -50, 1), (2, 50, 1), (3, 300, 1), (10, 0, 1)]);
    assert_eq!(emu.duties().get(&3), Some(&255), "the firmware clamps");
    let events = read_events(&mut port, 5);
    assert!(events[..4].iter().all(|e| *e == BoardEvent::Ack), "{events:?}");
    assert_eq!(events[4], BoardEvent::Reply { idx: 4, value: Value::Text("0e.01.018".into()) });
    assert_eq!(emu.openings(), 1);
}

#[test]
fn reopening_resets_the_board() {
    let emu = Emulator::start(EmulatorConfig::default()).unwrap();
    let mut port = open(emu.path());
    port.write_all(&wire::motor_frame(2, 80)).unwrap();
    assert!(emu.wait_for(TIMEOUT, |r| r.len() == 1).0);
    assert_eq!(read_events(&mut port, 2).len(), 2, "banner and ack");
    drop(port);
    assert!(emu.wait_for_close(TIMEOUT));
    // Opened again: a reset board runs nothing, and prints its banner again.
    let mut port = open(emu.path());
    assert!(emu.wait_for_openings(2, TIMEOUT));
    assert_eq!(emu.duties().get(&2), Some(&0));
    let events = read_events(&mut port, 1);
    assert!(matches!(events[..], [BoardEvent::Banner(_)]), "{events:?}");
}

#[test]
fn link_emulation_reads_at_the_baud_rate() {
    let config = EmulatorConfig { link_baud: Some(115_200), ..EmulatorConfig::default() };
    let emu = Emulator::start(config).unwrap();
    let mut port = open(emu.path());
    // 40 updates at once: 1440 bytes take 125 ms on a real link. One write, so that they are
    // all queued before the line drains any: written one by one, a writer descheduled between
    // two writes (a loaded machine) let the line go idle, and the rest rightly arrived later.
    let updates: Vec<u8> =
        (0..40).flat_map(|i| wire::motor_update(&[(11, i), (2, i), (3, i), (10, i)])).collect();
    // Arrival times are the line's, whatever the scheduling: 159 frames after the first. Unless
    // the emulator's own thread was descheduled for over 100 ms while the line was busy (load 6
    // on two cores did it once in a loop of the suite): it counts that, and the burst is sent
    // again, up to three times.
    let expected = 159.0 * 9.0 * 10.0 / 115_200.0;
    let mut stalled = Vec::new();
    for attempt in 1..=3u64 {
        let stalls_before = emu.line_stalls();
        let t0 = Instant::now();
        port.write_all(&updates).unwrap();
        let (ok, records) = emu.wait_for(TIMEOUT, |r| r.len() == 160 * attempt as usize);
        assert!(ok);
        let burst = &records[160 * (attempt as usize - 1)..];
        let first = burst[0].at.duration_since(t0).as_secs_f64();
        let span = burst[159].at.duration_since(burst[0].at).as_secs_f64();
        if emu.line_stalls() > stalls_before {
            stalled.push(span);
            continue;
        }
        assert!((span - expected).abs() < 1e-6, "{span} vs {expected}");
        assert!(first < 0.1, "{first}");
        if !stalled.is_empty() {
            eprintln!(
                "the emulator thread stalled in {} bursts first: spans {stalled:?}",
                attempt - 1
            );
        }
        return;
    }
    panic!("the emulator thread stalled in all three bursts: spans {stalled:?} vs {expected}");
}

#[test]
fn a_symlink_follows_the_newest_board() {
    let dir = std::env::temp_dir().join(format!("omni-emu-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("ttyMEGAPI");
    let config = EmulatorConfig { link_path: Some(link.clone()), ..EmulatorConfig::default() };
    let first = Emulator::start(config.clone()).unwrap();
    assert_eq!(std::fs::read_link(&link).unwrap(), first.slave_path());
    let second = Emulator::start(config).unwrap();
    assert_eq!(std::fs::read_link(&link).unwrap(), second.slave_path());
    drop(first);
    assert!(link.exists(), "the old board must not remove the new board's link");
    drop(second);
    assert!(std::fs::symlink_metadata(&link).is_err());
    let _ = std::fs::remove_dir(&dir);
}
