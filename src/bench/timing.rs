//! Timing helper: many samples of a batch of calls, summarised by median and spread.

use std::time::Instant;

/// The median of `values` (the mean of the middle two for an even count; NaN for none).
pub fn median(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    match sorted.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => sorted[n / 2],
        n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    }
}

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

/// CPU time (user + system) of this process and all its threads so far, seconds: a batch's CPU
/// time is its cost on the machine whatever else the machine runs (wall time on a loaded
/// machine includes the time the scheduler gave to others).
pub fn process_cpu_secs() -> f64 {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage fills the struct it is given; RUSAGE_SELF is always valid.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, usage.as_mut_ptr()) };
    if rc != 0 {
        return f64::NAN;
    }
    // SAFETY: initialised by the successful call above.
    let usage = unsafe { usage.assume_init() };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    seconds(usage.ru_utime) + seconds(usage.ru_stime)
}
