//! Every figure from recorded runs: PNG and SVG, overlaid series in the
//! legend, nothing half-written left behind.

use crate::common;

use common::*;
use slosh_plot::{all_figures, open_loop_figures, Canvas, PlotError, Scene, Series, FIGURES};

fn runs(dir: &std::path::Path) -> (Vec<Series>, Scene) {
    let a = write_log(dir, &Run::new("tsmc", 0.0));
    let b = write_log(dir, &Run::new("lqr", 0.05));
    let series = vec![Series::from_log(&a).unwrap(), Series::from_log(&b).unwrap()];
    (series, Scene::from_log(&a).unwrap())
}

fn assert_figure_files(files: &[std::path::PathBuf], labels: &[&str]) {
    for f in files {
        match f.extension().and_then(|e| e.to_str()) {
            Some("png") => assert_eq!(png_size(f), (800, 500), "{}", f.display()),
            Some("svg") => {
                let text = svg_text(f);
                for l in labels {
                    assert!(text.contains(l), "{}: no legend entry {l}", f.display());
                }
            }
            _ => panic!("unexpected file {}", f.display()),
        }
    }
}

fn leftovers(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect()
}

#[test]
fn every_figure_is_a_png_and_an_svg_naming_every_overlaid_run() {
    let tmp = tempfile::tempdir().unwrap();
    let (series, scene) = runs(tmp.path());
    assert_eq!(series[0].label, "tsmc + CBF closed-form");
    let out = tmp.path().join("figs");
    let files = all_figures(&series, &scene, &out, &Canvas::default()).unwrap();
    let want: Vec<_> = FIGURES
        .iter()
        .flat_map(|(n, _)| [format!("{n}.png"), format!("{n}.svg")])
        .map(|n| out.join(n))
        .collect();
    assert_eq!(files, want);
    assert_figure_files(&files, &["tsmc + CBF closed-form", "lqr + CBF closed-form"]);
    // Scene and limits are drawn and named too.
    let path_svg = svg_text(&out.join("path.svg"));
    for l in ["obstacle", "grown by R + margin", "workspace", "reference"] {
        assert!(path_svg.contains(l), "path.svg: no {l}");
    }
    // Two runs: each one's distance to its reference tells them apart.
    assert!(path_svg.contains("distance to the reference path"));
    let one = tmp.path().join("one");
    all_figures(&series[..1], &scene, &one, &Canvas::default()).unwrap();
    assert!(!svg_text(&one.join("path.svg")).contains("distance to the reference path"));
    assert!(svg_text(&out.join("sloshing_height.svg")).contains("η max = 0.01 m"));
    let u = svg_text(&out.join("control_input.svg"));
    assert!(u.contains("tsmc + CBF closed-form nominal") && u.contains("veto (fallback)"));
    assert!(leftovers(&out).is_empty());
}

#[test]
fn a_run_without_estimates_skips_the_estimation_error_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let mut run = Run::new("smc", 0.0);
    run.estimates = false;
    let s = Series::from_log(&write_log(tmp.path(), &run)).unwrap();
    assert!(
        s.q_err[0].is_empty() && !s.dq[2].is_empty(),
        "velocity from differences"
    );
    let files = all_figures(
        &[s],
        &Scene::default(),
        &tmp.path().join("f"),
        &Canvas::default(),
    )
    .unwrap();
    assert_eq!(files.len(), 10);
    assert!(!files
        .iter()
        .any(|f| f.to_string_lossy().contains("estimation_error")));
}

#[test]
fn the_open_loop_comparison_overlays_methods_filled_in_directly() {
    // No log: columns filled by hand, as the open-loop comparison does.
    let t: Vec<f64> = (0..300).map(|k| k as f64 * 0.01).collect();
    let p = slosh_model::Params::from_config(&scenario().model).unwrap();
    let methods = ["212", "IS", "R2R", "TO"].map(|name| {
        let mut s = Series::new(name, t.clone());
        let a = 1.0 + name.len() as f64;
        s.q = [
            t.iter().map(|t| 1e-3 * a * (9.0 * t).sin()).collect(),
            vec![0.0; t.len()],
            t.iter().map(|t| t * t).collect(),
            t.iter().map(|t| 0.5 * t * t).collect(),
        ];
        s.u = [vec![2.0; t.len()], vec![1.0; t.len()]];
        s.differentiate();
        s.set_eta(&p);
        s
    });
    let tmp = tempfile::tempdir().unwrap();
    let files =
        open_loop_figures(&methods, &Scene::default(), tmp.path(), &Canvas::default()).unwrap();
    assert_eq!(files.len(), 8);
    assert!(files[7].ends_with("fig4_4_sloshing_height.svg"));
    assert_figure_files(&files, &["212", "IS", "R2R", "TO"]);
}

#[test]
fn an_unwritable_directory_and_ragged_columns_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let (series, scene) = runs(tmp.path());
    let file = tmp.path().join("not-a-dir");
    std::fs::write(&file, "x").unwrap();
    let dir = file.join("figs");
    let e = all_figures(&series, &scene, &dir, &Canvas::default()).unwrap_err();
    assert!(matches!(e, PlotError::Write { .. }), "{e}");
    assert!(e.to_string().starts_with(&dir.display().to_string()), "{e}");
    assert_eq!(e.to_string().lines().count(), 1);

    let mut bad = series[0].clone();
    bad.u[1].pop();
    let e = slosh_plot::control_input(
        &tmp.path().join("u"),
        "u",
        &[bad],
        &scene,
        &Canvas::default(),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("u[1] has 499 entries, t has 500"),
        "{e}"
    );
    assert!(leftovers(tmp.path()).is_empty());
}

#[test]
fn a_canvas_scales_the_image_and_refuses_what_it_cannot_draw() {
    let tmp = tempfile::tempdir().unwrap();
    let (series, scene) = runs(tmp.path());
    let big = Canvas::new(1000, 600, 2.0).unwrap();
    let files = all_figures(&series, &scene, &tmp.path().join("x2"), &big).unwrap();
    let png = files.iter().find(|f| f.ends_with("position.png")).unwrap();
    assert_eq!(png_size(png), (2000, 1200));
    // The fonts grow with the scale: the title is drawn at twice the size.
    let files = all_figures(&series, &scene, &tmp.path().join("x1"), &Canvas::default()).unwrap();
    let one = files.iter().find(|f| f.ends_with("position.svg")).unwrap();
    let title_font = |svg: &std::path::Path| -> f64 {
        let text = std::fs::read_to_string(svg).unwrap();
        text.split("font-size=\"")
            .skip(1)
            .filter_map(|t| t.split('"').next()?.parse::<f64>().ok())
            .fold(0.0, f64::max)
    };
    let ratio = title_font(&png.with_extension("svg")) / title_font(one);
    assert!((ratio - 2.0).abs() < 0.01, "title font x{ratio}");
    for (w, h, scale, says) in [
        (100, 500, 1.0, "width 100 px: must be in 200..=8000"),
        (800, 9000, 1.0, "height 9000 px: must be in 200..=8000"),
        (800, 500, 0.0, "scale 0: must be in 0.5..=8"),
        (800, 500, f64::NAN, "scale NaN"),
    ] {
        let e = Canvas::new(w, h, scale).unwrap_err();
        assert!(e.starts_with(says), "{e}");
    }
}
