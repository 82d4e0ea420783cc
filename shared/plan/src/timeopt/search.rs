//! The T search: exchange and convexification rounds at each T, the
//! safeguarded secant on log ρ against log T, and what a failure means.

use super::*;

/// Longest segment, in sloshing periods, the hint asks for. Failures were
/// seen from about 1.1 (R = 0.1 m) or 1.3 (R = 0.05 m) periods a segment on;
/// half a period plans both.
const HINT_PERIODS_PER_SEGMENT: f64 = 0.5;

/// A failed search whose segments are long against the sloshing period
/// (from at least `t_least` s over `n`) is a planner.segments problem: the
/// nodes cannot follow the liquid, and the T search runs away (a 300 m move
/// at 200 segments: clarabel fails at T = 427 s).
pub(super) fn too_few_segments(e: PlanError, t_least: f64, n: usize, period: f64) -> PlanError {
    let per_segment = t_least / n as f64;
    let solver_failed = matches!(e, PlanError::Solver(_) | PlanError::LimitsContradictory(_));
    if !solver_failed || per_segment <= HINT_PERIODS_PER_SEGMENT * period {
        return e;
    }
    let wanted = (t_least / (HINT_PERIODS_PER_SEGMENT * period) / 50.0).ceil() * 50.0;
    PlanError::Invalid {
        field: "planner.segments",
        reason: format!(
            "{n} are too few for this move of about {t_least:.0} s: {per_segment:.2} s a segment against a sloshing period of {period:.2} s; raise it to about {wanted:.0} (the search failed: {e})"
        ),
    }
}

/// The move takes at least `t` s, more than a run's `longest`.
pub(crate) fn too_long(t: f64, longest: f64) -> PlanError {
    PlanError::Invalid {
        field: "limits",
        reason: format!(
            "this move takes at least {t:.0} s at limits.u_max and limits.v_max, more than the {longest:.0} s a run can carry"
        ),
    }
}

