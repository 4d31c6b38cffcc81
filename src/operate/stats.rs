//! Fixed-memory statistics for a session: a latency histogram (10 us bins up to 200 ms) and
//! median / p99 / max summaries.

use std::time::Duration;

use serde::Serialize;

/// Median, 99th percentile and maximum of a set of values (NaN when empty), and their count.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub median: f64,
    pub p99: f64,
    pub max: f64,
}

impl Default for Percentiles {
    fn default() -> Self {
        Self {
            count: 0,
            median: f64::NAN,
            p99: f64::NAN,
            max: f64::NAN,
        }
    }
}

/// Nearest-rank percentiles of `values`.
pub fn percentiles(values: &[f64]) -> Percentiles {
    if values.is_empty() {
        return Percentiles::default();
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let at = |p: f64| {
        sorted[(((p / 100.0) * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)]
    };
    Percentiles {
        count: sorted.len() as u64,
        median: at(50.0),
        p99: at(99.0),
        max: sorted[sorted.len() - 1],
    }
}

const BIN_NANOS: u64 = 10_000;
const BINS: usize = 20_000;

/// Durations in 10 us bins up to 200 ms (longer ones in an overflow count, the maximum exact).
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    bins: Vec<u32>,
    overflow: u64,
    count: u64,
    max: Duration,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    pub fn new() -> Self {
        Self {
            bins: vec![0; BINS],
            overflow: 0,
            count: 0,
            max: Duration::ZERO,
        }
    }

    pub fn record(&mut self, d: Duration) {
        let bin = (d.as_nanos() / BIN_NANOS as u128) as usize;
        match self.bins.get_mut(bin) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
        self.count += 1;
        self.max = self.max.max(d);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The value below which `p` percent of the samples lie (bin centre, s); NaN when empty.
    pub fn quantile_secs(&self, p: f64) -> f64 {
        if self.count == 0 {
            return f64::NAN;
        }
        let rank = ((p / 100.0) * (self.count - 1) as f64).round() as u64;
        let mut seen = 0u64;
        for (k, &n) in self.bins.iter().enumerate() {
            seen += n as u64;
            if seen > rank {
                let centre = (k as u64 * BIN_NANOS + BIN_NANOS / 2) as f64 * 1e-9;
                return centre.min(self.max.as_secs_f64());
            }
        }
        self.max.as_secs_f64()
    }

    /// Median, p99 and max in milliseconds.
    pub fn percentiles_ms(&self) -> Percentiles {
        if self.count == 0 {
            return Percentiles::default();
        }
        Percentiles {
            count: self.count,
            median: self.quantile_secs(50.0) * 1e3,
            p99: self.quantile_secs(99.0) * 1e3,
            max: self.max.as_secs_f64() * 1e3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_quantiles_are_within_one_bin() {
        let mut h = LatencyHistogram::new();
        for k in 0..1000u64 {
            h.record(Duration::from_micros(k));
        }
        h.record(Duration::from_secs(1));
        let p = h.percentiles_ms();
        assert_eq!(p.count, 1001);
        assert!((p.median - 0.5).abs() <= 0.01, "{p:?}");
        assert!((p.p99 - 0.99).abs() <= 0.01, "{p:?}");
        assert_eq!(p.max, 1000.0);
        let exact = percentiles(&[3.0, 1.0, 2.0]);
        assert_eq!((exact.median, exact.max, exact.count), (2.0, 3.0, 3));
    }
}
