//! Gaps in the wheel states that recovery could not fill: counted, the newest one's length
//! kept, on plain numbers (intervals, sequence steps, miss counts), no clock.
//!
//! One interval between two samples of the same sender is one gap at most, whatever told us:
//! a sequence number that skipped, a miss event from the subscription (samples lost for good),
//! or a stamp interval beyond the expected period while the wheels turned (the sender was
//! silent, or its samples went nowhere before its sequence numbers could say so). A long
//! interval over which no wheel turned loses nothing: the bridge and the simulator publish at
//! 5 Hz while parked, and a loaded machine stretches that.

/// The gap bookkeeping of one estimator.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaps {
    expected_period_s: f64,
    count: u64,
    last_s: f64,
    /// Samples reported missed since the last interval was judged.
    pending_missed: u64,
}

impl Gaps {
    /// The longest interval that is not a gap, seconds: above the 0.2 s the bridge and the
    /// simulator publish at while parked (5 Hz), well above the 20 ms while moving.
    pub const DEFAULT_EXPECTED_PERIOD_S: f64 = 0.25;

    pub fn new(expected_period_s: f64) -> Self {
        Self { expected_period_s, count: 0, last_s: 0.0, pending_missed: 0 }
    }

    /// Carries on from counts published before (a resumed estimator).
    pub fn restore(&mut self, count: u64, last_s: f64) {
        self.count = count;
        self.last_s = if last_s.is_finite() { last_s } else { 0.0 };
    }

    /// The subscription says `n` samples are lost for good: the next interval is a gap.
    pub fn on_missed(&mut self, n: u32) {
        self.pending_missed += u64::from(n);
    }

    /// The interval `dt_s` between two samples of one sender whose sequence numbers differ by
    /// `seq_step` (1 when none was skipped), over which a wheel turned (`moved`) or none did:
    /// whether it is a gap (then counted).
    pub fn on_interval(&mut self, dt_s: f64, seq_step: u64, moved: bool) -> bool {
        let gap = seq_step > 1
            || self.pending_missed > 0
            || dt_s.is_nan()
            || (moved && dt_s > self.expected_period_s);
        self.pending_missed = 0;
        if gap {
            self.on_unfilled(dt_s);
        }
        gap
    }

    /// An interval of `len_s` that nothing filled, known to be a gap whatever its length.
    pub fn on_unfilled(&mut self, len_s: f64) {
        self.pending_missed = 0;
        self.count += 1;
        self.last_s = if len_s.is_finite() { len_s.max(0.0) } else { 0.0 };
    }

    /// A sender restarted: what its predecessor's last samples missed is moot.
    pub fn forget_missed(&mut self) {
        self.pending_missed = 0;
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The newest gap's length, seconds (0 before the first).
    pub fn last_s(&self) -> f64 {
        self.last_s
    }

    pub fn expected_period_s(&self) -> f64 {
        self.expected_period_s
    }
}

impl Default for Gaps {
    fn default() -> Self {
        Self::new(Self::DEFAULT_EXPECTED_PERIOD_S)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_gap_per_interval_whatever_says_so() {
        let mut g = Gaps::default();
        assert!(!g.on_interval(0.02, 1, true));
        assert!(!g.on_interval(0.2, 1, true), "the parked rate is not a gap");
        assert!(!g.on_interval(0.4, 1, false), "nothing turned: nothing lost");
        assert!(g.on_interval(0.02, 4, true), "three samples skipped");
        assert_eq!((g.count(), g.last_s()), (1, 0.02));
        g.on_missed(3);
        g.on_missed(2);
        assert!(g.on_interval(0.1, 6, true), "a miss event and the skip are one gap");
        assert_eq!(g.count(), 2);
        assert!(!g.on_interval(0.02, 1, true), "the miss was consumed");
        assert!(g.on_interval(2.5, 1, true), "silent for 2.5 s while moving");
        assert_eq!((g.count(), g.last_s()), (3, 2.5));
        assert!(g.on_interval(f64::NAN, 1, false));
        assert_eq!((g.count(), g.last_s()), (4, 0.0));
        g.on_missed(1);
        assert!(g.on_interval(0.2, 1, false), "a miss is a gap, parked or not");
    }

    #[test]
    fn restored_counts_carry_on_and_a_restart_forgets_misses() {
        let mut g = Gaps::new(0.1);
        g.restore(7, 1.5);
        g.on_missed(1);
        g.forget_missed();
        assert!(!g.on_interval(0.05, 1, true));
        assert!(g.on_interval(0.15, 1, true));
        assert_eq!((g.count(), g.last_s()), (8, 0.15));
    }
}
