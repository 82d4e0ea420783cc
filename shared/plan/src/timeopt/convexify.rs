//! Sequential convexification: the first path around the obstacles, the
//! first guess for T, and the separating half-planes of an iterate.

use super::*;

impl Solver<'_> {
    pub(super) fn planes_for(&self, pos: &[P2]) -> Vec<Vec<HalfPlane>> {
        if self.p.obstacles.is_empty() {
            return Vec::new();
        }
        pos.windows(2)
            .map(|w| {
                self.p
                    .obstacles
                    .iter()
                    .map(|o| o.separating(w[0], w[1]))
                    .collect()
            })
            .collect()
    }

    pub(super) fn initial_path(&self) -> Result<Vec<P2>, PlanError> {
        let p = self.p;
        let obs = &p.obstacles;
        if let Some(&from) = p.guess_prefix.last() {
            let extra = 0.05f64.max(0.02 * obs.iter().map(|o| o.rho).fold(0.0, f64::max));
            let tail = if obs.is_empty() {
                vec![from, p.goal]
            } else {
                geometry::visibility_path(from, p.goal, obs, extra, p.workspace).ok_or_else(
                    || {
                        PlanError::GoalUnreachable(
                            "no collision-free path around the obstacles".into(),
                        )
                    },
                )?
            };
            let mut path = vec![p.start];
            path.extend(p.guess_prefix.iter().copied().filter(|q| *q != p.start));
            path.extend(tail.into_iter().skip(1));
            return Ok(path);
        }
        let poly = match p.via {
            Some(v)
                if obs.is_empty()
                    || [[p.start, v], [v, p.goal]].iter().all(|s| {
                        obs.iter().all(|o| {
                            let (a, c) = o.closest_to_segment(s[0], s[1]);
                            (a[0] - c[0]).hypot(a[1] - c[1]) > o.rho
                        })
                    }) =>
            {
                vec![p.start, v, p.goal]
            }
            _ if obs.is_empty() => vec![p.start, p.goal],
            _ => {
                let extra = 0.05f64.max(0.02 * obs.iter().map(|o| o.rho).fold(0.0, f64::max));
                geometry::visibility_path(p.start, p.goal, obs, extra, p.workspace).ok_or_else(
                    || {
                        PlanError::GoalUnreachable(
                            "no collision-free path around the obstacles".into(),
                        )
                    },
                )?
            }
        };
        Ok(poly)
    }

    /// A first guess for T: bang-bang at the binding acceleration over a
    /// path of length `len`, plus a sloshing period.
    pub(super) fn first_t_guess(&self, len: f64) -> f64 {
        let m = self.p.model;
        // The decision axes' limits (on a line, those along it).
        let (u, v) = (&self.u_lim[..self.na], &self.v_lim[..self.na]);
        let a_eff =
            (m.omega1 * m.omega1 * self.vb).min(u.iter().copied().fold(f64::INFINITY, f64::min));
        let vmin = v.iter().copied().fold(f64::INFINITY, f64::min);
        let t_move = if (len * a_eff).sqrt() <= vmin {
            2.0 * (len / a_eff).sqrt()
        } else {
            len / vmin + vmin / a_eff
        };
        t_move + 2.0 * std::f64::consts::PI / m.omega1
    }

    /// The N + 1 first-guess nodes for a replan over `t_guess`: on the
    /// momentum prefix by time, then evenly along the rest of `poly`.
    pub(super) fn timed_guess(&self, poly: &[P2], t_guess: f64) -> Vec<P2> {
        let pre = &self.p.guess_prefix;
        let dt = self.p.guess_prefix_dt;
        let pre_dur = dt * (pre.len() - 1) as f64;
        // `poly` is the prefix (which starts at `start`), then the tail.
        let tail = &poly[(pre.len() - 1).min(poly.len() - 1)..];
        let rest = (t_guess - pre_dur).max(1e-9);
        let n = self.n;
        let on_tail = geometry::resample(tail, n);
        (0..=n)
            .map(|k| {
                let t = t_guess * k as f64 / n as f64;
                if t <= pre_dur {
                    let f = t / dt;
                    let i = (f.floor() as usize).min(pre.len() - 1);
                    let j = (i + 1).min(pre.len() - 1);
                    let w = f - i as f64;
                    [
                        pre[i][0] + w * (pre[j][0] - pre[i][0]),
                        pre[i][1] + w * (pre[j][1] - pre[i][1]),
                    ]
                } else {
                    let f = ((t - pre_dur) / rest).clamp(0.0, 1.0);
                    on_tail[((f * n as f64).round() as usize).min(n)]
                }
            })
            .collect()
    }
}
