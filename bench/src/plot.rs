//! Percentile-distribution plots of latency histograms: drawn by
//! slosh-plot (one definition for the bench and the figures).

use std::path::Path;

use hdrhistogram::Histogram;

/// Draw the percentile distributions of `series` (ns histograms) to
/// `path` (a PNG) and the same figure as SVG next to it.
pub fn percentiles(
    path: &Path,
    title: &str,
    series: &[(&str, &Histogram<u64>)],
) -> Result<(), String> {
    slosh_plot::latency_percentiles(
        &path.with_extension(""),
        title,
        series,
        &slosh_plot::Canvas::default(),
    )
    .map(|_| ())
    .map_err(|e| e.to_string())
}
