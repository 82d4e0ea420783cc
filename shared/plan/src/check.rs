//! Dense checks of a planned reference against the limits: what every planner
//! reports (`max_eta_planned`, `min_clearance`) and what the tests assert.

use slosh_model::Reference;
use slosh_scenario::{Obstacle, Point};

/// Peaks of a reference sampled densely over [0, t_f].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Peaks {
    /// max η̄ planned (m).
    pub eta: f64,
    /// max |u_x|, |u_y| (m/s²).
    pub u: [f64; 2],
    /// max |ẋ0|, |ẏ0| (m/s).
    pub v: [f64; 2],
    /// Smallest clearance to an inflated obstacle (m), +∞ without obstacles.
    pub clearance: f64,
}

/// Sample `r` every `dt` seconds on [0, t_f] (both ends included) and at
/// the instants just before each `extra` time, and take the peaks.
pub fn peaks(r: &impl Reference, dt: f64, obstacles: &[Obstacle], inflate: f64) -> Peaks {
    peaks_between(r, 0.0, r.duration(), dt, obstacles, inflate)
}

/// [`peaks`] on [t_begin, t_end] (a replan: from its switch time on).
pub fn peaks_between(
    r: &impl Reference,
    t_begin: f64,
    t_end: f64,
    dt: f64,
    obstacles: &[Obstacle],
    inflate: f64,
) -> Peaks {
    let tf = t_end - t_begin;
    let n = ((tf / dt).ceil() as usize).max(1);
    let mut p = Peaks {
        clearance: f64::INFINITY,
        ..Default::default()
    };
    for i in 0..=n {
        let t = t_begin + (i as f64 * dt).min(tf);
        let rp = r.at(t);
        p.eta = p.eta.max(rp.eta);
        for a in 0..2 {
            p.u[a] = p.u[a].max(rp.u[a].abs());
            p.v[a] = p.v[a].max(rp.dq[2 + a].abs());
        }
        let pt = Point {
            x: rp.q[2],
            y: rp.q[3],
        };
        for o in obstacles {
            p.clearance = p.clearance.min(o.clearance(pt, inflate));
        }
    }
    p
}

/// Smallest margin (m) by which the container, radius `radius`, stays inside
/// `w` over [t_begin, t_end], sampled every `dt`; negative: it leaves.
pub fn workspace_margin(
    r: &impl Reference,
    t_begin: f64,
    t_end: f64,
    dt: f64,
    w: &slosh_scenario::Workspace,
    radius: f64,
) -> f64 {
    let n = (((t_end - t_begin) / dt).ceil() as usize).max(1);
    (0..=n)
        .map(|i| {
            let q = r.at((t_begin + i as f64 * dt).min(t_end)).q;
            w.margin(Point { x: q[2], y: q[3] }, radius)
        })
        .fold(f64::INFINITY, f64::min)
}