impl Solver<'_> {
    pub(super) fn run(
        self,
        fixed_t: Option<f64>,
        warm: Option<&WarmStart>,
    ) -> Result<ToSolution, PlanError> {
        let poly = self.initial_path()?;
        let len = geometry::length(&poly);
        let t_least = fixed_t.unwrap_or_else(|| self.first_t_guess(len));
        // A run carries at most this long a move; searching past it took
        // 10-20 s for a plan no run could use (v_max = 0.012 m/s: 938 s).
        let longest = slosh_scenario::bound::DURATION_S;
        if fixed_t.is_none() && t_least > longest {
            return Err(too_long(t_least, longest));
        }
        let (n, period) = (self.n, 2.0 * std::f64::consts::PI / self.p.model.omega1);
        self.search(poly, len, fixed_t, warm)
            .map_err(|e| too_few_segments(e, t_least, n, period))
    }

    pub(super) fn search(
        mut self,
        poly: Vec<P2>,
        len: f64,
        fixed_t: Option<f64>,
        warm: Option<&WarmStart>,
    ) -> Result<ToSolution, PlanError> {
        let warm = warm.filter(|w| w.positions.len() == self.n + 1);
        let mut planes = match warm {
            Some(w) => self.planes_for(&w.positions),
            None if !self.p.guess_prefix.is_empty() && self.p.guess_prefix_dt > 0.0 => {
                let t_guess = self.first_t_guess(len);
                self.planes_for(&self.timed_guess(&poly, t_guess))
            }
            None => self.planes_for(&geometry::resample(&poly, self.n)),
        };
        let mut pts = warm.map_or_else(Points::default, |w| w.pts.clone());
        let m = self.p.model;
        let margin = self.p.options.rho_margin;
        let target_hi = 1.0 - margin;
        let target_lo = 1.0 - 10.0 * margin;
        let mut t_cur = fixed_t.unwrap_or_else(|| self.first_t_guess(len));
        let mut t_lower = 0.0f64;
        let mut last: Option<NodeSol> = None;
        let mut scp_iters = 0;
        let mut prev_t = f64::INFINITY;
        let mut slope = warm.map_or(-2.0, |w| w.slope);
        if let (Some(w), None) = (warm, fixed_t) {
            t_cur = w.t;
        }
        // While the path still moves a lot, solve each convexification only
        // roughly (T within ~0.1 %, no exchange): the half-planes change anyway.
        let max_it = self.p.options.max_scp_iters.max(1);
        let mut loose = !planes.is_empty() && warm.is_none();
        for it in 0..max_it {
            scp_iters = it + 1;
            if it + 1 == max_it {
                loose = false;
            }
            let lo_now = if loose { 1.0 - 3e-3 } else { target_lo };
            // Exchange rounds at these half-planes.
            let mut sol;
            let mut rounds = 0;
            loop {
                sol = match fixed_t {
                    Some(t) => self.build_and_solve(t, &pts, &planes)?,
                    None if loose => {
                        // One solve per convexification while the path moves:
                        // its shape is what the next half-planes need, and
                        // the secant step in log-log sets the next T.
                        let s = self.build_and_solve(t_cur, &pts, &planes)?;
                        let aim = (lo_now * target_hi).sqrt();
                        t_cur = secant_t(t_cur, s.t, aim, slope).clamp(0.25 * t_cur, 4.0 * t_cur);
                        s
                    }
                    None => {
                        let exchange = !loose && self.p.options.between_nodes;
                        let (t, s, lo, sl) = self.search_t(
                            t_cur, slope, lo_now, target_hi, &mut pts, &planes, exchange,
                        )?;
                        t_cur = t;
                        // A lower bracket stays one when constraints are added.
                        t_lower = if lo < t { t_lower.max(lo) } else { t_lower };
                        slope = sl;
                        s
                    }
                };
                rounds += 1;
                if loose
                    || !self.p.options.between_nodes
                    || rounds > self.p.options.max_exchange_rounds
                {
                    break;
                }
                // Interior excess below 0.9 of the margin on ρ still leaves every
                // limit strictly met: ρ (1 + tol) ≤ (1 − m)(1 + 0.9 m) < 1.
                let v = self.violations(&sol, 0.9 * margin);
                {
                    tracing::debug!(
                        "exchange: {} u, {} velocity, {} eta points violate",
                        v.u.len(),
                        v.vel.len(),
                        v.eta.len()
                    );
                }
                if v.len() == 0 {
                    break;
                }
                // Add every extremum above a quarter of the margin, not only
                // those that violate: the next round then finds fewer.
                let v = self.violations(&sol, 0.25 * margin).without(&pts);
                pts.add(v);
            }
            let pos = sol.positions(&m);
            let moved = last.as_ref().map_or(f64::INFINITY, |l| {
                l.positions(&m)
                    .iter()
                    .zip(&pos)
                    .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
                    .fold(0.0, f64::max)
            });
            let obj = if fixed_t.is_some() { sol.t } else { t_cur };
            {
                tracing::debug!(
                    "scp {it}: T = {t_cur:.6} rho = {:.8} moved = {moved:.2e} pts = {} solves = {}",
                    sol.t,
                    pts.len(),
                    self.solves
                );
            }
            last = Some(sol);
            let was_loose = loose;
            if moved < 2e-2 {
                loose = false;
            }
            // Converged when the objective stays: every iterate keeps out of
            // the obstacles (it meets its own half-planes), and once T is
            // optimal the path can wander among equally fast ones for many
            // more solves (a wall across a replan's path: 11 solves of
            // moves of 0.01-4 mm at the same T).
            if planes.is_empty() || (!was_loose && (prev_t - obj).abs() <= 1e-7 * obj.abs()) {
                break;
            }
            // A loose iterate's T is the secant's guess, not a converged
            // objective: convergence needs two non-loose iterates agreeing.
            prev_t = if was_loose { f64::INFINITY } else { obj };
            planes = self.planes_for(&pos);
            // New half-planes: earlier brackets do not carry over.
            t_lower = 0.0;
        }
        let mut sol = last.ok_or_else(|| PlanError::Solver("no iterate".into()))?;
        let t_f = fixed_t.unwrap_or(t_cur);
        if fixed_t.is_none() && self.p.options.certify && t_f - t_lower > 1e-4 {
            // Certify: just below t_f no trajectory meets the limits.
            let tc = t_f - 5e-5;
            let below = self.build_and_solve(tc, &pts, &planes)?;
            if below.t > 1.0 {
                t_lower = tc;
            }
        }
        // The boundary conditions hold to solver precision: store them exactly.
        for a in 0..2 {
            match &self.p.initial {
                Some(i) => {
                    sol.xi[0][a] = i.z[a];
                    let [lo, hi] = i.snap[a];
                    sol.s[0][a] = sol.s[0][a].clamp(lo, hi);
                }
                None => {
                    sol.xi[0][a] = [self.p.start[a], 0.0, 0.0, 0.0];
                    if self.p.options.rest_input {
                        sol.s[0][a] = 0.0;
                    }
                }
            }
            if self.p.options.rest_input {
                sol.s[self.n - 1][a] = 0.0;
            }
        }
        let mut seg: Vec<[FlatDerivs; 2]> = (0..self.n)
            .map(|k| {
                let f = |a: usize| {
                    let x = sol.xi[k][a];
                    [x[0], x[1], x[2], x[3], sol.s[k][a]]
                };
                [f(0), f(1)]
            })
            .collect();
        let breaks: Vec<f64> = (0..=self.n)
            .map(|k| t_f * k as f64 / self.n as f64)
            .collect();
        if let Some(d) = m.line {
            crate::line::onto(&mut seg, self.p.start, d);
        }
        let trajectory = Trajectory::segments(&m, self.p.start, self.p.goal, &breaks, &seg)?;
        let warm = WarmStart {
            positions: sol.positions(&m),
            pts: pts.clone(),
            t: t_f,
            slope,
        };
        Ok(ToSolution {
            warm,
            trajectory,
            t_f,
            rho: sol.t,
            t_lower,
            solves: self.solves,
            build_ms: self.build_ms,
            socp_ms: self.socp_ms,
            scp_iters,
            interior_points: pts.len(),
        })
    }

    /// Smallest T with ρ(T) ≤ hi (aiming into [lo, hi]); returns (T, solution,
    /// largest T seen with ρ > hi, d log ρ / d log T). With `exchange`, a
    /// solve within 0.1 % of ρ = 1 adds its interior extrema to `pts` when
    /// one violates (as the exchange after the search does, but before the
    /// last secant steps): that solve and the feasible ones before it no
    /// longer count as feasible, an infeasible T stays infeasible.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn search_t(
        &mut self,
        t0: f64,
        slope0: f64,
        lo: f64,
        hi: f64,
        pts: &mut Points,
        planes: &[Vec<HalfPlane>],
        exchange: bool,
    ) -> Result<(f64, NodeSol, f64, f64), PlanError> {
        let margin = self.p.options.rho_margin;
        let aim = (lo * hi).sqrt();
        let mut below: Option<(f64, f64, NodeSol)> = None; // feasible: (T, ρ, sol)
        let mut above: Option<(f64, f64)> = None; // infeasible: (T, ρ)
        let mut t = t0;
        let mut slope = slope0;
        let mut prev: Option<(f64, f64)> = None;
        let mut side_count = 0i32;
        for _ in 0..60 {
            let sol = self.build_and_solve(t, pts, planes)?;
            let r = sol.t;
            if !(r.is_finite() && r > 0.0) {
                return Err(PlanError::Solver(format!("epigraph value {r} at T = {t}")));
            }
            let mut grew = false;
            if exchange && r.ln().abs() < 1e-3 && self.violations(&sol, 0.9 * margin).len() > 0 {
                let v = self.violations(&sol, 0.25 * margin).without(pts);
                tracing::debug!("exchange in the search: {} points", v.len());
                grew = v.len() > 0;
                pts.add(v);
                if grew {
                    below = None;
                }
            }
            let mut flat = false;
            if let Some((tp, rp)) = prev {
                let s = (r.ln() - rp.ln()) / (t.ln() - tp.ln());
                if s.is_finite() && s < -0.05 {
                    slope = s.clamp(-8.0, -0.3);
                }
                flat = s.abs() < 0.05;
            }
            prev = Some((t, r));
            if r <= hi && grew {
                // ρ(T) ≥ r with the new points: neither side known; the
                // secant step below re-solves near this T.
            } else if r <= hi {
                if below.as_ref().is_none_or(|b| t < b.0) {
                    below = Some((t, r, sol));
                }
                side_count = if side_count > 0 { side_count + 1 } else { 1 };
            } else {
                if above.is_none_or(|a| t > a.0) {
                    above = Some((t, r));
                }
                side_count = if side_count < 0 { side_count - 1 } else { -1 };
            }
            if let Some((tb, rb, _)) = &below {
                if *rb >= lo {
                    break;
                }
                if let Some((ta, _)) = above {
                    if tb - ta <= 1e-9 * tb {
                        break;
                    }
                }
            }
            // Secant step in log-log towards ρ = aim.
            let mut tn = secant_t(t, r, aim, slope);
            if let (Some((tb, rb, _)), Some((ta, ra))) = (&below, above) {
                // Bracketed: regula falsi in log-log, Illinois-style pull when one side repeats.
                let (la, lb) = (ta.ln(), tb.ln());
                let (fa, fb) = (ra.ln() - aim.ln(), rb.ln() - aim.ln());
                let mut w = fa / (fa - fb);
                if side_count >= 2 {
                    w *= 0.5;
                } else if side_count <= -2 {
                    w = 1.0 - 0.5 * (1.0 - w);
                }
                let w = w.clamp(0.02, 0.98);
                let x = la + w * (lb - la);
                tn = x.exp();
                let _ = rb;
            } else {
                tn = tn.clamp(0.25 * t, 4.0 * t);
                // ρ flat in T (a limit pinned by a replan's start, below
                // `lo`) makes the secant crawl: step at least 2 % until
                // bracketed.
                if flat && r < lo {
                    tn = tn.min(0.98 * t);
                } else if flat && r > hi {
                    tn = tn.max(1.02 * t);
                }
            }
            if tn > 1e5 {
                return Err(PlanError::LimitsContradictory(
                    "no trajectory meets the limits even for T = 1e5 s".into(),
                ));
            }
            t = tn;
        }
        let (tb, _, sol) =
            below.ok_or_else(|| PlanError::Solver("T search did not converge".into()))?;
        Ok((tb, sol, above.map_or(0.0, |a| a.0), slope))
    }
}

/// The T where ρ would be `aim`, from ρ(`t`) = `r` and d log ρ / d log T =
/// `slope` (a secant step in log-log).
pub(super) fn secant_t(t: f64, r: f64, aim: f64, slope: f64) -> f64 {
    t * ((aim.ln() - r.ln()) / slope).exp()
}
