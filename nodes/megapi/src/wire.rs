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

use std::fmt;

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
/// One motor command on the wire, bytes.
pub const MOTOR_FRAME_LEN: usize = 9;
/// Four motor commands (one update of the robot's wheels), bytes.
pub const UPDATE_LEN: usize = 4 * MOTOR_FRAME_LEN;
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

/// `ff 55 06 00 02 0a <port> <duty int16 LE>`: run the DC motor on `port` at `duty`.
pub fn motor_frame(port: u8, duty: i16) -> [u8; MOTOR_FRAME_LEN] {
    let [lo, hi] = duty.to_le_bytes();
    [0xff, 0x55, 0x06, 0x00, action::RUN, device::MOTOR, port, lo, hi]
}

/// Four motor commands in one buffer, in the order given: one write on the wire.
pub fn motor_update(commands: &[(u8, i16); 4]) -> [u8; UPDATE_LEN] {
    let mut out = [0u8; UPDATE_LEN];
    for (chunk, &(port, duty)) in out.chunks_exact_mut(MOTOR_FRAME_LEN).zip(commands) {
        chunk.copy_from_slice(&motor_frame(port, duty));
    }
    out
}

/// `ff 55 03 <idx> 01 00`: ask for the firmware version (answered with a string reply).
pub fn version_request(idx: u8) -> [u8; 6] {
    [0xff, 0x55, 0x03, idx, action::GET, device::VERSION]
}

/// A typed value in a board reply. The `<type>` byte selects the variant.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Type 1: one byte.
    Byte(u8),
    /// Type 2: a 4-byte little-endian float.
    Float(f32),
    /// Type 3: a 2-byte little-endian signed short.
    Short(i16),
    /// Type 4: a length byte, then that many bytes of text.
    Text(String),
    /// Type 5: a "double", which on the AVR is a 4-byte float.
    Double(f32),
    /// Type 6: a 4-byte little-endian signed long.
    Long(i32),
}

impl Value {
    /// The `<type>` byte.
    pub fn type_code(&self) -> u8 {
        match self {
            Value::Byte(_) => 1,
            Value::Float(_) => 2,
            Value::Short(_) => 3,
            Value::Text(_) => 4,
            Value::Double(_) => 5,
            Value::Long(_) => 6,
        }
    }

    fn write_payload(&self, out: &mut Vec<u8>) {
        match self {
            Value::Byte(b) => out.push(*b),
            Value::Float(f) | Value::Double(f) => out.extend_from_slice(&f.to_le_bytes()),
            Value::Short(s) => out.extend_from_slice(&s.to_le_bytes()),
            Value::Text(t) => {
                // The firmware's length is one byte: longer text cannot be sent.
                let bytes = &t.as_bytes()[..t.len().min(255)];
                out.push(bytes.len() as u8);
                out.extend_from_slice(bytes);
            }
            Value::Long(l) => out.extend_from_slice(&l.to_le_bytes()),
        }
    }
}

/// `ff 55 <idx> <type> <payload> 0d 0a`: the board's answer to a get.
pub fn reply_frame(idx: u8, value: &Value) -> Vec<u8> {
    let mut out = Vec::with_capacity(16);
    out.extend_from_slice(&FRAME_HEADER);
    out.push(idx);
    out.push(value.type_code());
    value.write_payload(&mut out);
    out.extend_from_slice(&FRAME_END);
    out
}

/// `Version: <version>\r\n`, what the firmware prints at boot.
pub fn banner(version: &str) -> Vec<u8> {
    let mut out = BANNER_PREFIX.to_vec();
    out.extend_from_slice(version.as_bytes());
    out.extend_from_slice(b"\r\n");
    out
}

/// A firmware version string such as `0e.01.018` (board type in hex, major, minor).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FirmwareVersion {
    /// As the board printed it, trimmed.
    pub text: String,
}

impl FirmwareVersion {
    pub fn new(text: &str) -> Self {
        Self { text: text.trim().to_owned() }
    }

    /// `(board type, major, minor)` when the text has the usual `hh.dd.ddd` shape.
    pub fn parts(&self) -> Option<(u8, u8, u16)> {
        let mut it = self.text.split('.');
        let board = u8::from_str_radix(it.next()?, 16).ok()?;
        let major = it.next()?.parse().ok()?;
        let minor = it.next()?.parse().ok()?;
        it.next().is_none().then_some((board, major, minor))
    }
}

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// Something the board said.
#[derive(Debug, Clone, PartialEq)]
pub enum BoardEvent {
    /// `ff 55 0d 0a`: a run command was obeyed.
    Ack,
    /// A typed reply to a get.
    Reply { idx: u8, value: Value },
    /// The boot banner: the board (re)started.
    Banner(FirmwareVersion),
    /// Bytes that fit no frame, skipped to resynchronise.
    Garbage(usize),
}

