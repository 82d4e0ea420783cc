//! The thesis' Chapter 4 figures from [`Series`] and a [`Scene`]: each
//! function writes `<out>.png` and `<out>.svg` and returns their paths.

use std::path::{Path, PathBuf};

use plotters::style::RGBColor;
use slosh_wire::actuation_flags;

use crate::chart::{color, Figure, HLine, Panel, Style};
use crate::curves::{line, lines, panel, references};
use crate::files::{write_figure, Canvas};
use crate::plane::path;
use crate::series::{Series, X0, X1, Y1};
use crate::{PlotError, Scene};

/// The figures [`all_figures`] writes: file name and title (the thesis'
/// caption).
pub const FIGURES: [(&str, &str); 6] = [
    ("path", "Displacement of container position along xy-axis"),
    ("position", "Container position and tracking error"),
    (
        "velocity",
        "Velocity of sloshing mass and velocity of container",
    ),
    (
        "sloshing_height",
        "Displacement of sloshing mass and sloshing height",
    ),
    (
        "control_input",
        "Control signal input: acceleration of container",
    ),
    ("estimation_error", "Error estimation of the state q"),
];

pub(crate) fn draw(
    out: &Path,
    title: &str,
    series: &[Series],
    rows: Vec<Vec<Panel>>,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    series.iter().try_for_each(Series::check)?;
    let fig = Figure {
        title: title.into(),
        rows,
    };
    write_figure(out, &fig, canvas)
}

/// Container position x0, y0 with the reference, and the tracking errors
/// when there is a reference (Fig. 4.9, 4.16; open loop: Fig. 4.1).
pub fn position(
    out: &Path,
    title: &str,
    series: &[Series],
    _scene: &Scene,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let axis = |a: usize, name: &str| {
        let mut l = references(series, move |s| (&s.t, &s.q_ref[a]));
        l.extend(lines(series, move |s| (&s.t, &s.q[X0 + a])));
        panel(name, &format!("{name} (m)"), l)
    };
    let mut rows = vec![vec![axis(0, "x0"), axis(1, "y0")]];
    let err: Vec<[Vec<f64>; 2]> = series.iter().map(Series::tracking_error).collect();
    if err.iter().any(|e| !e[0].is_empty()) {
        let e = |a: usize, name: &str| {
            let l = series
                .iter()
                .zip(&err)
                .enumerate()
                .filter(|(_, (_, e))| !e[a].is_empty())
                .map(|(i, (s, e))| line(Some(s.label.clone()), &s.t, &e[a], Style::solid(color(i))))
                .collect();
            panel(
                &format!("tracking error {name} − {name},ref"),
                &format!("e_{name} (m)"),
                l,
            )
        };
        rows.push(vec![e(0, "x0"), e(1, "y0")]);
    }
    draw(out, title, series, rows, canvas)
}

/// Container velocity with the reference, and the sloshing mass' velocity
/// (Fig. 4.10-4.11, 4.17-4.18; open loop: Fig. 4.2).
pub fn velocity(
    out: &Path,
    title: &str,
    series: &[Series],
    _scene: &Scene,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let container = |a: usize, name: &str| {
        let mut l = references(series, move |s| (&s.t, &s.dq_ref[a]));
        l.extend(lines(series, move |s| (&s.t, &s.dq[X0 + a])));
        panel(&format!("container {name}"), &format!("{name} (m/s)"), l)
    };
    let mut rows = vec![vec![container(0, "ẋ0"), container(1, "ẏ0")]];
    if series.iter().any(|s| !s.dq[X1].is_empty()) {
        let slosh = |i: usize, name: &str| {
            panel(
                &format!("sloshing mass {name}"),
                &format!("{name} (m/s)"),
                lines(series, move |s| (&s.t, &s.dq[i])),
            )
        };
        rows.push(vec![slosh(X1, "ẋ1"), slosh(Y1, "ẏ1")]);
    }
    draw(out, title, series, rows, canvas)
}

/// Sloshing mass displacement x1, y1 and the sloshing height η̄ with the
/// η̄ max line (Fig. 4.8, 4.15; several methods overlaid: Fig. 4.4).
pub fn sloshing_height(
    out: &Path,
    title: &str,
    series: &[Series],
    scene: &Scene,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut eta = panel(
        "maximum sloshing height η (2.16)",
        "η (m)",
        lines(series, |s| (&s.t, &s.eta)),
    );
    if scene.eta_max > 0.0 {
        eta.hlines.push(HLine {
            label: Some(format!("η max = {} m", scene.eta_max)),
            y: scene.eta_max,
            style: Style::dashed(RGBColor(200, 0, 0)),
        });
    }
    let slosh = |i: usize, name: &str| {
        panel(
            &format!("sloshing mass {name}"),
            &format!("{name} (m)"),
            lines(series, move |s| (&s.t, &s.q[i])),
        )
    };
    let mut rows = vec![vec![eta]];
    if series.iter().any(|s| !s.q[X1].is_empty()) {
        rows.insert(0, vec![slosh(X1, "x1"), slosh(Y1, "y1")]);
    }
    draw(out, title, series, rows, canvas)
}

