//! `.hgrm` files read back to the percentiles they were written from, and
//! latency plots from histograms and from files.

use crate::common;

use common::{png_size, svg_text};
use slosh_plot::{hgrm_percentiles, latency_percentiles, parse_hgrm, read_hgrm, Canvas};

/// hdr-histogram-js' `outputPercentileDistribution()` of 25, 50, 75 (its
/// documented output, the Java format).
const JS_25_50_75: &str = "       Value     Percentile TotalCount 1/(1-Percentile)

      25.000 0.000000000000          1           1.00
      25.000 0.100000000000          1           1.11
      25.000 0.200000000000          1           1.25
      25.000 0.300000000000          1           1.43
      50.000 0.400000000000          2           1.67
      50.000 0.500000000000          2           2.00
      50.000 0.550000000000          2           2.22
      50.000 0.600000000000          2           2.50
      50.000 0.650000000000          2           2.86
      75.000 0.700000000000          3           3.33
      75.000 1.000000000000          3
#[Mean    =       50.000, StdDeviation   =       20.412]
#[Max     =       75.000, Total count    =            3]
#[Buckets =           43, SubBuckets     =         2048]
";

fn histogram(values: impl IntoIterator<Item = u64>) -> hdrhistogram::Histogram<u64> {
    let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 100_000_000_000, 3).unwrap();
    values.into_iter().for_each(|v| h.record(v).unwrap());
    h
}

#[test]
fn hdrhistograms_own_format_reads_back_to_its_percentiles() {
    let h = histogram([25, 50, 75]);
    let pts = parse_hgrm(JS_25_50_75).unwrap();
    assert_eq!(pts.len(), 11);
    for p in &pts {
        assert_eq!(p.value, h.value_at_quantile(p.percentile) as f64, "{p:?}");
        assert!((p.inverse - 1.0 / (1.0 - p.percentile)).abs() < 0.01 || p.percentile == 1.0);
    }
    assert!(pts[10].inverse.is_infinite() && pts[10].total_count == 3);
    // The CSV form of the same (`useCsvFormat`): quoted header, Infinity.
    let csv: String = std::iter::once(
        "\"Value\",\"Percentile\",\"TotalCount\",\"1/(1-Percentile)\"\n".to_string(),
    )
    .chain(pts.iter().map(|p| {
        format!(
            "{:.3},{:.12},{},{}\n",
            p.value, p.percentile, p.total_count, p.inverse
        )
    }))
    .collect();
    assert!(csv.contains(",inf\n"));
    let csv = csv.replace(",inf\n", ",Infinity\n");
    assert_eq!(parse_hgrm(&csv).unwrap(), pts);
}

#[test]
fn the_benchs_hgrm_files_read_back_to_the_histograms_percentiles() {
    let mut l = slosh_node::stats::Latency::new();
    // A skewed latency distribution in ns: mostly ~40 µs, a tail to ~2 ms.
    for i in 0..20_000u64 {
        let tail = if i % 997 == 0 { 2_000_000 } else { 0 };
        l.record(30_000 + (i * 7919) % 20_000 + tail);
    }
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("e2e.hgrm");
    l.write_hgrm(&file).unwrap();
    let pts = read_hgrm(&file).unwrap();
    let h = l.histogram();
    let want: Vec<_> = h.iter_quantiles(5).collect();
    assert_eq!(pts.len(), want.len());
    for (p, w) in pts.iter().zip(&want) {
        // Values in µs with 3 decimals: the ns exactly.
        assert_eq!((p.value * 1e3).round() as u64, w.value_iterated_to());
        assert!((p.percentile - w.quantile_iterated_to()).abs() < 1e-12);
    }
    let s = l.summary();
    let last = pts.last().unwrap();
    assert_eq!((last.value, last.percentile), (s.max, 1.0));
}

#[test]
fn latency_plots_from_histograms_and_files_name_each_curve() {
    let tmp = tempfile::tempdir().unwrap();
    let a = histogram((1..=10_000).map(|i| 20_000 + i * 3));
    let b = histogram((1..=10_000).map(|i| 30_000 + i * i / 50));
    let out = tmp.path().join("loop_percentiles");
    let files = latency_percentiles(
        &out,
        "loop latency",
        &[("iceoryx2", &a), ("uds", &b)],
        &Canvas::default(),
    )
    .unwrap();
    assert_eq!(
        files,
        [out.with_extension("png"), out.with_extension("svg")]
    );
    assert_eq!(png_size(&files[0]), (800, 500));
    let text = svg_text(&files[1]);
    for l in [
        "iceoryx2",
        "uds",
        "50%",
        "90%",
        "99%",
        "99.9%",
        "latency (µs)",
    ] {
        assert!(text.contains(l), "no {l}");
    }

    let pts = parse_hgrm(JS_25_50_75).unwrap();
    let out = tmp.path().join("from_files");
    let files = hgrm_percentiles(
        &out,
        "files",
        &[("js", &pts), ("again", &pts)],
        &Canvas::default(),
    )
    .unwrap();
    let text = svg_text(&files[1]);
    assert!(text.contains("js") && text.contains("again"));
    let e = read_hgrm(&tmp.path().join("none.hgrm"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("none.hgrm"), "{e}");
}
