//! The firmware's own parser of what the host sends, byte for byte, and what each frame asks
//! for: the emulator obeys exactly what a real board obeys.

use super::{action, device};

/// A host -> board frame as the firmware's parser cut it out of the byte stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostFrame {
    pub idx: u8,
    pub action: u8,
    pub device: u8,
    /// The bytes after `<device>`.
    pub data: Vec<u8>,
}

/// What a host frame asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostCommand {
    /// Run the motor on `port`. `duty` is as sent; the firmware clamps it to +-255.
    Motor { port: u8, duty: i16 },
    /// Get the firmware version.
    GetVersion { idx: u8 },
    /// Stop everything.
    Reset,
    /// Anything else (other devices, short frames).
    Other { action: u8, device: u8 },
}

impl HostFrame {
    pub fn command(&self) -> HostCommand {
        match (self.action, self.device, self.data.as_slice()) {
            (action::RUN, device::MOTOR, [port, lo, hi, ..]) => {
                HostCommand::Motor { port: *port, duty: i16::from_le_bytes([*lo, *hi]) }
            }
            (action::GET, device::VERSION, _) => HostCommand::GetVersion { idx: self.idx },
            (action::RESET, _, _) => HostCommand::Reset,
            (action, device, _) => HostCommand::Other { action, device },
        }
    }
}

/// The size of the firmware's receive buffer; a frame that runs past it is dropped.
const FIRMWARE_BUFFER_LEN: usize = 52;

/// The firmware's own frame parser, byte for byte (Makeblock `Firmware_for_MegaPi`, the loop
/// around `readSerial()`), so the emulator obeys exactly what a real board obeys, including how
/// it swallows a truncated frame: once `ff 55` is seen it counts `len` bytes whatever they are.
#[derive(Debug)]
pub struct FirmwareParser {
    buffer: [u8; FIRMWARE_BUFFER_LEN],
    index: usize,
    data_len: u8,
    started: bool,
    prev: u8,
}

impl Default for FirmwareParser {
    fn default() -> Self {
        Self { buffer: [0; FIRMWARE_BUFFER_LEN], index: 0, data_len: 0, started: false, prev: 0 }
    }
}

impl FirmwareParser {
    pub fn new() -> Self {
        Self::default()
    }

    /// One received byte; a frame when it completes one.
    pub fn push(&mut self, c: u8) -> Option<HostFrame> {
        if c == 0x55 && !self.started {
            if self.prev == 0xff {
                self.index = 1;
                self.started = true;
            }
        } else {
            self.prev = c;
            if self.started {
                if self.index == 2 {
                    self.data_len = c;
                } else if self.index > 2 {
                    // An unsigned char in the firmware: a zero length wraps and the frame runs
                    // to the end of the buffer.
                    self.data_len = self.data_len.wrapping_sub(1);
                }
                if self.index < FIRMWARE_BUFFER_LEN {
                    self.buffer[self.index] = c;
                }
            }
        }
        self.index += 1;
        if self.index > FIRMWARE_BUFFER_LEN - 1 {
            self.index = 0;
            self.started = false;
        }
        if self.started && self.data_len == 0 && self.index > 3 {
            self.started = false;
            let end = self.index;
            self.index = 0;
            let b = &self.buffer;
            return Some(HostFrame {
                idx: b[3],
                action: b.get(4).copied().unwrap_or(0),
                device: b.get(5).copied().unwrap_or(0),
                data: b.get(6..end).map(<[u8]>::to_vec).unwrap_or_default(),
            });
        }
        None
    }

    /// Every frame completed by `bytes`.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<HostFrame> {
        bytes.iter().filter_map(|&c| self.push(c)).collect()
    }
}