/// Applied input u (solid), the controller's nominal input where the
/// safety filter changed it (faint), ±u max and vetoed cycles (dots)
/// (Fig. 4.12, 4.19; open loop: Fig. 4.3).
pub fn control_input(
    out: &Path,
    title: &str,
    series: &[Series],
    scene: &Scene,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let axis = |a: usize, name: &str| {
        let mut l = Vec::new();
        for (i, s) in series.iter().enumerate() {
            if s.u[a].is_empty() {
                continue;
            }
            l.push(line(
                Some(s.label.clone()),
                &s.t,
                &s.u[a],
                Style::solid(color(i)),
            ));
            let nominal = &s.u_nominal[a];
            if !nominal.is_empty()
                && nominal
                    .iter()
                    .zip(&s.u[a])
                    .any(|(n, u)| n != u && n.is_finite())
            {
                l.push(line(
                    Some(format!("{} nominal", s.label)),
                    &s.t,
                    nominal,
                    Style::faint(color(i)),
                ));
            }
            let veto: Vec<(f64, f64)> = s
                .flags
                .iter()
                .zip(s.t.iter().zip(&s.u[a]))
                .filter(|(f, _)| *f & actuation_flags::VETO != 0)
                .map(|(_, (&t, &u))| (t, u))
                .collect();
            if !veto.is_empty() {
                // At most some 400 dots: a long veto is a band, not dots.
                let step = veto.len().div_ceil(400);
                let (t, u): (Vec<f64>, Vec<f64>) = veto.into_iter().step_by(step).unzip();
                l.push(line(
                    Some(format!("{} veto (fallback)", s.label)),
                    &t,
                    &u,
                    Style::dots(color(i)),
                ));
            }
        }
        let mut p = panel(name, &format!("{name} (m/s²)"), l);
        if scene.u_max[a] > 0.0 {
            for (k, y) in [scene.u_max[a], -scene.u_max[a]].into_iter().enumerate() {
                p.hlines.push(HLine {
                    label: (k == 0).then(|| "±u max".into()),
                    y,
                    style: Style::dashed(RGBColor(120, 120, 120)),
                });
            }
        }
        p
    };
    draw(
        out,
        title,
        series,
        vec![vec![axis(0, "ux")], vec![axis(1, "uy")]],
        canvas,
    )
}

/// Estimation errors of the observer per coordinate: position q̂ − q
/// (top) and velocity, q̂̇ minus the measured q's difference quotient
/// (q_k − q_{k−1})/dt (bottom, Fig. 4.13). An axis spans at least 1 µm
/// (1 µm/s), so an exact estimate draws flat.
pub fn estimation_error(
    out: &Path,
    title: &str,
    series: &[Series],
    _scene: &Scene,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let names = ["x1", "y1", "x0", "y0"];
    let pos = |i: usize| {
        let l = lines(series, move |s| (&s.t, &s.q_err[i]));
        Panel {
            min_span: 1e-6,
            ..panel(&format!("{}: estimate − measured", names[i]), "m", l)
        }
    };
    let vel = |i: usize| {
        let l = lines(series, move |s| (&s.t, &s.dq_err[i]));
        Panel {
            min_span: 1e-6,
            ..panel(&format!("d{}/dt: estimate − Δq/Δt", names[i]), "m/s", l)
        }
    };
    let mut rows = vec![(0..4).map(pos).collect::<Vec<_>>()];
    if series.iter().any(|s| !s.dq_err[0].is_empty()) {
        rows.push((0..4).map(vel).collect());
    }
    draw(out, title, series, rows, canvas)
}

type FigureFn = fn(&Path, &str, &[Series], &Scene, &Canvas) -> Result<Vec<PathBuf>, PlotError>;

/// Every figure of [`FIGURES`] that some series has data for, in `dir`
/// (created), on `canvas`; returns the files written.
pub fn all_figures(
    series: &[Series],
    scene: &Scene,
    dir: &Path,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let any = |f: fn(&Series) -> bool| series.iter().any(f);
    let figs: [(FigureFn, bool); 6] = [
        (path, any(|s| !s.q[X0].is_empty())),
        (position, any(|s| !s.q[X0].is_empty())),
        (velocity, any(|s| !s.dq[X0].is_empty())),
        (sloshing_height, any(|s| !s.eta.is_empty())),
        (control_input, any(|s| !s.u[0].is_empty())),
        (estimation_error, any(|s| !s.q_err[0].is_empty())),
    ];
    write_set(series, scene, dir, canvas, FIGURES.iter().zip(figs))
}

/// The open-loop comparison of Section 4.1, several methods overlaid:
/// position, velocity, acceleration and sloshing height (Fig. 4.1-4.4).
pub fn open_loop_figures(
    series: &[Series],
    scene: &Scene,
    dir: &Path,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let any = |f: fn(&Series) -> bool| series.iter().any(f);
    let figs: [(FigureFn, bool); 4] = [
        (position, any(|s| !s.q[X0].is_empty())),
        (velocity, any(|s| !s.dq[X0].is_empty())),
        (control_input, any(|s| !s.u[0].is_empty())),
        (sloshing_height, any(|s| !s.eta.is_empty())),
    ];
    let names = [
        ("fig4_1_position", "Position of container"),
        ("fig4_2_velocity", "Velocity of container"),
        ("fig4_3_acceleration", "Acceleration of container"),
        (
            "fig4_4_sloshing_height",
            "Sloshing height in open-loop control",
        ),
    ];
    write_set(series, scene, dir, canvas, names.iter().zip(figs))
}

fn write_set<'a>(
    series: &[Series],
    scene: &Scene,
    dir: &Path,
    canvas: &Canvas,
    figs: impl Iterator<Item = (&'a (&'a str, &'a str), (FigureFn, bool))>,
) -> Result<Vec<PathBuf>, PlotError> {
    series.iter().try_for_each(Series::check)?;
    slosh_outfile::prepare_dir(dir).map_err(|e| PlotError::write(dir, e.reason))?;
    let mut written = Vec::new();
    for ((name, title), (f, has_data)) in figs {
        if has_data {
            written.extend(f(&dir.join(name), title, series, scene, canvas)?);
        }
    }
    Ok(written)
}
