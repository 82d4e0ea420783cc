//! Which solver answers a cycle's problem, and the fallbacks. Four solvers,
//! the same answer, tried in turn:
//!
//! * **cone-free** (first, [`crate::boxqp`]): the problem without its η̄
//!   cones (box + Lyapunov row) by a warm-started active-set method on the
//!   constant Hessian; if its optimum satisfies every cone it is the optimum
//!   of (3.29) itself (the cones only remove points, and σ = 0 is then
//!   optimal) and is taken, a few µs per cycle;
//! * **Newton on the binding set** (when a cone would be violated,
//!   [`crate::conenewton`]): the bounds, row and cones that bound last
//!   cycle held as equalities, Newton on the KKT conditions, corrected a
//!   few times by releasing a wrong-signed multiplier or adding a violated
//!   constraint; taken only when its KKT point is the whole problem's (and
//!   σ = 0 optimal). It answers ~93 % of sec44's conic cycles in ~15 µs;
//! * **conic** (when Newton does not answer, [`crate::coneqp`]): a dense
//!   interior-point method on box, row, slack and the cones that bind (those
//!   that bound last cycle and the most violated one; a cone the answer
//!   violates is added and the problem solved again). A cone it leaves out
//!   is inactive at its answer, so that answer is the optimum of (3.29);
//! * **clarabel** (the reference, and the fallback when neither answers,
//!   [`super::clarabel_qp`]). tests/lmpc_solvers.rs checks the four agree.
//!
//! When clarabel gives no answer either, the caller applies the saturated
//! SMC command. Every solver reads the problem's named pieces
//! ([`super::problem::Problem`]); none reads another's data.

use slosh_model::Input;

use super::clarabel_qp::ClarabelQp;
use super::problem::{Problem, SLACK_PENALTY};
use super::LmpcSolver;
use crate::boxqp::BoxRowQp;
use crate::conenewton::{ConeNewton, Data, Hold, MAX_HELD};
use crate::coneqp::ConeQp;
use crate::soc;
use crate::ControlError;

/// A cone not held by the conic solver counts as violated above this
/// fraction of r_max.
const CONE_TOL: f64 = 1e-9;

/// A held cone the conic solution is closer to than this fraction of r_max
/// is taken as binding: the next cycle holds it from the start.
const BOUND_MARGIN: f64 = 1e-3;

/// Interior-point iterations before the cycle goes to clarabel.
const CONIC_MAX_ITER: u32 = 30;

/// Newton steps on one binding set, and changes of the set, before the
/// interior point runs.
const NEWTON_MAX_ITER: u32 = 12;
const NEWTON_MAX_CHANGES: u32 = 3;

/// Which bound each variable of `x` sits on, within `rel` of the box's width.
fn set_holds(hold: &mut [Hold], x: &[f64], lo: &[f64], hi: &[f64], rel: f64) {
    for (i, h) in hold.iter_mut().enumerate() {
        let tol = rel * (hi[i] - lo[i]).abs().max(1e-9);
        *h = if x[i] >= hi[i] - tol {
            Hold::Hi
        } else if x[i] <= lo[i] + tol {
            Hold::Lo
        } else {
            Hold::Free
        };
    }
}

/// What the cone-free fast path found.
enum Fast {
    Solved,
    ConesViolated,
    NoAnswer,
}

/// P over (ũ, σ): σ has no quadratic cost.
fn with_slack(p: &[f64], nu: usize) -> Vec<f64> {
    let mut out = vec![0.0; (nu + 1) * (nu + 1)];
    for i in 0..nu {
        out[i * (nu + 1)..i * (nu + 1) + nu].copy_from_slice(&p[i * nu..(i + 1) * nu]);
    }
    out
}