/// The longest banner line accepted, bytes; anything longer is garbage.
const MAX_BANNER_LEN: usize = 80;

enum Parse {
    /// Not enough bytes yet to decide.
    Incomplete,
    /// This many bytes at the start of the buffer are not a frame.
    Invalid,
    /// A frame of this many bytes.
    Done(BoardEvent, usize),
}

/// Incremental parser of what the board sends: feed it bytes as they arrive, in chunks of any
/// size; it resynchronises after garbage (a byte that starts no valid frame is skipped).
#[derive(Debug, Default)]
pub struct ReplyParser {
    buf: Vec<u8>,
}

impl ReplyParser {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `bytes`, returns every event they complete. Consecutive skipped bytes are reported
    /// as one [`BoardEvent::Garbage`].
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<BoardEvent> {
        self.buf.extend_from_slice(bytes);
        let mut events = Vec::new();
        let mut garbage = 0usize;
        let mut start = 0usize;
        while start < self.buf.len() {
            match parse_board(&self.buf[start..]) {
                Parse::Incomplete => break,
                Parse::Invalid => {
                    garbage += 1;
                    start += 1;
                }
                Parse::Done(event, len) => {
                    if garbage > 0 {
                        events.push(BoardEvent::Garbage(garbage));
                        garbage = 0;
                    }
                    events.push(event);
                    start += len;
                }
            }
        }
        if garbage > 0 {
            events.push(BoardEvent::Garbage(garbage));
        }
        self.buf.drain(..start);
        events
    }

