//! Where a frame's latency went, for `omni tags`' status lines: each stage's own histogram,
//! from the wall-clock stamps of the frame's way (one host: the robot's camera and its
//! detector, or a simulation). Pure: the node's shell stamps, this counts.

/// The stamps of one frame's way to `sense/landmarks`, wall clock, nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameStamps {
    /// The camera's capture.
    pub capture_ns: u64,
    /// The camera process's put.
    pub sent_ns: u64,
    /// Taken in by the detector's node.
    pub received_ns: u64,
    /// The detector's thread started on it.
    pub started_ns: u64,
    /// Detecting, refining, solving, seconds.
    pub took_s: f64,
}

/// Latencies in 1 ms buckets (the last one: 2 s or more), for the status lines. The capture
/// stamp is the camera's wall clock, so on one host (the robot's camera and its detector, or a
/// simulation) capture to publish is the latency the estimator sees.
#[derive(Debug, Clone)]
pub struct Latencies {
    buckets: Vec<u64>,
    count: u64,
}

impl Default for Latencies {
    fn default() -> Self {
        Self { buckets: vec![0; 2001], count: 0 }
    }
}

impl Latencies {
    pub fn add(&mut self, latency_s: f64) {
        let ms = (latency_s.max(0.0) * 1e3) as usize;
        let last = self.buckets.len() - 1;
        self.buckets[ms.min(last)] += 1;
        self.count += 1;
    }

    /// The `q` quantile, milliseconds (the bucket's upper edge); `None` with no samples.
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        let rank = ((self.count as f64 * q).ceil() as u64).max(1);
        let mut seen = 0;
        for (ms, n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank && self.count > 0 {
                return Some(ms as f64 + 1.0);
            }
        }
        None
    }

    pub fn summary(&self) -> String {
        match (self.quantile_ms(0.5), self.quantile_ms(0.99), self.quantile_ms(1.0)) {
            (Some(p50), Some(p99), Some(max)) => {
                format!("p50 {p50:.0} ms, p99 {p99:.0} ms, max {max:.0} ms")
            }
            _ => "none".into(),
        }
    }
}

/// Where a frame's latency went, each stage's own histogram (wall-clock stamps on one host).
#[derive(Debug, Clone, Default)]
pub struct Stages {
    /// Capture to publish: what the estimator sees.
    total: Latencies,
    /// Capture to the camera process's put (exposure and readout; the simulator's rendering).
    camera: Latencies,
    /// The put to here (Zenoh, the router).
    wire: Latencies,
    /// Waiting for the detector's thread.
    waiting: Latencies,
    /// Detecting, refining, solving.
    detecting: Latencies,
}

impl Stages {
    /// One frame's stamps, published at `published_ns`.
    pub fn add(&mut self, f: &FrameStamps, published_ns: u64) {
        let s = |from: u64, to: u64| (to as f64 - from as f64) * 1e-9;
        self.total.add(s(f.capture_ns, published_ns));
        self.camera.add(s(f.capture_ns, f.sent_ns));
        self.wire.add(s(f.sent_ns, f.received_ns));
        self.waiting.add(s(f.received_ns, f.started_ns));
        self.detecting.add(f.took_s);
    }

    pub fn summary(&self) -> String {
        let p = |l: &Latencies| match (l.quantile_ms(0.5), l.quantile_ms(0.99)) {
            (Some(p50), Some(p99)) => format!("{p50:.0}/{p99:.0}"),
            _ => "-".into(),
        };
        format!(
            "{}; p50/p99 ms: camera {}, wire {}, waiting {}, detecting {}",
            self.total.summary(),
            p(&self.camera),
            p(&self.wire),
            p(&self.waiting),
            p(&self.detecting)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_quantiles_come_from_the_buckets() {
        let mut l = Latencies::default();
        assert_eq!(l.summary(), "none");
        for ms in 1..=100 {
            l.add(f64::from(ms) / 1e3 - 0.0005);
        }
        assert_eq!(l.quantile_ms(0.5), Some(50.0));
        assert_eq!(l.quantile_ms(0.99), Some(99.0));
        l.add(10.0);
        assert_eq!(l.quantile_ms(1.0), Some(2001.0));
        assert_eq!(l.summary(), "p50 51 ms, p99 100 ms, max 2001 ms");
    }

    #[test]
    fn each_stage_is_its_own_difference_of_stamps() {
        let mut s = Stages::default();
        let ms = 1_000_000;
        let f = FrameStamps {
            capture_ns: 100 * ms,
            sent_ns: 120 * ms,
            received_ns: 122 * ms,
            started_ns: 123 * ms,
            took_s: 0.017,
        };
        s.add(&f, 141 * ms);
        assert_eq!(
            s.summary(),
            "p50 42 ms, p99 42 ms, max 42 ms; p50/p99 ms: camera 21/21, wire 3/3, waiting 2/2, \
             detecting 18/18"
        );
    }
}