/// The four solvers, their warm starts and what they answered.
pub(super) struct Cascade {
    /// The cone-free active set.
    fast: BoxRowQp,
    /// The interior-point solver for cycles whose η̄ cones bind, and which
    /// cones it holds (a cone the cone-free optimum meets is left out until
    /// a solution violates it).
    conic: ConeQp,
    cone_on: Vec<bool>,
    /// The cones the last conic solution touched (the next cycle's first
    /// guess of the binding set), and the cone the fast path violated most.
    cone_bound: Vec<bool>,
    worst_cone: usize,
    /// Newton on the last binding set (tried before the interior point),
    /// the bounds and row it holds, and its index lists (workspace).
    newton: ConeNewton,
    hold: Vec<Hold>,
    hold_row: bool,
    held: Vec<usize>,
    others: Vec<usize>,
    clarabel: ClarabelQp,
    pub fast_solves: u64,
    pub cone_solves: u64,
    pub newton_solves: u64,
    pub slack_cycles: u64,
    pub iterations: u64,
    /// The last solution: ũ₀..ũ_{N−1}, σ, the objective and the largest
    /// constraint violation.
    pub last: (Vec<f64>, f64, f64),
    /// The last Newton answer's dual price (0 after any other path).
    pub last_price: f64,
}

impl Cascade {
    pub(super) fn new(pb: &Problem) -> Result<Self, ControlError> {
        let (n, nu) = (pb.n, 2 * pb.n);
        Ok(Self {
            fast: BoxRowQp::new(nu, &pb.p),
            conic: ConeQp::new(nu + 1, &with_slack(&pb.p, nu), 2 * nu + 2, n),
            cone_on: vec![false; n],
            cone_bound: vec![false; n],
            worst_cone: 0,
            newton: ConeNewton::new(nu, &pb.p),
            hold: vec![Hold::Free; nu],
            hold_row: false,
            held: Vec::with_capacity(n),
            others: Vec::with_capacity(n),
            clarabel: ClarabelQp::new(pb)?,
            fast_solves: 0,
            cone_solves: 0,
            newton_solves: 0,
            slack_cycles: 0,
            iterations: 0,
            last: (vec![0.0; nu + 1], 0.0, 0.0),
            last_price: 0.0,
        })
    }

    /// The fast path's multiplier of the Lyapunov row.
    pub(super) fn row_multiplier(&self) -> f64 {
        self.fast.mu
    }

    /// The command u_r + ũ₀ of the first solver that answers (only
    /// clarabel's with `LmpcSolver::Clarabel`); None if none does.
    pub(super) fn solve(&mut self, pb: &Problem, solver: LmpcSolver, ur: Input) -> Option<Input> {
        self.last_price = 0.0;
        if solver != LmpcSolver::Clarabel {
            match self.solve_fast(pb) {
                Fast::Solved => {
                    self.fast_solves += 1;
                    self.iterations += self.fast.iterations as u64;
                    return Some(Input::new(ur.x + self.fast.x[0], ur.y + self.fast.x[1]));
                }
                Fast::ConesViolated if self.solve_conic(pb, solver == LmpcSolver::Fast) => {
                    self.cone_solves += 1;
                    return Some(Input::new(ur.x + self.last.0[0], ur.y + self.last.0[1]));
                }
                _ => {}
            }
        }
        self.solve_clarabel(pb, ur)
    }

    /// The fast path: the optimum without the cones, if it meets them.
    fn solve_fast(&mut self, pb: &Problem) -> Fast {
        let nu = 2 * pb.n;
        let ok = self
            .fast
            .solve(&pb.q[..nu], &pb.lo, &pb.hi, &pb.g, pb.d, 4 * nu as u32 + 8);
        if !ok {
            return Fast::NoAnswer;
        }
        self.cone_on.iter_mut().for_each(|c| *c = false);
        let worst = self.mark_violated_cones(pb, true);
        if self.cone_on.iter().any(|c| *c) {
            return Fast::ConesViolated;
        }
        let obj = self.fast.objective(&pb.q[..nu]);
        // The cones were just evaluated; the box and the row complete it.
        let viol = worst.max(pb.box_row_violation(&self.fast.x));
        self.last.0[..nu].copy_from_slice(&self.fast.x);
        self.last.0[nu] = 0.0;
        self.last.1 = obj;
        self.last.2 = viol.max(0.0);
        Fast::Solved
    }

