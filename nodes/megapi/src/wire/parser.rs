//! The host's incremental parser of what the board sends (acks, typed replies, the banner),
//! resynchronising after garbage.

use super::{BANNER_PREFIX, FRAME_END, FirmwareVersion, Value};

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
pub const MAX_BANNER_LEN: usize = 80;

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
