//! `omni-motor-bridge`: the one node that touches hardware. It owns the serial port to the
//! Makeblock MegaPi and turns `cmd/twist` into motor commands; the firmware has no watchdog, so
//! this node is the robot's safety layer (deadman, e-stop latch, sanity bounds, zeros on every
//! way out).
//!
//! * [`wire`]: the MegaPi serial protocol, both directions, as pure byte functions
//!   (documented byte by byte in `MEGAPI.md`).
//! * [`core`]: the bridge's decisions (what to write, when, what to publish) on a clock it is
//!   given: no I/O; its configuration and link model in `config`.
//! * [`serial`]: the port, its timer and reader threads, zeros on shutdown and on panic.
//! * [`shell`]: the Zenoh side: commands in, `state/wheels` out.
//! * [`emulator`]: a MegaPi on a pseudo-terminal, for tests and for running without a board.

mod config;
pub mod core;
pub mod emulator;
pub mod serial;
pub mod shell;
pub mod wire;

pub use crate::core::{BridgeConfig, BridgeCore, WheelReport};
pub use emulator::{Emulator, EmulatorConfig, MotorRecord};
pub use serial::SerialBridge;
pub use shell::BridgeSetup;