    /// Marks the cones the solution (the fast path's, or the conic solver's)
    /// violates; returns the largest excess ‖p_j‖ − r_max.
    fn mark_violated_cones(&mut self, pb: &Problem, of_fast: bool) -> f64 {
        if !pb.eta_constraint {
            return f64::NEG_INFINITY;
        }
        let (n, nu) = (pb.n, 2 * pb.n);
        let (x, sigma) = if of_fast {
            (&self.fast.x[..], 0.0)
        } else {
            (&self.conic.x[..nu], pb.r_max * self.conic.x[nu].max(0.0))
        };
        let mut worst = f64::NEG_INFINITY;
        for j in 0..n {
            let p = pb.cone_point(j, x);
            let excess = (p[0] * p[0] + p[1] * p[1]).sqrt() - pb.r_max - sigma;
            // The conic solver's answer may touch a cone it holds from
            // inside by its tolerance; one it does not hold must be met.
            if excess > CONE_TOL * pb.r_max {
                self.cone_on[j] = true;
            }
            if excess > worst {
                worst = excess;
                self.worst_cone = j;
            }
        }
        worst
    }

    /// The binding cones' problem by the structured interior-point solver:
    /// box, Lyapunov row, σ ≥ 0 and the cones marked (with the slack, as in
    /// clarabel's problem), re-solved with every cone the answer violates
    /// added, until it meets them all.
    fn solve_conic(&mut self, pb: &Problem, interior_point: bool) -> bool {
        if self.solve_newton(pb) {
            self.newton_solves += 1;
            return true;
        }
        let ok = interior_point && self.solve_ipm_conic(pb);
        if ok {
            // The next cycle's guess: what this answer holds (an interior
            // point is near its bounds only to its tolerance).
            set_holds(&mut self.hold, &self.conic.x, &pb.lo, &pb.hi, 1e-6);
            let x = &self.conic.x;
            let r = pb.g[0] * x[0] + pb.g[1] * x[1] - pb.d;
            self.hold_row = r >= -1e-6 * (1.0 + pb.d.abs());
        }
        ok
    }

    /// Newton on the binding set the last conic cycle found (or, after
    /// cone-free cycles, the fast path's bounds and its most violated
    /// cone); true if its answer is the whole problem's optimum.
    fn solve_newton(&mut self, pb: &Problem) -> bool {
        let (n, nu) = (pb.n, 2 * pb.n);
        if !self.cone_bound.iter().any(|c| *c) {
            self.cone_bound[self.worst_cone] = true;
            // The active set puts its variables exactly on their bounds.
            set_holds(&mut self.hold, &self.fast.x, &pb.lo, &pb.hi, 0.0);
            self.hold_row = self.fast.mu > 0.0;
        }
        self.held.clear();
        self.others.clear();
        for j in 0..n {
            if self.cone_bound[j] {
                self.held.push(j);
            } else {
                self.others.push(j);
            }
        }
        if self.held.len() > MAX_HELD {
            return false;
        }
        let data = Data {
            q: &pb.q[..nu],
            lo: &pb.lo,
            hi: &pb.hi,
            g: [pb.g[0], pb.g[1]],
            d: pb.d,
            gp: &pb.gp,
            b: &pb.cone_b,
            r: pb.r_max,
        };
        let ok = self.newton.solve_active_set(
            &data,
            &mut self.hold,
            &mut self.hold_row,
            &mut self.held,
            &mut self.others,
            &self.fast.x,
            NEWTON_MAX_ITER,
            NEWTON_MAX_CHANGES,
        );
        self.iterations += self.newton.iterations as u64;
        // σ = 0 is the slack problem's optimum only while the cones'
        // radius sensitivity Σ λ_j r² stays below the slack's price.
        let held_lam: f64 = self.newton.lam[..self.held.len()].iter().sum();
        if !ok || held_lam * pb.r_max > SLACK_PENALTY {
            return false;
        }
        // The binding set found is the next cycle's guess.
        self.cone_bound.iter_mut().for_each(|c| *c = false);
        for &j in &self.held {
            self.cone_bound[j] = true;
        }
        let x = &self.newton.x;
        // Every constraint, the cones not held included.
        let viol = pb.violation(x, 0.0);
        self.last.0[..nu].copy_from_slice(x);
        self.last.0[nu] = 0.0;
        self.last.1 = self.fast.objective_at(&pb.q[..nu], x);
        self.last.2 = viol.max(0.0);
        self.last_price = self.newton.price(&self.hold, self.held.len(), pb.r_max);
        true
    }

