//! Baselines of Section 4.1: the 2-1-2 profile and ZV / ZVD input shapers
//! applied to it, all moving the same distance on a straight line in the
//! same total time.
//!
//! 2-1-2 means the position is piecewise of degree 2 (constant acceleration),
//! 1 (cruise), 2 (constant deceleration): a trapezoidal velocity profile. With
//! a ramp time `t_jerk` > 0 the acceleration itself becomes trapezoidal (the
//! jerk-limited variant).

use slosh_model::Input;

use crate::geometry::P2;
use crate::PlanError;

/// Acceleration piecewise linear in time, with exact velocity and position.
#[derive(Debug, Clone, PartialEq)]
pub struct PwLinAccel {
    /// (t, a) knots; a is linear between them, zero outside.
    knots: Vec<(f64, f64)>,
    /// Velocity and position at each knot.
    vx: Vec<(f64, f64)>,
    /// a jumps allowed: a just after each knot (for rectangular pieces).
    a_right: Vec<f64>,
    slope: Vec<f64>,
}

impl PwLinAccel {
    /// From pieces (t_start, t_end, a_start, a_end), contiguous from 0.
    fn from_pieces(pieces: &[(f64, f64, f64, f64)]) -> Self {
        let mut knots = Vec::new();
        let mut vx = Vec::new();
        let mut a_right = Vec::new();
        let mut slope = Vec::new();
        let (mut v, mut x) = (0.0, 0.0);
        for &(t0, t1, a0, a1) in pieces {
            let dt = t1 - t0;
            if dt <= 0.0 {
                continue;
            }
            let m = (a1 - a0) / dt;
            knots.push((t0, a0));
            vx.push((v, x));
            a_right.push(a0);
            slope.push(m);
            x += v * dt + a0 * dt * dt / 2.0 + m * dt * dt * dt / 6.0;
            v += a0 * dt + m * dt * dt / 2.0;
        }
        if let Some(p) = pieces.last() {
            knots.push((p.1, 0.0));
            vx.push((v, x));
            a_right.push(0.0);
            slope.push(0.0);
        }
        Self {
            knots,
            vx,
            a_right,
            slope,
        }
    }

    /// (position, velocity, acceleration) at t.
    pub fn eval(&self, t: f64) -> [f64; 3] {
        if self.knots.is_empty() || t <= self.knots[0].0 {
            return [0.0; 3];
        }
        let i = self.knots.partition_point(|k| k.0 <= t) - 1;
        let tau = t - self.knots[i].0;
        let (v, x) = self.vx[i];
        let (a, m) = (self.a_right[i], self.slope[i]);
        [
            x + v * tau + a * tau * tau / 2.0 + m * tau * tau * tau / 6.0,
            v + a * tau + m * tau * tau / 2.0,
            a + m * tau,
        ]
    }

    /// Knot times (where the acceleration or its slope changes).
    pub fn breaks(&self) -> Vec<f64> {
        self.knots.iter().map(|k| k.0).collect()
    }

    /// Time of the last knot (end of motion).
    pub fn end(&self) -> f64 {
        self.knots.last().map_or(0.0, |k| k.0)
    }
}

/// A 1D 2-1-2 profile of distance `d` in time `t_f`.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile212 {
    /// Peak acceleration used (m/s²).
    pub a: f64,
    /// Cruise velocity (m/s).
    pub v: f64,
    /// Acceleration phase length (s), ramps included.
    pub t_acc: f64,
    /// Ramp time of the trapezoidal acceleration (s), 0 for rectangular.
    pub t_jerk: f64,
    /// The acceleration law.
    pub accel: PwLinAccel,
}

impl Profile212 {
    /// The 2-1-2 with peak acceleration `a_max` that covers `d` in `t_f`:
    /// v² − a(T − t_j) v + a d = 0 (accelerate to v, cruise, decelerate). When
    /// `a_max` is too small for that, the smallest acceleration that makes it
    /// (no cruise: a = 4d/(T − t_j)², a bang-bang) is used instead.
    pub fn new(d: f64, t_f: f64, a_max: f64, t_jerk: f64) -> Result<Self, PlanError> {
        if !(d > 0.0 && t_f > 0.0 && a_max > 0.0 && t_jerk >= 0.0 && 2.0 * t_jerk < t_f) {
            return Err(PlanError::Invalid {
                field: "baseline",
                reason: format!("2-1-2 needs d, T, a > 0 and 2 t_jerk < T; got d = {d}, T = {t_f}, a = {a_max}, t_jerk = {t_jerk}"),
            });
        }
        let te = t_f - t_jerk;
        let a_min = 4.0 * d / (te * te);
        let a = a_max.max(a_min);
        let disc = (a * te).powi(2) - 4.0 * a * d;
        let v = 0.5 * (a * te - disc.max(0.0).sqrt());
        let t_acc = v / a + t_jerk;
        let pulse = |t0: f64, sgn: f64| -> Vec<(f64, f64, f64, f64)> {
            let s = sgn * a;
            if t_jerk > 0.0 {
                vec![
                    (t0, t0 + t_jerk, 0.0, s),
                    (t0 + t_jerk, t0 + t_acc - t_jerk, s, s),
                    (t0 + t_acc - t_jerk, t0 + t_acc, s, 0.0),
                ]
            } else {
                vec![(t0, t0 + t_acc, s, s)]
            }
        };
        let mut pieces = pulse(0.0, 1.0);
        pieces.push((t_acc, t_f - t_acc, 0.0, 0.0));
        pieces.extend(pulse(t_f - t_acc, -1.0));
        Ok(Self {
            a,
            v,
            t_acc,
            t_jerk,
            accel: PwLinAccel::from_pieces(&pieces),
        })
    }
}

