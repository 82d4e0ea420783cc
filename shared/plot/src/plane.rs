//! The container's path in the plane among the scene's obstacles.

use std::path::{Path, PathBuf};

use plotters::style::{Color, RGBColor, BLACK};
use slosh_scenario::Obstacle;

use crate::chart::{color, Line, Panel, Shape, Style};
use crate::curves::{line, lines, panel, references};
use crate::figures::draw;
use crate::files::Canvas;
use crate::series::{Series, X0, Y0};
use crate::{PlotError, Scene};

/// The container's path in the plane with the reference path, obstacles
/// (filled) and the obstacles grown by R + margin (dashed), the workspace,
/// start, via and goal (Fig. 4.6, 4.14); with several series, each one's
/// distance to its reference path over time below it.
pub fn path(
    out: &Path,
    title: &str,
    series: &[Series],
    scene: &Scene,
    canvas: &Canvas,
) -> Result<Vec<PathBuf>, PlotError> {
    let grey = RGBColor(150, 150, 150);
    let mut shapes = Vec::new();
    if let Some(w) = scene.workspace {
        shapes.push(Shape {
            label: Some("workspace".into()),
            pts: rect(w.x_min, w.x_max, w.y_min, w.y_max),
            fill: None,
            edge: Some(Style::dashed(grey)),
        });
    }
    for (k, o) in scene.obstacles.iter().enumerate() {
        shapes.push(Shape {
            label: (k == 0).then(|| "obstacle".into()),
            pts: outline(o, 0.0),
            fill: Some(grey.mix(0.6)),
            edge: None,
        });
        if scene.inflate > 0.0 {
            shapes.push(Shape {
                label: (k == 0).then(|| format!("grown by R + margin ({} m)", scene.inflate)),
                pts: outline(o, scene.inflate),
                fill: None,
                edge: Some(Style::dashed(RGBColor(90, 90, 90))),
            });
        }
    }
    let mut l = references(series, |s| (&s.q_ref[0], &s.q_ref[1]));
    l.extend(lines(series, |s| (&s.q[X0], &s.q[Y0])));
    let marks: Vec<[f64; 2]> = [scene.start, scene.via, scene.goal]
        .into_iter()
        .flatten()
        .collect();
    if !marks.is_empty() {
        let (x, y): (Vec<f64>, Vec<f64>) = marks.iter().map(|p| (p[0], p[1])).unzip();
        l.push(line(
            Some("start, via, goal".into()),
            &x,
            &y,
            Style::dots(BLACK),
        ));
    }
    let p = Panel {
        x_desc: "x0 (m)".into(),
        y_desc: "y0 (m)".into(),
        lines: l,
        shapes,
        equal_aspect: true,
        ..Panel::default()
    };
    let mut rows = vec![vec![p]];
    // Several controllers' paths lie within millimetres of each other:
    // their distance to the reference tells them apart.
    let apart: Vec<Line> = series
        .iter()
        .enumerate()
        .filter_map(|(i, s)| {
            let [ex, ey] = s.tracking_error();
            let d: Vec<f64> = ex.iter().zip(&ey).map(|(x, y)| x.hypot(*y) * 1e3).collect();
            (!d.is_empty()).then(|| line(Some(s.label.clone()), &s.t, &d, Style::solid(color(i))))
        })
        .collect();
    if apart.len() > 1 {
        rows.push(vec![panel(
            "distance to the reference path",
            "|q0 − q0,ref| (mm)",
            apart,
        )]);
    }
    draw(out, title, series, rows, canvas)
}

fn rect(x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<(f64, f64)> {
    vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
}

/// The boundary of an obstacle grown by `r` (a rectangle grows round corners).
fn outline(o: &Obstacle, r: f64) -> Vec<(f64, f64)> {
    let arc = |c: (f64, f64), rad: f64, from: f64, n: usize| {
        (0..=n).map(move |k| {
            let a = from + std::f64::consts::FRAC_PI_2 * k as f64 / n as f64;
            (c.0 + rad * a.cos(), c.1 + rad * a.sin())
        })
    };
    match *o {
        Obstacle::Circle { cx, cy, r: r0 } => (0..72)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 72.0;
                (cx + (r0 + r) * a.cos(), cy + (r0 + r) * a.sin())
            })
            .collect(),
        Obstacle::Rect {
            x_min,
            x_max,
            y_min,
            y_max,
        } if r > 0.0 => {
            use std::f64::consts::{FRAC_PI_2, PI};
            let mut v: Vec<(f64, f64)> = arc((x_max, y_min), r, -FRAC_PI_2, 8).collect();
            v.extend(arc((x_max, y_max), r, 0.0, 8));
            v.extend(arc((x_min, y_max), r, FRAC_PI_2, 8));
            v.extend(arc((x_min, y_min), r, PI, 8));
            v
        }
        Obstacle::Rect {
            x_min,
            x_max,
            y_min,
            y_max,
        } => rect(x_min, x_max, y_min, y_max),
    }
}