    fn solve_ipm_conic(&mut self, pb: &Problem) -> bool {
        let (n, nu) = (pb.n, 2 * pb.n);
        // First guess: the cones that bound last cycle and the one violated
        // most now (each cone held costs every iteration).
        for j in 0..n {
            self.cone_on[j] = self.cone_bound[j] || j == self.worst_cone;
        }
        for _round in 0..n {
            let qp = &mut self.conic;
            // σ in units of r_max (the cones are solved at radius 1).
            qp.begin(&pb.q[..nu], SLACK_PENALTY * pb.r_max);
            qp.row([nu, nu], [-1.0, 0.0], 0.0);
            let (g, d) = ([pb.g[0], pb.g[1]], pb.d);
            if g[0] != 0.0 || g[1] != 0.0 {
                qp.row([0, 1], g, d);
            } else if d < 0.0 {
                return false;
            }
            for i in 0..nu {
                qp.row([i, i], [1.0, 0.0], pb.hi[i]);
                qp.row([i, i], [-1.0, 0.0], -pb.lo[i]);
            }
            for j in 0..n {
                if self.cone_on[j] {
                    let (r1, r2) = soc::map_rows(&pb.gp, nu, j);
                    qp.cone(pb.r_max, Some(nu), pb.cone_b[j], r1, r2);
                }
            }
            let solved = qp.solve(CONIC_MAX_ITER).is_ok();
            self.iterations += self.conic.iterations as u64;
            if !solved {
                return false;
            }
            let before = self.cone_on.iter().filter(|c| **c).count();
            let worst = self.mark_violated_cones(pb, false);
            if self.cone_on.iter().filter(|c| **c).count() == before {
                let mut held = 0;
                for j in 0..n {
                    self.cone_bound[j] = self.cone_on[j] && {
                        held += 1;
                        self.conic.cone_margin(held - 1) < BOUND_MARGIN
                    };
                }
                let x = &self.conic.x;
                // An interior point meets the box and the row only to its
                // tolerance: the largest violation of any constraint.
                let viol = worst.max(pb.box_row_violation(x));
                let sigma = pb.r_max * x[nu].max(0.0);
                if sigma > 1e-9 * pb.r_max {
                    self.slack_cycles += 1;
                }
                self.last.0[..nu].copy_from_slice(&x[..nu]);
                self.last.0[nu] = sigma;
                self.last.1 = self.fast.objective_at(&pb.q[..nu], &x[..nu]) + pb.q[nu] * sigma;
                self.last.2 = viol.max(0.0);
                return true;
            }
        }
        false
    }

    /// clarabel on the whole problem: the reference, and the last resort.
    fn solve_clarabel(&mut self, pb: &Problem, ur: Input) -> Option<Input> {
        let nu = 2 * pb.n;
        let solved = self.clarabel.solve(pb);
        self.iterations += self.clarabel.iterations as u64;
        if !solved {
            return None;
        }
        let x = self.clarabel.x();
        let u = Input::new(ur.x + x[0], ur.y + x[1]);
        self.last.0.copy_from_slice(x);
        // The same objective as the fast path's, on this x (σ within
        // clarabel's tolerance of 0 can be −1e-12: times the 1e7
        // penalty that would be a spurious −1e-5).
        let (z, sigma) = (&self.last.0[..nu], self.last.0[nu]);
        self.last.1 = self.fast.objective_at(&pb.q[..nu], z) + pb.q[nu] * sigma.max(0.0);
        let viol = pb.violation(z, sigma.max(0.0));
        self.last.2 = viol.max(0.0);
        if !u.iter().all(|v| v.is_finite()) {
            return None;
        }
        if sigma > 1e-9 * pb.r_max {
            self.slack_cycles += 1;
        }
        Some(u)
    }
}