/// An input shaper.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shaper {
    /// Zero vibration: two impulses half a damped period apart.
    Zv,
    /// Zero vibration and derivative: three impulses over one damped period.
    Zvd,
}

/// Impulses (amplitude, time) of a shaper tuned to ω, ζ; amplitudes sum to 1.
pub fn shaper_impulses(s: Shaper, omega: f64, zeta: f64) -> Vec<(f64, f64)> {
    let wd = omega * (1.0 - zeta * zeta).sqrt();
    let half = std::f64::consts::PI / wd;
    let k = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
    match s {
        Shaper::Zv => vec![(1.0 / (1.0 + k), 0.0), (k / (1.0 + k), half)],
        Shaper::Zvd => {
            let d = (1.0 + k) * (1.0 + k);
            vec![(1.0 / d, 0.0), (2.0 * k / d, half), (k * k / d, 2.0 * half)]
        }
    }
}

/// A straight-line baseline reference from `start` to `goal` in `t_f`.
#[derive(Debug, Clone, PartialEq)]
pub struct Baseline {
    /// Unshaped 1D profile.
    pub base: Profile212,
    /// Shaper impulses (amplitude, delay); [(1, 0)] when unshaped.
    pub impulses: Vec<(f64, f64)>,
    /// Start (m).
    pub start: P2,
    /// Unit direction.
    pub dir: P2,
    /// Total time (s).
    pub t_f: f64,
}

impl Baseline {
    /// Peak line acceleration allowed by per-axis bounds along `dir`.
    pub fn line_accel(dir: P2, u_max: [f64; 2]) -> f64 {
        let mut a = f64::INFINITY;
        for i in 0..2 {
            if dir[i].abs() > 1e-12 {
                a = a.min(u_max[i] / dir[i].abs());
            }
        }
        a
    }

    /// The 2-1-2 profile (no shaping).
    pub fn p212(start: P2, goal: P2, t_f: f64, a_max: f64, t_jerk: f64) -> Result<Self, PlanError> {
        Self::shaped(start, goal, t_f, a_max, t_jerk, None, 0.0, 0.0)
    }

    /// A 2-1-2 of length T − (shaper duration) convolved with the shaper, so
    /// that the shaped motion ends at T.
    #[allow(clippy::too_many_arguments)]
    pub fn shaped(
        start: P2,
        goal: P2,
        t_f: f64,
        a_max: f64,
        t_jerk: f64,
        shaper: Option<Shaper>,
        omega: f64,
        zeta: f64,
    ) -> Result<Self, PlanError> {
        let dx = [goal[0] - start[0], goal[1] - start[1]];
        let d = dx[0].hypot(dx[1]);
        if d.is_nan() || d <= 0.0 {
            return Err(PlanError::Invalid {
                field: "goal",
                reason: "equals start".into(),
            });
        }
        let impulses = match shaper {
            Some(s) => shaper_impulses(s, omega, zeta),
            None => vec![(1.0, 0.0)],
        };
        let dur = impulses.last().map_or(0.0, |i| i.1);
        if dur >= t_f {
            return Err(PlanError::Invalid {
                field: "planner.t_f",
                reason: format!("shorter than the shaper ({dur:.3} s)"),
            });
        }
        Ok(Self {
            base: Profile212::new(d, t_f - dur, a_max, t_jerk)?,
            impulses,
            start,
            dir: [dx[0] / d, dx[1] / d],
            t_f,
        })
    }

    /// Along-line (position, velocity, acceleration).
    pub fn line(&self, t: f64) -> [f64; 3] {
        let mut o = [0.0; 3];
        let end = self.base.accel.end();
        let d_end = self.base.accel.eval(end)[0];
        for &(amp, dt) in &self.impulses {
            let tt = t - dt;
            let e = if tt >= end {
                [d_end, 0.0, 0.0]
            } else {
                self.base.accel.eval(tt)
            };
            for i in 0..3 {
                o[i] += amp * e[i];
            }
        }
        o
    }

    /// Container acceleration (the plant input) at t.
    pub fn u(&self, t: f64) -> Input {
        let a = self.line(t)[2];
        Input::new(a * self.dir[0], a * self.dir[1])
    }

    /// Container position at t.
    pub fn position(&self, t: f64) -> P2 {
        let s = self.line(t)[0];
        [
            self.start[0] + s * self.dir[0],
            self.start[1] + s * self.dir[1],
        ]
    }

    /// Times where u or its slope jumps (integrate piecewise across them).
    pub fn breaks(&self) -> Vec<f64> {
        let mut b: Vec<f64> = self
            .impulses
            .iter()
            .flat_map(|&(_, dt)| self.base.accel.breaks().into_iter().map(move |t| t + dt))
            .collect();
        b.sort_by(f64::total_cmp);
        b.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        b
    }
}
