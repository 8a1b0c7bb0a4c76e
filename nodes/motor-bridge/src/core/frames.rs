//! What one step of the core asks the shell to do: the bytes of a write (inline, no
//! allocation), why, and what to publish.

use omni_megapi::wire;
use omni_protocol::BridgeStatus;

use super::WheelReport;

/// Why an update is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteReason {
    /// Zero right after opening the port, or at the end of the settle time.
    ZeroOnOpen,
    /// A new command (or the deadman, or an e-stop) changed what the wheels must do.
    Command,
    /// Nothing changed; the keepalive repeats the duties.
    Keepalive,
}

/// The bytes of one write, held inline: the write path allocates nothing.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frames {
    buf: [u8; Frames::MAX],
    len: usize,
}

impl Frames {
    /// Four motor frames and a version request.
    const MAX: usize = wire::UPDATE_LEN + 6;

    pub(super) fn update(commands: &[(u8, i16); 4]) -> Self {
        let mut buf = [0; Frames::MAX];
        buf[..wire::UPDATE_LEN].copy_from_slice(&wire::motor_update(commands));
        Self { buf, len: wire::UPDATE_LEN }
    }

    pub(super) fn push(&mut self, bytes: &[u8]) {
        self.buf[self.len..self.len + bytes.len()].copy_from_slice(bytes);
        self.len += bytes.len();
    }
}

impl std::ops::Deref for Frames {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

impl std::fmt::Debug for Frames {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl PartialEq<Vec<u8>> for Frames {
    fn eq(&self, other: &Vec<u8>) -> bool {
        **self == **other
    }
}

/// Bytes to write on the port, in one write.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    /// Four motor frames, possibly followed by a version request.
    pub bytes: Frames,
    /// (port, duty on the wire) in the order written.
    pub commands: [(u8, i16); 4],
    pub report: WheelReport,
    pub reason: WriteReason,
}

/// What the shell must do now.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Step {
    /// Try to open the port now (then call [`BridgeCore::on_link_up`] or
    /// [`BridgeCore::on_open_failed`]).
    pub open: bool,
    /// Write these bytes (then call [`BridgeCore::on_link_down`] if that fails).
    pub write: Option<Update>,
    /// Publish this wheel state (after the write, if there is one).
    pub publish: Option<WheelReport>,
    /// Publish this `state/bridge` status.
    pub status: Option<BridgeStatus>,
}
