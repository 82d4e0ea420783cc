//! Latency statistics: hdrhistogram in ns, summaries in µs, `.hgrm` files.

use std::fmt::Write as _;
use std::path::Path;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Highest value a latency histogram holds: 100 s in ns (larger values are
/// clamped to it and still counted).
pub const MAX_NS: u64 = 100_000_000_000;

/// A latency histogram in ns with 3 significant digits. Recording never
/// allocates (the bucket array is sized at construction).
#[derive(Debug, Clone)]
pub struct Latency {
    h: Histogram<u64>,
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    /// An empty histogram covering 1 ns ..= 100 s.
    pub fn new() -> Self {
        Self {
            h: Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid static bounds"),
        }
    }

    /// Record one value (ns); values are clamped into the histogram's range.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let _ = self.h.record(ns.clamp(1, MAX_NS));
    }

    /// Record `b − a` if both stamps are set and ordered.
    #[inline]
    pub fn record_span(&mut self, a: u64, b: u64) {
        if a != 0 && b >= a {
            self.record(b - a);
        }
    }

    /// The 99th percentile (ns; 0 if empty).
    pub fn p99_ns(&self) -> u64 {
        if self.h.is_empty() {
            0
        } else {
            self.h.value_at_quantile(0.99)
        }
    }

    /// Number of values.
    pub fn len(&self) -> u64 {
        self.h.len()
    }

    /// True if nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }

    /// The underlying histogram.
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.h
    }

    /// Percentiles in µs.
    pub fn summary(&self) -> Summary {
        let q = |p: f64| self.h.value_at_quantile(p) as f64 / 1000.0;
        Summary {
            count: self.h.len(),
            p50: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            p999: q(0.999),
            p9999: q(0.9999),
            max: self.h.max() as f64 / 1000.0,
            mean: self.h.mean() / 1000.0,
        }
    }

    /// The percentile distribution in the classic HdrHistogram `.hgrm` text
    /// format (values in µs), as HistogramLogProcessor prints it.
    pub fn hgrm(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:>12} {:>14} {:>10} {:>14}\n",
            "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
        );
        if !self.h.is_empty() {
            for v in self.h.iter_quantiles(5) {
                let p = v.quantile_iterated_to();
                let val = v.value_iterated_to() as f64 / 1000.0;
                if p < 1.0 {
                    let _ = writeln!(
                        s,
                        "{:>12.3} {:>14.12} {:>10} {:>14.2}",
                        val,
                        p,
                        v.count_since_last_iteration(),
                        1.0 / (1.0 - p)
                    );
                } else {
                    let _ = writeln!(
                        s,
                        "{:>12.3} {:>14.12} {:>10}",
                        val,
                        p,
                        v.count_since_last_iteration()
                    );
                }
            }
        }
        let sm = self.summary();
        let _ = writeln!(
            s,
            "#[Mean    = {:>12.3}, StdDeviation   = {:>12.3}]",
            sm.mean,
            self.h.stdev() / 1000.0
        );
        let _ = writeln!(
            s,
            "#[Max     = {:>12.3}, Total count    = {:>12}]",
            sm.max, sm.count
        );
        let _ = writeln!(
            s,
            "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
            self.h.buckets(),
            self.h.distinct_values()
        );
        s
    }

    /// Write [`Latency::hgrm`] to `path` (whole, never through a link).
    pub fn write_hgrm(&self, path: &Path) -> Result<(), slosh_outfile::OutError> {
        slosh_outfile::write(path, self.hgrm().as_bytes())
    }

    /// [`Latency::write_hgrm`] for a by-product percentile file: a failure
    /// is a warning on stderr (the run's figures are in its JSON), never
    /// silent.
    pub fn save_hgrm(&self, path: &Path) {
        if let Err(e) = self.write_hgrm(path) {
            tracing::warn!("percentile file not written: {e}");
        }
    }
}

/// Percentiles of a latency histogram, µs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of values.
    pub count: u64,
    /// Median (µs).
    pub p50: f64,
    /// 90th percentile (µs).
    pub p90: f64,
    /// 99th percentile (µs).
    pub p99: f64,
    /// 99.9th percentile (µs).
    pub p999: f64,
    /// 99.99th percentile (µs).
    pub p9999: f64,
    /// Maximum (µs).
    pub max: f64,
    /// Mean (µs).
    pub mean: f64,
}

/// One line of a latency table: name and the percentiles, µs.
pub fn table_row(name: &str, s: &Summary) -> String {
    format!(
        "{:<22} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10.1}",
        name, s.count, s.p50, s.p90, s.p99, s.p999, s.p9999, s.max
    )
}

/// Header of [`table_row`] lines.
pub fn table_header() -> String {
    format!(
        "{:<22} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "latency (µs)", "count", "p50", "p90", "p99", "p99.9", "p99.99", "max"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_matches_a_known_distribution() {
        // 1..=10000 µs uniformly: the p-quantile is p·10000 µs (3 digits).
        let mut l = Latency::new();
        for i in 1..=10_000u64 {
            l.record(i * 1000);
        }
        let s = l.summary();
        assert_eq!(s.count, 10_000);
        assert!((s.p50 - 5000.0).abs() / 5000.0 < 2e-3, "{}", s.p50);
        assert!((s.p99 - 9900.0).abs() / 9900.0 < 2e-3, "{}", s.p99);
        assert!((s.max - 10_000.0).abs() / 10_000.0 < 2e-3, "{}", s.max);
        let text = l.hgrm();
        assert!(text.contains("Percentile"));
        assert!(text.contains("Total count    =        10000"));
    }

    #[test]
    fn spans_ignore_unset_and_reversed_stamps() {
        let mut l = Latency::new();
        l.record_span(0, 5);
        l.record_span(10, 5);
        assert!(l.is_empty());
        l.record_span(5, 10);
        assert_eq!(l.len(), 1);
    }
}
