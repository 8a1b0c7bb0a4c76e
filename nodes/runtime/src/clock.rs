//! Time for the shells: a monotonic clock for the cores, a wall clock for header stamps.

use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// Set to shift this process's header stamps (nanoseconds, may be negative): the way tests
/// show that no node compares a sender's stamp with its own clock.
pub const STAMP_OFFSET_ENV: &str = "OMNI_STAMP_OFFSET_NS";

#[derive(Debug, Clone, Copy)]
pub struct Clock {
    start: Instant,
    stamp_offset_ns: i64,
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock {
    pub fn new() -> Self {
        let stamp_offset_ns =
            std::env::var(STAMP_OFFSET_ENV).ok().and_then(|v| v.trim().parse().ok()).unwrap_or(0);
        Self { start: Instant::now(), stamp_offset_ns }
    }

    /// Monotonic seconds since this clock started: the `now_s` the cores take.
    pub fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Monotonic seconds of an `Instant` (e.g. a sample's receive time).
    pub fn at_s(&self, t: Instant) -> f64 {
        t.saturating_duration_since(self.start).as_secs_f64()
    }

    /// Wall-clock nanoseconds since the Unix epoch, for header stamps.
    pub fn stamp_ns(&self) -> u64 {
        let now = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        (now as i128 + i128::from(self.stamp_offset_ns)).clamp(0, u64::MAX as i128) as u64
    }
}

/// Wall-clock nanoseconds since the Unix epoch (receive times in tools).
pub fn wall_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}
