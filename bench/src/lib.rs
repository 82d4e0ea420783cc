//! slosh-bench: benchmarks of the slosh stack, one file per benchmark under
//! `benches/` (`cargo bench -p slosh-bench --bench <name>`), plain
//! `harness = false` programs timed with `std::time::Instant`.
#![warn(missing_docs)]

use std::path::PathBuf;

/// Path of a scenario shipped in `deploy/scenarios/`.
pub fn scenario_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/scenarios")
        .join(name)
}

/// Repetitions from the `REPS` environment variable, else `default`.
pub fn reps(default: usize) -> usize {
    std::env::var("REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A histogram of per-cycle times in ns (1 ns to 10 s, 3 digits).
pub fn step_hist() -> hdrhistogram::Histogram<u64> {
    hdrhistogram::Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).expect("valid bounds")
}

/// Median and 90th percentile (ms) of wall times given in ms.
pub fn median_p90(samples_ms: &[f64]) -> (f64, f64) {
    let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 3_600_000_000, 3)
        .expect("histogram bounds are valid");
    for &s in samples_ms {
        // Microsecond resolution.
        let _ = h.record((s * 1e3).round().max(1.0) as u64);
    }
    (
        h.value_at_quantile(0.5) as f64 / 1e3,
        h.value_at_quantile(0.9) as f64 / 1e3,
    )
}

pub mod floor;
pub mod hop;
pub mod loopbench;
pub mod place;
pub mod plot;
pub mod table;
