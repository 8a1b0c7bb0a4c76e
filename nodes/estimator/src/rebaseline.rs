//! Why the estimator re-baselined: which guard fired, with its numbers (a value, formatted by
//! the shell: the lockstep's tick allocates nothing).

/// Why the estimator re-baselined (see the module docs): which guard, with its numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rebaseline {
    /// The pose resumed from did not carry its wheel state, and that one is gone; the first
    /// there is came this much later.
    ResumedStateGone { after_s: f64 },
    /// A sequence number that did not grow.
    SenderRestarted { seq: u64, previous: u64 },
    /// Omegas or angles that are not finite.
    NonFinite,
    /// A stamp interval that is negative or not finite, seconds.
    Stamp { dt_s: f64 },
    /// A wheel turned more than any wheel can in the interval.
    Implausible { turned_rad: f64, dt_s: f64 },
}

impl std::fmt::Display for Rebaseline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Rebaseline::ResumedStateGone { after_s } => write!(
                f,
                "the pose resumed from had no wheel state, and its own is gone; the first one there is came \
                 {after_s:.3} s later"
            ),
            Rebaseline::SenderRestarted { seq, previous } => {
                write!(f, "sequence number {seq} after {previous} (the sender restarted)")
            }
            Rebaseline::NonFinite => write!(f, "non-finite omegas or angles"),
            Rebaseline::Stamp { dt_s } => write!(f, "stamp interval {dt_s:.3} s"),
            Rebaseline::Implausible { turned_rad, dt_s } => write!(
                f,
                "a wheel turned {turned_rad:.2} rad in {dt_s:.4} s (a restart the sequence \
                 numbers missed)"
            ),
        }
    }
}
