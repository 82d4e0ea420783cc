//! Performance indices of Tables 4.2/4.3, accumulated cycle by cycle.
//!
//! With e = q − q_r (true plant state, not the estimate) sampled at t_k = k·dt:
//! ISE = Σ e² dt, ITSE = Σ t e² dt, IAE = Σ |e| dt, ITAE = Σ t |e| dt
//! (rectangle rule on the control grid), for x1, y1, x0, y0.

use serde::{Deserialize, Serialize};
use slosh_model::{Params, RefPoint, State};

/// The four integral indices of one output.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AxisIndices {
    /// ∫ e² dt.
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub ise: f64,
    /// ∫ t e² dt.
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub itse: f64,
    /// ∫ |e| dt.
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub iae: f64,
    /// ∫ t |e| dt.
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub itae: f64,
}

impl AxisIndices {
    #[inline]
    fn add(&mut self, t: f64, e: f64, dt: f64) {
        let e2 = e * e;
        self.ise += e2 * dt;
        self.itse += t * e2 * dt;
        self.iae += e.abs() * dt;
        self.itae += t * e.abs() * dt;
    }
}

/// The indices of a run (JSON keys as `slosh sim --json` prints them).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct IndicesSummary {
    /// Sloshing mass x (the thesis' x_n).
    pub x1: AxisIndices,
    /// Sloshing mass y (y_n).
    pub y1: AxisIndices,
    /// Container x.
    pub x0: AxisIndices,
    /// Container y.
    pub y0: AxisIndices,
    /// Largest η̄ over the run (m).
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub max_eta: f64,
    /// The limit η̄ max (m).
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub eta_max: f64,
    /// Time with η̄ > η̄ max (s).
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub violation_s: f64,
    /// |container position − goal| at the end (m).
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub final_error: f64,
    /// Largest η̄ after the planned arrival t_f (residual sloshing, m).
    #[serde(deserialize_with = "slosh_model::nan_null::f64")]
    pub residual_eta: f64,
}

/// Incremental accumulator: call [`Indices::push`] once per cycle.
#[derive(Debug, Clone, Copy)]
pub struct Indices {
    params: Params,
    eta_max: f64,
    t_f: f64,
    goal: (f64, f64),
    dt: f64,
    sum: IndicesSummary,
    last: Option<State>,
}

impl Indices {
    /// Start a run with limit η̄ max, planned arrival `t_f`, goal and period.
    pub fn new(params: &Params, eta_max: f64, t_f: f64, goal: (f64, f64), dt: f64) -> Self {
        Self {
            params: *params,
            eta_max,
            t_f,
            goal,
            dt,
            sum: IndicesSummary {
                eta_max,
                ..Default::default()
            },
            last: None,
        }
    }

    /// Add the plant state at time t against the reference point at t.
    pub fn push(&mut self, t: f64, x: &State, r: &RefPoint) {
        let dt = self.dt;
        let s = &mut self.sum;
        s.x1.add(t, x[0] - r.q[0], dt);
        s.y1.add(t, x[1] - r.q[1], dt);
        s.x0.add(t, x[2] - r.q[2], dt);
        s.y0.add(t, x[3] - r.q[3], dt);
        let eta = slosh_model::height::eta_bar(&self.params, x[0], x[1]);
        if eta.is_nan() || eta > s.max_eta {
            s.max_eta = eta;
        }
        if eta.is_nan() || eta > self.eta_max {
            s.violation_s += dt;
        }
        if t >= self.t_f && (eta.is_nan() || eta > s.residual_eta) {
            s.residual_eta = eta;
        }
        self.last = Some(*x);
    }

    /// A replan took over: judge against its goal and arrival from now on.
    pub fn set_plan(&mut self, t_f: f64, goal: (f64, f64)) {
        self.t_f = t_f;
        self.goal = goal;
    }

    /// Record the state reached at the end of the run (for the final error)
    /// without adding to the integrals.
    pub fn set_final(&mut self, x: &State) {
        self.last = Some(*x);
    }

    /// The indices so far; the final error uses the last state pushed.
    pub fn summary(&self) -> IndicesSummary {
        let mut s = self.sum;
        if let Some(x) = self.last {
            s.final_error = (x[2] - self.goal.0).hypot(x[3] - self.goal.1);
        }
        s
    }
}
