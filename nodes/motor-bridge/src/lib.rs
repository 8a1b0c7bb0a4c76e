//! `omni-motor-bridge`: the one node that touches hardware. It owns the serial port to the
//! Makeblock MegaPi and turns `cmd/twist` into motor commands; the firmware has no watchdog, so
//! this node is the robot's safety layer (deadman, e-stop latch, sanity bounds, zeros on every
//! way out).
//!
//! The MegaPi wire protocol and the emulator the tests drive it against are `omni-megapi`'s
//! (documented byte by byte in `nodes/megapi/MEGAPI.md`).
//!
//! * [`core`]: the bridge's decisions (what to write, when, what to publish) on a clock it is
//!   given: no I/O; its configuration and link model in `config`.
//! * [`serial`]: the port, its timer and reader threads, zeros on shutdown and on panic.
//! * [`shell`]: the Zenoh side: commands in, `state/wheels` and `state/bridge` out.
//! * [`latch`]: the e-stop latch and the unclean-exit marker on disk.
//! * [`fault`]: faults only tests can inject (debug builds), to prove the ways out zero.

mod config;
pub mod core;
pub mod fault;
pub mod latch;
pub mod link_bench;
pub mod serial;
pub mod shell;

pub use crate::core::{BridgeConfig, BridgeCore, BridgeParams, WheelReport};
pub use serial::SerialBridge;
pub use shell::BridgeSetup;
