//! Host -> board frames: what the bridge writes (motor commands, the version request).

use super::{action, device};

/// One motor command on the wire, bytes.
pub const MOTOR_FRAME_LEN: usize = 9;
/// Four motor commands (one update of the robot's wheels), bytes.
pub const UPDATE_LEN: usize = 4 * MOTOR_FRAME_LEN;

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
