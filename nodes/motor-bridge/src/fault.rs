//! Faults a test can inject into a running bridge through `OMNI_BRIDGE_FAULT`, to prove that
//! every way out leaves the motors at zero. Debug builds only: a release binary (the robot's)
//! ignores the variable, so nothing in the field can make the bridge fail on purpose.

/// The injected fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Panic in the command callback on the first command that moves the wheels.
    PanicOnCommand,
    /// The first `state/wheels` publish while the wheels turn fails.
    PublishFails,
}

/// The environment variable tests set.
pub const ENV: &str = "OMNI_BRIDGE_FAULT";

/// The fault the environment asks for (always `None` in release builds).
pub fn from_env() -> Option<Fault> {
    if !cfg!(debug_assertions) {
        return None;
    }
    match std::env::var(ENV).ok()?.as_str() {
        "panic-on-command" => Some(Fault::PanicOnCommand),
        "publish-fails" => Some(Fault::PublishFails),
        other => {
            tracing::warn!("{ENV}={other:?} is no fault (panic-on-command, publish-fails)");
            None
        }
    }
}
