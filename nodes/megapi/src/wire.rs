//! The MegaPi serial protocol (Makeblock firmware, 115200 baud 8N1), both directions, as pure
//! byte functions: encoding what the host sends, parsing what the board sends back, and (for
//! the emulator) parsing host frames exactly the way the firmware does.
//!
//! Host -> board: `ff 55 <len> <idx> <action> <device> <data...>`, `len` counting the bytes
//! after itself. A motor command is `ff 55 06 00 02 0a <port> <duty int16 LE>` (action 2 = run,
//! device 10 = DC motor). Board -> host: `ff 55 0d 0a` acknowledges a run command (firmware
//! 0e.01.018; older firmware is silent), `ff 55 <idx> <type> <payload> 0d 0a` answers a get,
//! and `Version: <version>\r\n` is printed at boot. The bytes are documented in
//! `nodes/megapi/MEGAPI.md`.
//!
//! * `command`: host -> board frames (motor commands, the version request).
//! * `reply`: board -> host frames (typed replies, the boot banner, the firmware version).
//! * `parser`: the host's incremental parser of what the board sends.
//! * `firmware`: the firmware's own parser of what the host sends (for the emulator).

mod command;
mod firmware;
mod parser;
mod reply;

pub use command::{MOTOR_FRAME_LEN, UPDATE_LEN, motor_frame, motor_update, version_request};
pub use firmware::{FirmwareParser, HostCommand, HostFrame};
pub use parser::{BoardEvent, MAX_BANNER_LEN, ReplyParser};
pub use reply::{FirmwareVersion, Value, banner, reply_frame};

/// The MegaPi's serial speed.
pub const DEFAULT_BAUD: u32 = 115_200;
/// Bits on the wire per byte at 8N1 (start + 8 data + stop).
pub const BITS_PER_BYTE: u32 = 10;
/// Every frame, both directions, starts with these two bytes.
pub const FRAME_HEADER: [u8; 2] = [0xff, 0x55];
/// Every board -> host frame ends with these two bytes.
pub const FRAME_END: [u8; 2] = [0x0d, 0x0a];
/// The acknowledgement firmware 0e.01.018 sends after each run command.
pub const ACK: [u8; 4] = [0xff, 0x55, 0x0d, 0x0a];
/// The largest |duty| the firmware obeys (it clamps anything beyond).
pub const MAX_DUTY: i16 = 255;
/// The boot banner's prefix.
pub const BANNER_PREFIX: &[u8] = b"Version: ";
/// The firmware whose behaviour the emulator copies (it acks every run command).
pub const FIRMWARE_VERSION: &str = "0e.01.018";

/// Firmware actions (`<action>` byte).
pub mod action {
    /// Read a sensor or value; answered with a typed reply.
    pub const GET: u8 = 1;
    /// Drive an actuator; acked by firmware 0e.01.018.
    pub const RUN: u8 = 2;
    /// Stop everything.
    pub const RESET: u8 = 4;
    /// Acked, nothing else.
    pub const START: u8 = 5;
}

/// Firmware devices (`<device>` byte).
pub mod device {
    /// The firmware version string (with [`super::action::GET`]).
    pub const VERSION: u8 = 0;
    /// A DC motor on one of the MegaPi's motor ports.
    pub const MOTOR: u8 = 10;
}

/// Seconds the link needs to carry `bytes` at `baud` (8N1).
pub fn link_time_s(bytes: usize, baud: u32) -> f64 {
    (bytes as f64) * f64::from(BITS_PER_BYTE) / f64::from(baud.max(1))
}
