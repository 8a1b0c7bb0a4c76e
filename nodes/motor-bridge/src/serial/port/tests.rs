//! The exclusive open both ways, against the emulator's pty: `serialport`'s (every real
//! kernel) and the classic-termios one (kernels without termios2, such as qemu-user).

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use omni_megapi::emulator::{Emulator, EmulatorConfig};
use omni_megapi::wire;
use serialport::SerialPort;

use super::{classic, open_exclusive};

const TIMEOUT: Duration = Duration::from_secs(5);
const BAUD: u32 = 115_200;

/// Reads until `n` bytes came or `TIMEOUT` passed.
fn read_n(port: &mut impl Read, n: usize) -> Vec<u8> {
    let deadline = Instant::now() + TIMEOUT;
    let mut got = Vec::new();
    let mut buf = [0u8; 64];
    while got.len() < n && Instant::now() < deadline {
        match port.read(&mut buf) {
            Ok(k) => got.extend_from_slice(&buf[..k]),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("read: {e}"),
        }
    }
    got
}

#[test]
fn this_kernel_has_termios2_so_serialport_opens_the_port() {
    let emu = Emulator::start(EmulatorConfig::default()).unwrap();
    let locked = classic::open_exclusive(emu.path()).unwrap();
    assert!(!locked.lacks_termios2(), "the classic open is for kernels without termios2 only");
    drop(locked);
    let port = open_exclusive(emu.path(), BAUD, TIMEOUT).unwrap();
    assert!(port.exclusive());
    // Held by serialport's open: the classic open is refused too.
    assert!(classic::open_exclusive(emu.path()).is_err());
}

#[test]
fn the_classic_open_is_exclusive_raw_and_carries_frames() {
    // No banner on open: the only bytes back are the ack.
    let emu =
        Emulator::start(EmulatorConfig { firmware: None, ..EmulatorConfig::default() }).unwrap();
    let mut port = classic::open_exclusive(emu.path()).unwrap().configure(BAUD, TIMEOUT).unwrap();
    assert!(port.exclusive());
    assert_eq!(port.baud_rate().unwrap(), BAUD);
    // A second opener fails whichever way it opens (as root TIOCEXCL lets it in; flock not).
    let second = classic::open_exclusive(emu.path());
    assert!(second.is_err(), "a second classic open succeeded");
    let second = open_exclusive(emu.path(), BAUD, TIMEOUT);
    assert!(second.is_err(), "a serialport open succeeded beside the classic one");

    port.write_all(&wire::motor_frame(3, 46)).unwrap();
    let (ok, records) = emu.wait_for(TIMEOUT, |r| !r.is_empty());
    assert!(ok, "the frame did not arrive: {records:?}");
    assert_eq!((records[0].port, records[0].duty), (3, 46));
    // Raw both ways: the ack's 0d 0a arrives as sent (no CR to LF mapping).
    assert_eq!(read_n(&mut port, 4), [0xff, 0x55, 0x0d, 0x0a]);

    drop(port);
    assert!(open_exclusive(emu.path(), BAUD, TIMEOUT).is_ok(), "closing releases the port");
}

#[test]
fn the_classic_open_refuses_a_baud_rate_it_cannot_set() {
    let emu = Emulator::start(EmulatorConfig::default()).unwrap();
    let err = classic::open_exclusive(emu.path()).unwrap().configure(123_456, TIMEOUT).unwrap_err();
    assert!(err.to_string().contains("123456 baud"), "{err}");
}
