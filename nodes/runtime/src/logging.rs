//! `tracing` to stderr, filtered by `RUST_LOG` (default: info for Omni, warn for Zenoh), and
//! [`RateLimit`] for warnings a flood of bad input must not turn into a flood of log lines.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use tracing_subscriber::EnvFilter;

pub fn init() {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        EnvFilter::new("info,zenoh=warn,zenoh_transport=warn,zenoh_link_tcp=warn")
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .compact()
        .try_init();
}

/// One kind of warning at most once per period, with a count of the ones held back:
///
/// ```
/// # use std::time::Duration;
/// let refused = omni_runtime::RateLimit::new(Duration::from_secs(2));
/// if let Some(suppressed) = refused.check() {
///     tracing::warn!(suppressed, "twist refused");
/// }
/// ```
#[derive(Debug)]
pub struct RateLimit {
    every: Duration,
    last: Mutex<Option<Instant>>,
    suppressed: AtomicU64,
}

impl RateLimit {
    pub const fn new(every: Duration) -> Self {
        Self { every, last: Mutex::new(None), suppressed: AtomicU64::new(0) }
    }

    /// `Some(n)`: log now, `n` similar warnings were held back since the last one.
    pub fn check(&self) -> Option<u64> {
        self.check_at(Instant::now())
    }

    pub fn check_at(&self, now: Instant) -> Option<u64> {
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        if last.is_none_or(|t| now.saturating_duration_since(t) >= self.every) {
            *last = Some(now);
            Some(self.suppressed.swap(0, Ordering::Relaxed))
        } else {
            self.suppressed.fetch_add(1, Ordering::Relaxed);
            None
        }
    }

    /// Forget the last warning: the next [`RateLimit::check`] says log (e.g. a fault cleared).
    pub fn reset(&self) {
        *self.last.lock().unwrap_or_else(|p| p.into_inner()) = None;
    }
}

/// Logs `line` (`(is_warning, text)`; `None`: nothing), through `limit` when it is of a kind
/// that `floods` (with a count of the lines suppressed since the last one).
pub fn log_limited(line: Option<(bool, String)>, floods: bool, limit: &RateLimit) {
    let Some((warning, line)) = line else { return };
    let suppressed = match (floods, floods.then(|| limit.check()).flatten()) {
        (false, _) => 0,
        (true, Some(n)) => n,
        (true, None) => return,
    };
    if warning {
        tracing::warn!(suppressed, "{line}");
    } else {
        tracing::info!("{line}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn once_per_period_with_a_count_of_the_rest() {
        let limit = RateLimit::new(Duration::from_secs(2));
        let t0 = Instant::now();
        assert_eq!(limit.check_at(t0), Some(0));
        assert_eq!(limit.check_at(t0 + Duration::from_millis(500)), None);
        assert_eq!(limit.check_at(t0 + Duration::from_millis(1999)), None);
        assert_eq!(limit.check_at(t0 + Duration::from_secs(2)), Some(2));
        limit.reset();
        assert_eq!(limit.check_at(t0 + Duration::from_millis(2001)), Some(0));
    }
}
