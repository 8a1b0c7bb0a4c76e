//! `omni-megapi`: the Makeblock MegaPi's serial protocol and, behind the `emulator` feature, a
//! MegaPi on a pseudo-terminal. No Zenoh, no async: the bridge, `omni megapi-emulator`, the tests
//! and the benches build on it.
//!
//! * [`wire`]: the MegaPi serial protocol, both directions, as pure byte functions
//!   (documented byte by byte in `nodes/megapi/MEGAPI.md`).
//! * [`realtime`]: SCHED_FIFO for the threads that keep time on the link.
//! * `emulator` (feature `emulator`): a MegaPi on a pseudo-terminal, for tests and for running
//!   without a board.

#[cfg(feature = "emulator")]
pub mod emulator;
pub mod realtime;
pub mod wire;

#[cfg(feature = "emulator")]
pub use emulator::{Emulator, EmulatorConfig, EmulatorError, MotorListener, MotorRecord};