    /// Bytes held back as the possible start of a frame.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}

fn parse_board(b: &[u8]) -> Parse {
    match b[0] {
        0xff => parse_frame(b),
        b'V' => parse_banner(b),
        _ => Parse::Invalid,
    }
}

fn parse_frame(b: &[u8]) -> Parse {
    if b.len() < 2 {
        return Parse::Incomplete;
    }
    if b[1] != 0x55 {
        return Parse::Invalid;
    }
    if b.len() < 4 {
        return Parse::Incomplete;
    }
    // `ff 55 0d 0a` is the ack; a reply with idx 0x0d cannot be confused with it because 0x0a
    // is not a value type.
    if b[2..4] == FRAME_END {
        return Parse::Done(BoardEvent::Ack, 4);
    }
    let idx = b[2];
    let payload = &b[4..];
    let need = |n: usize| payload.len() >= n;
    let (value, len) = match b[3] {
        1 if need(1) => (Value::Byte(payload[0]), 1),
        2 if need(4) => (Value::Float(f32::from_le_bytes(le4(payload))), 4),
        3 if need(2) => (Value::Short(i16::from_le_bytes([payload[0], payload[1]])), 2),
        4 if need(1) => {
            let n = usize::from(payload[0]);
            if !need(1 + n) {
                return Parse::Incomplete;
            }
            match std::str::from_utf8(&payload[1..1 + n]) {
                Ok(s) => (Value::Text(s.to_owned()), 1 + n),
                Err(_) => return Parse::Invalid,
            }
        }
        5 if need(4) => (Value::Double(f32::from_le_bytes(le4(payload))), 4),
        6 if need(4) => (Value::Long(i32::from_le_bytes(le4(payload))), 4),
        1..=6 => return Parse::Incomplete,
        _ => return Parse::Invalid,
    };
    let end = &payload[len..];
    match end {
        [] | [0x0d] => Parse::Incomplete,
        [0x0d, 0x0a, ..] => Parse::Done(BoardEvent::Reply { idx, value }, 4 + len + 2),
        _ => Parse::Invalid,
    }
}

fn le4(p: &[u8]) -> [u8; 4] {
    [p[0], p[1], p[2], p[3]]
}

fn parse_banner(b: &[u8]) -> Parse {
    let n = b.len().min(BANNER_PREFIX.len());
    if b[..n] != BANNER_PREFIX[..n] {
        return Parse::Invalid;
    }
    if b.len() < BANNER_PREFIX.len() {
        return Parse::Incomplete;
    }
    for (i, &c) in b.iter().enumerate().skip(BANNER_PREFIX.len()) {
        if i >= MAX_BANNER_LEN {
            return Parse::Invalid;
        }
        match c {
            b'\n' => {
                let text = &b[BANNER_PREFIX.len()..i];
                let text = text.strip_suffix(b"\r").unwrap_or(text);
                // Only printable ASCII was accepted below, so this is valid UTF-8.
                let text = String::from_utf8_lossy(text);
                return Parse::Done(BoardEvent::Banner(FirmwareVersion::new(&text)), i + 1);
            }
            b'\r' | 0x20..=0x7e => {}
            _ => return Parse::Invalid,
        }
    }
    Parse::Incomplete
}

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

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace().map(|h| u8::from_str_radix(h, 16).unwrap()).collect()
    }

    #[test]
    fn motor_frames_byte_for_byte() {
        let table: [(u8, i16, &str); 10] = [
            // MEGAPI.md: the seed robot straight ahead.
            (3, -46, "ff 55 06 00 02 0a 03 d2 ff"),
            (2, 46, "ff 55 06 00 02 0a 02 2e 00"),
            (2, 50, "ff 55 06 00 02 0a 02 32 00"),
            (11, -50, "ff 55 06 00 02 0a 0b ce ff"),
            (3, 0, "ff 55 06 00 02 0a 03 00 00"),
            (10, 255, "ff 55 06 00 02 0a 0a ff 00"),
            (10, -255, "ff 55 06 00 02 0a 0a 01 ff"),
            (1, 256, "ff 55 06 00 02 0a 01 00 01"),
            (12, -1, "ff 55 06 00 02 0a 0c ff ff"),
            (9, i16::MIN, "ff 55 06 00 02 0a 09 00 80"),
        ];
        for (port, duty, bytes) in table {
            assert_eq!(motor_frame(port, duty).to_vec(), hex(bytes), "port {port} duty {duty}");
        }
    }

    #[test]
    fn four_frames_in_one_buffer() {
        let update = motor_update(&[(11, -50), (2, 50), (3, -7), (10, 200)]);
        let expected = hex("ff 55 06 00 02 0a 0b ce ff  ff 55 06 00 02 0a 02 32 00 \
             ff 55 06 00 02 0a 03 f9 ff  ff 55 06 00 02 0a 0a c8 00");
        assert_eq!(update.to_vec(), expected);
        assert_eq!(UPDATE_LEN, 36);
        assert!((link_time_s(UPDATE_LEN, DEFAULT_BAUD) - 0.003125).abs() < 1e-12);
    }

    #[test]
    fn version_request_bytes() {
        assert_eq!(version_request(7).to_vec(), hex("ff 55 03 07 01 00"));
    }

    #[test]
    fn replies_byte_for_byte_and_back() {
        let table: Vec<(u8, Value, &str)> = vec![
            (1, Value::Byte(0x2a), "ff 55 01 01 2a 0d 0a"),
            (2, Value::Float(1.5), "ff 55 02 02 00 00 c0 3f 0d 0a"),
            (3, Value::Short(-2), "ff 55 03 03 fe ff 0d 0a"),
            (4, Value::Text("0e.01.018".into()), "ff 55 04 04 09 30 65 2e 30 31 2e 30 31 38 0d 0a"),
            (5, Value::Double(-0.25), "ff 55 05 05 00 00 80 be 0d 0a"),
            (6, Value::Long(-100_000), "ff 55 06 06 60 79 fe ff 0d 0a"),
            // idx 0x0d: must not be taken for the ack.
            (0x0d, Value::Byte(0x0a), "ff 55 0d 01 0a 0d 0a"),
            (0, Value::Text(String::new()), "ff 55 00 04 00 0d 0a"),
        ];
        for (idx, value, bytes) in table {
            let frame = reply_frame(idx, &value);
            assert_eq!(frame, hex(bytes), "{value:?}");
            let mut p = ReplyParser::new();
            assert_eq!(p.feed(&frame), vec![BoardEvent::Reply { idx, value: value.clone() }]);
            assert_eq!(p.pending(), 0);
        }
    }

    #[test]
    fn board_stream_with_garbage_in_every_gap() {
        let mut stream = Vec::new();
        stream.extend_from_slice(b"\x00\x13garbage");
        stream.extend(banner(FIRMWARE_VERSION));
        stream.extend_from_slice(&ACK);
        stream.extend_from_slice(&[0xff, 0xff, 0x12]); // the second ff might start a frame
        stream.extend_from_slice(&ACK);
        stream.extend_from_slice(b"Versi\x00"); // a broken banner
        stream.extend(reply_frame(9, &Value::Short(300)));
        stream.extend_from_slice(&hex("ff 55 01 09 00 0d 0a")); // unknown type 9
        stream.extend_from_slice(&hex("ff 55 01 01 00 0d 0b")); // bad end
        stream.extend_from_slice(&ACK);
        let expected = vec![
            BoardEvent::Garbage(9),
            BoardEvent::Banner(FirmwareVersion::new(FIRMWARE_VERSION)),
            BoardEvent::Ack,
            BoardEvent::Garbage(3),
            BoardEvent::Ack,
            BoardEvent::Garbage(6),
            BoardEvent::Reply { idx: 9, value: Value::Short(300) },
            BoardEvent::Garbage(14),
            BoardEvent::Ack,
        ];
        // All at once, and one byte at a time, give the same events (garbage coalesced the
        // same way only when fed at once; byte by byte it arrives in runs).
        assert_eq!(ReplyParser::new().feed(&stream), expected);
        let mut p = ReplyParser::new();
        let mut events: Vec<BoardEvent> = stream.iter().flat_map(|b| p.feed(&[*b])).collect();
        coalesce_garbage(&mut events);
        assert_eq!(events, expected);
    }

    fn coalesce_garbage(events: &mut Vec<BoardEvent>) {
        let mut out: Vec<BoardEvent> = Vec::new();
        for e in events.drain(..) {
            match (out.last_mut(), &e) {
                (Some(BoardEvent::Garbage(n)), BoardEvent::Garbage(m)) => *n += m,
                _ => out.push(e),
            }
        }
        *events = out;
    }

    #[test]
    fn incomplete_frames_wait_for_more_bytes() {
        let mut p = ReplyParser::new();
        let frame = reply_frame(1, &Value::Text("abc".into()));
        for &b in &frame[..frame.len() - 1] {
            assert_eq!(p.feed(&[b]), vec![]);
        }
        assert_eq!(p.feed(&frame[frame.len() - 1..]).len(), 1);
        assert_eq!(p.feed(b"Version: 0e.01"), vec![]);
        assert_eq!(p.feed(b".018\r"), vec![]);
        assert_eq!(p.feed(b"\n"), vec![BoardEvent::Banner(FirmwareVersion::new("0e.01.018"))]);
    }

    #[test]
    fn an_endless_banner_is_garbage() {
        let mut p = ReplyParser::new();
        let mut line = b"Version: ".to_vec();
        line.extend(std::iter::repeat_n(b'x', 200));
        let events = p.feed(&line);
        assert!(events.iter().all(|e| matches!(e, BoardEvent::Garbage(_))), "{events:?}");
        assert!(p.pending() < MAX_BANNER_LEN);
    }

    #[test]
    fn firmware_versions() {
        let table = [
            ("0e.01.018", Some((0x0e, 1, 18))),
            (" 0e.01.016 ", Some((0x0e, 1, 16))),
            ("06.01.107", Some((6, 1, 107))),
            ("v1.2", None),
            ("0e.01.018.1", None),
            ("", None),
        ];
        for (text, parts) in table {
            assert_eq!(FirmwareVersion::new(text).parts(), parts, "{text:?}");
        }
    }

    #[test]
    fn firmware_parser_cuts_motor_frames() {
        let mut fw = FirmwareParser::new();
        let update = motor_update(&[(11, -50), (2, 50), (3, 0), (10, 255)]);
        let commands: Vec<HostCommand> = fw.feed(&update).iter().map(HostFrame::command).collect();
        assert_eq!(
            commands,
            vec![
                HostCommand::Motor { port: 11, duty: -50 },
                HostCommand::Motor { port: 2, duty: 50 },
                HostCommand::Motor { port: 3, duty: 0 },
                HostCommand::Motor { port: 10, duty: 255 },
            ]
        );
        let version: Vec<HostCommand> =
            fw.feed(&version_request(3)).iter().map(HostFrame::command).collect();
        assert_eq!(version, vec![HostCommand::GetVersion { idx: 3 }]);
    }

    #[test]
    fn firmware_parser_resynchronises_like_the_board() {
        let table: Vec<(Vec<u8>, Vec<HostCommand>)> = vec![
            // Garbage before a frame is skipped.
            (
                [b"\x00\x55\xffxx".as_slice(), &motor_frame(2, 9)].concat(),
                vec![HostCommand::Motor { port: 2, duty: 9 }],
            ),
            // A truncated frame swallows the start of the next one (as on the board), then the
            // frame after that is obeyed: why the bridge writes its last zeros twice.
            (
                [&motor_frame(2, 9)[..5], &motor_frame(3, 0), &motor_frame(10, 0)].concat(),
                vec![
                    HostCommand::Other { action: 2, device: 0xff },
                    HostCommand::Motor { port: 10, duty: 0 },
                ],
            ),
            // A zero length runs to the end of the firmware's buffer; the next frame is obeyed.
            (
                [&hex("ff 55 00")[..], &[0u8; 60], &motor_frame(11, -3)].concat(),
                vec![HostCommand::Motor { port: 11, duty: -3 }],
            ),
        ];
        for (bytes, expected) in table {
            let got: Vec<HostCommand> =
                FirmwareParser::new().feed(&bytes).iter().map(HostFrame::command).collect();
            assert_eq!(got, expected, "{bytes:02x?}");
        }
    }
}
