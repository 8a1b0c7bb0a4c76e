//! The bridge's `state/bridge` status: the intake's part (latch, deadman, source, refusals)
//! and the link's (state, last error, firmware, updates per second).

use omni_mecanum::{GateState, StatusKey};
use omni_protocol::{BridgeStatus, LinkStatus};

use super::{BridgeCore, LinkState, NODE};

impl BridgeCore {
    /// The board said its firmware version.
    pub fn on_firmware(&mut self, version: &str) {
        self.firmware = Some(version.to_owned());
    }

    /// The bridge stops serving: the next status says the link is closed.
    pub fn on_close(&mut self) {
        self.closed = true;
    }

    /// The `state/bridge` status now.
    pub fn status(&self, now_s: f64) -> BridgeStatus {
        let link = self.link_status();
        let window_s = now_s - self.status_window_start_s;
        BridgeStatus {
            link_error: if link == LinkStatus::Open { None } else { self.link_error.clone() },
            firmware: self.firmware.clone(),
            updates_per_s: if window_s > 0.0 {
                self.writes_since_status as f64 / window_s
            } else {
                0.0
            },
            ..self.intake.status(NODE, link)
        }
        .bounded()
    }

    pub(super) fn link_status(&self) -> LinkStatus {
        match self.link {
            _ if self.closed => LinkStatus::Closed,
            LinkState::Down { .. } => LinkStatus::Retrying,
            LinkState::Settling { .. } | LinkState::Up => LinkStatus::Open,
        }
    }

    pub(super) fn status_key(&self) -> StatusKey<'_> {
        let gate = self.intake.gate();
        StatusKey {
            estop: gate.estop(),
            deadman: gate.state() == GateState::Deadman,
            source: gate.obeyed_source(),
            link: self.link_status(),
            firmware: self.firmware.as_deref(),
        }
    }
}
