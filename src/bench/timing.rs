//! Timing helper: many samples of a batch of calls, summarised by median and spread.

use std::time::Instant;

/// Per-call time of a measured closure, nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Summary {
    pub median_ns: f64,
    pub p10_ns: f64,
    pub p90_ns: f64,
    pub samples: usize,
    pub calls_per_sample: usize,
}

/// Runs `call(k)` in `samples` batches of `calls_per_sample` (after a warm-up batch) and
/// summarises the per-call time. `k` counts calls, so callers can cycle through inputs.
pub fn measure(samples: usize, calls_per_sample: usize, mut call: impl FnMut(usize)) -> Summary {
    let samples = samples.max(1);
    let calls_per_sample = calls_per_sample.max(1);
    for k in 0..calls_per_sample {
        call(k);
    }
    let mut per_call_ns: Vec<f64> = (0..samples)
        .map(|s| {
            let start = Instant::now();
            for k in 0..calls_per_sample {
                call(s * calls_per_sample + k);
            }
            start.elapsed().as_nanos() as f64 / calls_per_sample as f64
        })
        .collect();
    per_call_ns.sort_by(f64::total_cmp);
    let at = |p: f64| per_call_ns[((per_call_ns.len() - 1) as f64 * p).round() as usize];
    Summary {
        median_ns: at(0.5),
        p10_ns: at(0.1),
        p90_ns: at(0.9),
        samples,
        calls_per_sample,
    }
}
