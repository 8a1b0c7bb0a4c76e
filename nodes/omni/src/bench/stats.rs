//! Percentiles of a set of latencies, as every `omni bench` table prints them.

use serde::Serialize;

/// p50 / p90 / p99 / max of `n` samples, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    pub n: usize,
    pub p50_ms: f64,
    pub p90_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl Percentiles {
    /// Of latencies in seconds (nearest rank); `None` when there are none.
    pub fn of_s(samples_s: &[f64]) -> Option<Percentiles> {
        let mut v: Vec<f64> = samples_s.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1] * 1e3;
        Some(Percentiles {
            n: v.len(),
            p50_ms: rank(0.50),
            p90_ms: rank(0.90),
            p99_ms: rank(0.99),
            max_ms: v[v.len() - 1] * 1e3,
        })
    }

    /// `p50 / p90 / p99 / max` to three decimals.
    pub fn row(&self) -> String {
        format!("{:.3} / {:.3} / {:.3} / {:.3}", self.p50_ms, self.p90_ms, self.p99_ms, self.max_ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_in_milliseconds() {
        let s: Vec<f64> = (1..=100).map(|i| f64::from(i) * 1e-3).collect();
        let p = Percentiles::of_s(&s).unwrap();
        assert_eq!((p.n, p.p50_ms, p.p90_ms, p.p99_ms, p.max_ms), (100, 50.0, 90.0, 99.0, 100.0));
        assert_eq!(Percentiles::of_s(&[0.002]).unwrap().p99_ms, 2.0);
        assert!(Percentiles::of_s(&[f64::NAN]).is_none());
    }
}
