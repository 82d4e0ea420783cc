//! Figures: `slosh sim --plot`, `slosh compare --plot` and `slosh plot`
//! write every figure as a PNG that decodes to its size and an SVG that is
//! a whole document naming every overlaid run, for each thesis scenario;
//! bad input is one line and exit 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn slosh(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(args)
        .output()
        .expect("run slosh")
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn scenario(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../deploy/scenarios/{name}.toml"))
        .display()
        .to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every `name` is in `dir` as a PNG (decoded) and an SVG (whole, with
/// each label); nothing half-written is left.
fn assert_figures(dir: &Path, names: &[&str], labels: &[&str]) {
    for name in names {
        let png = dir.join(format!("{name}.png"));
        let img = image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        assert_eq!((img.width(), img.height()), (800, 500), "{}", png.display());
        // Something was drawn: not a blank page.
        let rgb = img.to_rgb8();
        let inked = rgb.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(inked > 5_000, "{}: {inked} inked pixels", png.display());
        let svg = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
        assert!(
            svg.trim_start().starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{name}.svg is not a whole document"
        );
        for l in labels {
            assert!(svg.contains(l), "{name}.svg does not name {l}");
        }
    }
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        assert!(!n.ends_with(".partial"), "{n} left behind");
    }
}

const CLOSED_LOOP: [&str; 6] = [
    "path",
    "position",
    "velocity",
    "sloshing_height",
    "control_input",
    "estimation_error",
];

#[test]
fn sim_plots_every_figure_of_each_thesis_scenario() {
    let tmp = tempfile::tempdir().unwrap();
    for name in ["table41", "sec41", "sec43", "sec44"] {
        let dir = tmp.path().join(name);
        let o = slosh(&[
            "sim",
            &scenario(name),
            "--controller",
            "tsmc",
            "--plot",
            s(&dir),
        ]);
        // Drawn also when the run broke a limit (table41's TSMC ends
        // outside the goal tolerance: exit 3 with the figures).
        assert!(
            matches!(o.status.code(), Some(0 | 3)),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_figures(&dir, &CLOSED_LOOP, &["tsmc"]);
        // The log the figures were drawn from stays for replay and export.
        assert!(dir.join(format!("{name}.slog")).is_file());
    }
}

#[test]
fn compare_plots_the_open_loop_figures_with_every_method() {
    let tmp = tempfile::tempdir().unwrap();
    ok(&slosh(&[
        "compare",
        &scenario("sec41"),
        "--plot",
        s(tmp.path()),
    ]));
    assert_figures(
        tmp.path(),
        &[
            "fig4_1_position",
            "fig4_2_velocity",
            "fig4_3_acceleration",
            "fig4_4_sloshing_height",
        ],
        &[
            "2-1-2",
            "ZV shaper",
            "ZVD shaper",
            "rest-to-rest",
            "time-optimal",
        ],
    );
}

#[test]
fn plot_overlays_logs_csv_exports_and_latency_files() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let (a, b) = (t.join("tsmc.slog"), t.join("lqr.slog"));
    for (law, log) in [("tsmc", &a), ("lqr", &b)] {
        ok(&slosh(&[
            "sim",
            &scenario("sec43"),
            "--controller",
            law,
            "--record",
            s(log),
        ]));
    }
    let both = t.join("both");
    let o = slosh(&[
        "plot",
        s(&a),
        s(&b),
        "--out",
        s(&both),
        "--label",
        "TSMC run",
        "--label",
        "LQR run",
        "--json",
    ]);
    ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["files"].as_array().unwrap().len(), 12, "{v}");
    assert_figures(&both, &CLOSED_LOOP, &["TSMC run", "LQR run"]);

    // A CSV export plots with the scenario it was recorded with.
    let csv = t.join("csv");
    ok(&slosh(&["export", s(&a), "--csv", s(&csv)]));
    let from_csv = t.join("from-csv");
    ok(&slosh(&[
        "plot",
        s(&csv),
        "--scenario",
        &scenario("sec43"),
        "--out",
        s(&from_csv),
    ]));
    assert_figures(
        &from_csv,
        &["path", "sloshing_height", "control_input"],
        &[],
    );

    // Latency histograms in HdrHistogram's percentile format.
    let hgrm = t.join("e2e.hgrm");
    let mut h = slosh_hgrm_text();
    h.push('\n');
    std::fs::write(&hgrm, h).unwrap();
    let lat = t.join("lat");
    ok(&slosh(&["plot", s(&hgrm), "--out", s(&lat)]));
    // Named for what a run's e2e.hgrm measures, in the title and legend.
    assert_figures(
        &lat,
        &["latency"],
        &[
            "End-to-end: measurement sent to actuation received",
            "end-to-end",
        ],
    );
    // --size and --scale: the image's pixels.
    let big = t.join("big");
    ok(&slosh(&[
        "plot",
        s(&hgrm),
        "--out",
        s(&big),
        "--size",
        "600x400",
        "--scale",
        "2",
    ]));
    let img = image::open(big.join("latency.png")).unwrap();
    assert_eq!((img.width(), img.height()), (1200, 800));

    // Bad input: one line naming what is wrong, exit 2.
    for (args, says) in [
        (vec!["plot", s(&csv), "--out", s(&lat)], "--scenario"),
        (
            vec!["plot", "/nonexistent.slog", "--out", s(&lat)],
            "/nonexistent.slog",
        ),
        (
            vec![
                "plot",
                s(&a),
                "--out",
                s(&lat),
                "--label",
                "x",
                "--label",
                "y",
            ],
            "--label",
        ),
        (
            vec!["plot", s(&hgrm), "--out", s(&big), "--size", "800"],
            "--size 800: expected WIDTHxHEIGHT",
        ),
        (
            vec!["plot", s(&hgrm), "--out", s(&big), "--size", "50x500"],
            "--size 50x500: width 50 px",
        ),
        (
            vec!["plot", s(&hgrm), "--out", s(&big), "--scale", "0"],
            "--scale: scale 0: must be in",
        ),
        (
            vec![
                "sim",
                &scenario("sec43"),
                "--plot",
                s(&big),
                "--scale",
                "20",
            ],
            "--scale: scale 20",
        ),
    ] {
        let o = slosh(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says) && err.lines().count() == 1, "{err}");
    }
}

