//! Board -> host frames as the firmware writes them: typed replies, the boot banner, and the
//! firmware version they carry.

use std::fmt;

use super::{BANNER_PREFIX, FRAME_END, FRAME_HEADER};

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
