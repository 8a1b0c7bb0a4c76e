//! Zeros on a panic: every write to the port holds one lock, which the panic hook takes for
//! good before it writes zeros through its own duplicate of the port, so nothing is written
//! after them.

use std::io::Write;
use std::sync::{Mutex, OnceLock, TryLockError};
use std::time::{Duration, Instant};

use serialport::TTYPort;
use tracing::warn;

/// The lock every write holds.
static PORT_WRITE: Mutex<()> = Mutex::new(());
/// A duplicate of the open port, for the panic hook (its own lock: the hook writes through it
/// even if a write in progress never gives `PORT_WRITE` back).
static PANIC_PORT: Mutex<Option<TTYPort>> = Mutex::new(None);
/// The zero frames, twice (see [`super::SerialBridge::shutdown`]), made before any panic.
static PANIC_ZEROS: OnceLock<Vec<u8>> = OnceLock::new();

/// The panic hook waits at most this long for a write in progress (a panic inside a write
/// would hold the lock forever).
const PANIC_LOCK_WAIT: Duration = Duration::from_millis(100);

fn panic_port() -> std::sync::MutexGuard<'static, Option<TTYPort>> {
    PANIC_PORT.lock().unwrap_or_else(|p| p.into_inner())
}

pub(super) fn guarded_write(port: &mut TTYPort, bytes: &[u8]) -> std::io::Result<()> {
    let _guard = PORT_WRITE.lock().unwrap_or_else(|p| p.into_inner());
    port.write_all(bytes)
}

pub(super) fn set_panic_zeros(zeros: &[u8]) {
    let _ = PANIC_ZEROS.set([zeros, zeros].concat());
}

/// The panic hook's duplicate of `port` (`dup(2)` with close-on-exec, by `serialport`).
pub(super) fn set_panic_port(port: &TTYPort) {
    match port.try_clone_native() {
        Ok(dup) => *panic_port() = Some(dup),
        Err(e) => {
            *panic_port() = None;
            warn!("no duplicate of the port for the panic hook (a panic will not zero): {e}");
        }
    }
}

pub(super) fn forget_panic_port() {
    *panic_port() = None;
}

/// Makes any panic in the process write zeros to the open port and end the process (exit code
/// 101): a bridge that panicked may not keep the motors running on its last command. For the
/// node binary; tests that must survive their own failed assertions do not install it.
pub fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            // Stop every other writer first, for good: the process ends below.
            std::mem::forget(lock_within(&PORT_WRITE, PANIC_LOCK_WAIT));
            if let (Some(mut port), Some(zeros)) =
                (lock_within(&PANIC_PORT, PANIC_LOCK_WAIT), PANIC_ZEROS.get())
                && let Some(port) = port.as_mut()
            {
                // No allocation: works whatever state the panic left.
                let _ = port.write_all(zeros).and_then(|()| port.flush());
            }
            previous(info);
            eprintln!("motor bridge panicked: motors zeroed, exiting");
            std::process::exit(101);
        }));
    });
}

/// The lock, waiting at most `wait` (a panic inside a locked section holds it forever).
fn lock_within<T>(lock: &Mutex<T>, wait: Duration) -> Option<std::sync::MutexGuard<'_, T>> {
    let deadline = Instant::now() + wait;
    loop {
        match lock.try_lock() {
            Ok(g) => return Some(g),
            Err(TryLockError::Poisoned(p)) => return Some(p.into_inner()),
            Err(TryLockError::WouldBlock) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(TryLockError::WouldBlock) => return None,
        }
    }
}