/// A percentile distribution as HdrHistogram writes it (values in µs).
fn slosh_hgrm_text() -> String {
    let mut out = String::from("       Value     Percentile TotalCount 1/(1-Percentile)\n\n");
    for (i, (v, q)) in [
        (20.0, 0.0),
        (40.0, 0.5),
        (60.0, 0.9),
        (90.0, 0.99),
        (150.0, 0.999),
    ]
    .iter()
    .enumerate()
    {
        let inv = if *q < 1.0 {
            1.0 / (1.0 - q)
        } else {
            f64::INFINITY
        };
        out.push_str(&format!(
            "{v:12.3} {q:14.12} {:10} {inv:14.2}\n",
            (i + 1) * 100
        ));
    }
    out
}

#[test]
fn report_regenerates_chapter_4_with_tables_and_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let scenarios = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios");
    let o = slosh(&[
        "report",
        "--out",
        s(tmp.path()),
        "--scenarios",
        s(&scenarios),
        "--json",
    ]);
    ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // Every strategy of Tables 4.2 and 4.3 ran and reports its indices.
    let tables = v["tables"].as_array().unwrap();
    assert_eq!(tables.len(), 2);
    for (t, n) in tables.iter().zip([4, 5]) {
        let runs = t["runs"].as_array().unwrap();
        assert_eq!(runs.len(), n, "{}", t["title"]);
        for r in runs {
            assert!(
                r["sim"]["indices"]["x0"]["ise"].as_f64().unwrap() > 0.0,
                "{r}"
            );
        }
    }
    // The CBF keeps sec44 under η̄ max where TSMC alone goes over it.
    let sec44 = &tables[1]["runs"];
    let eta = |i: usize| sec44[i]["sim"]["max_eta"].as_f64().unwrap();
    let limit = sec44[0]["sim"]["eta_max"].as_f64().unwrap();
    assert!(
        eta(0) > limit && eta(1) <= limit,
        "{} {} {limit}",
        eta(0),
        eta(1)
    );
    let md = std::fs::read_to_string(tmp.path().join("report.md")).unwrap();
    for needle in [
        "Section 4.1",
        "Table 4.2",
        "Table 4.3",
        "| x_0 | LQR |",
        "TSMC-CBF QP",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle}");
    }
    assert_figures(
        &tmp.path().join("sec41"),
        &["fig4_4_sloshing_height"],
        &["time-optimal"],
    );
    assert_figures(
        &tmp.path().join("sec43"),
        &CLOSED_LOOP,
        &["TSMC", "LMPC", "SMC", "LQR"],
    );
    assert_figures(&tmp.path().join("sec44"), &CLOSED_LOOP, &["TSMC (no CBF)"]);
    assert!(tmp.path().join("logs/sec44-tsmc-cbf.slog").is_file());
}

#[test]
fn plot_of_a_log_without_measurements_is_refused_and_creates_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let full = t.join("full.slog");
    ok(&slosh(&[
        "sim",
        &scenario("sec43"),
        "--controller",
        "lqr",
        "--record",
        s(&full),
    ]));
    // Only the magic and the header frame: what a recorder leaves that
    // died before its first chunk.
    let bytes = std::fs::read(&full).unwrap();
    let header_end = 16 + u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    let head = t.join("head.slog");
    std::fs::write(&head, &bytes[..header_end]).unwrap();
    let out = t.join("figs");
    let o = slosh(&["plot", s(&head), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("nothing to plot"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!out.exists(), "no figure directory");
}
