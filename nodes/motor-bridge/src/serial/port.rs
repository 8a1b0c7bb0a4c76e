//! Opening the port (and the reader thread of each opened port), and losing it.

mod classic;
#[cfg(test)]
mod tests;

use std::io::Read;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use serialport::{ClearBuffer, SerialPort, TTYPort};
use tracing::{debug, info, warn};

use super::{IO_TIMEOUT, Inner, OpenPort, Shared, zeros};
use crate::core::LinkState;
use omni_megapi::wire::{self, BoardEvent, ReplyParser, Value};

/// Opens the port (exclusively: `TIOCEXCL` and a `flock`), tells the core, and starts its
/// reader.
pub(super) fn open(shared: &Arc<Shared>, inner: &mut Inner, now_s: f64) {
    let path = shared.path.to_string_lossy();
    let opened = open_exclusive(&shared.path, shared.baud, IO_TIMEOUT).and_then(|port| {
        // Whatever the previous session left unread is stale.
        port.clear(ClearBuffer::Input)?;
        let reader = port.try_clone_native()?;
        Ok((port, reader))
    });
    match opened {
        Ok((port, reader)) => {
            inner.generation += 1;
            let generation = inner.generation;
            zeros::set_panic_port(&port);
            inner.port = Some(OpenPort { port, generation });
            shared.live_generation.store(generation, Ordering::SeqCst);
            inner.core.on_link_up(now_s);
            shared.open_warnings.reset();
            shared.stats.opens.fetch_add(1, Ordering::Relaxed);
            info!(port = %path, baud = shared.baud, "port open; zeroing the motors");
            let shared = shared.clone();
            let spawned = std::thread::Builder::new()
                .name("bridge-reader".into())
                .spawn(move || reader_loop(&shared, reader, generation));
            if let Err(e) = spawned {
                warn!("cannot start the port reader (board replies will not be logged): {e}");
            }
        }
        Err(e) => {
            inner.core.on_open_failed(now_s, &e.to_string());
            let retry = match inner.core.link() {
                LinkState::Down { retry_at_s, .. } => retry_at_s - now_s,
                _ => 0.0,
            };
            if shared.open_warnings.check().is_some() {
                warn!(port = %path, "cannot open the port ({e}); retrying every <= {:.1} s", retry);
            } else {
                debug!(port = %path, "cannot open the port ({e}); retry in {retry:.2} s");
            }
        }
    }
}

/// Opens `path` raw 8N1 at `baud` for this process alone, with `serialport`; where the kernel
/// lacks the termios2 ioctls that it uses (qemu-user: ENOSYS), the same exclusive open with
/// classic termios ([`classic`]).
pub(super) fn open_exclusive(
    path: &Path,
    baud: u32,
    timeout: std::time::Duration,
) -> serialport::Result<TTYPort> {
    let path_str = path.to_string_lossy();
    let error = match serialport::new(path_str.as_ref(), baud).timeout(timeout).open_native() {
        Ok(port) => return Ok(port),
        // ENOSYS comes back as Unknown (serialport maps few errnos): look closer.
        Err(e) if e.kind() == serialport::ErrorKind::Unknown => e,
        Err(e) => return Err(e),
    };
    let locked = classic::open_exclusive(path)?;
    if !locked.lacks_termios2() {
        return Err(error);
    }
    let port = locked.configure(baud, timeout)?;
    info!(port = %path_str, "no termios2 ioctls here (TCGETS2: ENOSYS, as under qemu-user): opened with classic termios");
    Ok(port)
}

/// The port went away: close it, tell the core (which retries), publish what the board was
/// last told (without a watchdog it keeps doing it).
pub(super) fn link_lost(shared: &Shared, inner: &mut Inner, why: &str) {
    if inner.port.take().is_some() {
        shared.live_generation.store(0, Ordering::SeqCst);
        zeros::forget_panic_port();
        shared.stats.link_losses.fetch_add(1, Ordering::Relaxed);
        let report = inner.core.on_link_down(shared.clock.now_s(), why);
        warn!(
            port = %shared.path.display(),
            "serial link lost ({why}); the board keeps its last duties {:?} until reconnected",
            report.duty
        );
        (shared.publish)(super::Report::Wheels(report));
    }
}

fn reader_loop(shared: &Arc<Shared>, mut port: TTYPort, generation: u64) {
    let mut parser = ReplyParser::new();
    let mut buf = [0u8; 256];
    let stale = || {
        shared.closed.load(Ordering::SeqCst)
            || shared.live_generation.load(Ordering::SeqCst) != generation
    };
    loop {
        let result = port.read(&mut buf);
        if stale() {
            return;
        }
        match result {
            Ok(0) => {
                lost(shared, generation, "end of file");
                return;
            }
            Ok(n) => {
                for event in parser.feed(&buf[..n]) {
                    on_board_event(shared, event);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                lost(shared, generation, &format!("read failed: {e}"));
                return;
            }
        }
    }
}

/// The reader saw the port go: if it is still the open one, it is lost.
fn lost(shared: &Shared, generation: u64, why: &str) {
    let mut inner = shared.lock();
    if inner.port.as_ref().is_some_and(|p| p.generation == generation) {
        link_lost(shared, &mut inner, why);
    }
    drop(inner);
    shared.wake.notify_all();
}

fn on_board_event(shared: &Shared, event: BoardEvent) {
    match event {
        BoardEvent::Ack => {
            shared.stats.acks.fetch_add(1, Ordering::Relaxed);
        }
        BoardEvent::Banner(version) => {
            info!(firmware = %version, "MegaPi booted (banner)");
            shared.lock().core.on_firmware(&version.to_string());
            shared.wake.notify_all();
        }
        BoardEvent::Reply { value: Value::Text(text), .. } => {
            let version = wire::FirmwareVersion::new(&text);
            info!(firmware = %version, "MegaPi firmware version");
            shared.lock().core.on_firmware(&version.to_string());
            // The timer publishes the change.
            shared.wake.notify_all();
        }
        BoardEvent::Reply { idx, value } => debug!(idx, ?value, "MegaPi reply"),
        BoardEvent::Garbage(n) => debug!(bytes = n, "unparseable bytes from the MegaPi"),
    }
}
