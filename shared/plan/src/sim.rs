//! Open-loop simulation of the nonlinear plant (2.19) under a planned input,
//! for checking plans against the true model (Section 4.1, Table 4.1).

use slosh_model::integrate::{Dp54, Dp54Settings};
use slosh_model::{Input, Params, Plant, State, Q4};

use crate::geometry::P2;
use crate::PlanError;

/// One sample of an open-loop run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// Plant state [x1, y1, x0, y0, ẋ1, ẏ1, ẋ0, ẏ0].
    pub x: State,
    /// True η̄ (2.16) (m).
    pub eta: f64,
}

/// Integrate the nonlinear plant from rest at `start` under `u(t)` until
/// `t_end`, with Dormand-Prince 5(4) restarted at every time in `breaks`
/// (where u or its derivatives jump), sampled every `dt`.
pub fn simulate_open_loop(
    params: &Params,
    start: P2,
    u: impl Fn(f64) -> Input,
    breaks: &[f64],
    t_end: f64,
    dt: f64,
) -> Result<Vec<Sample>, PlanError> {
    let plant = Plant::new(*params);
    let mut x = State::zeros();
    x[2] = start[0];
    x[3] = start[1];
    let mut knots: Vec<f64> = breaks
        .iter()
        .copied()
        .filter(|&b| b > 0.0 && b < t_end)
        .collect();
    knots.push(t_end);
    knots.sort_by(f64::total_cmp);
    knots.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
    let n_out = (t_end / dt).round() as usize;
    let mut out = Vec::with_capacity(n_out + 1);
    let sample = |t: f64, x: &State| Sample {
        t,
        x: *x,
        eta: params.eta_gain * x[0].hypot(x[1]),
    };
    out.push(sample(0.0, &x));
    let mut next = 1usize;
    let mut t = 0.0;
    let d = Q4::zeros();
    let settings = Dp54Settings {
        rtol: 1e-10,
        atol: 1e-13,
        h_max: 5e-3,
        h_min: 1e-14,
    };
    for &tk in &knots {
        if tk <= t {
            continue;
        }
        // Evaluate u strictly inside the interval so that jumps at its ends do not leak in.
        let (a, b) = (t, tk);
        let mut f = |tt: f64, y: &State| {
            let tu = tt.clamp(a + 1e-12 * (b - a), b - 1e-12 * (b - a));
            plant.deriv(tt, y, &u(tu), &d)
        };
        let mut dp = Dp54::new(settings);
        let mut local = Vec::new();
        x = dp
            .integrate(&mut f, t, &x, tk, |st| {
                while next <= n_out {
                    let tg = next as f64 * dt;
                    if tg > st.t1() + 1e-12 || tg > tk + 1e-12 {
                        break;
                    }
                    local.push(sample(tg, &st.dense(tg)));
                    next += 1;
                }
            })
            .map_err(|e| PlanError::Solver(format!("open-loop simulation: {e}")))?;
        out.extend(local);
        t = tk;
    }
    Ok(out)
}

/// Max η̄ on [0, t_move] and max η̄ on (t_move, t_move + window] of a run.
pub fn eta_metrics(run: &[Sample], t_move: f64, window: f64) -> (f64, f64) {
    let mut during = 0.0f64;
    let mut after = 0.0f64;
    for s in run {
        if s.t <= t_move + 1e-12 {
            during = during.max(s.eta);
        } else if s.t <= t_move + window + 1e-12 {
            after = after.max(s.eta);
        }
    }
    (during, after)
}

/// Run a planned trajectory's feed-forward u_r open loop through the
/// nonlinear plant, over [0, t_f + `after`], sampled every `dt`.
pub fn simulate_trajectory(
    params: &Params,
    tr: &crate::Trajectory,
    after: f64,
    dt: f64,
) -> Result<Vec<Sample>, PlanError> {
    use slosh_model::Reference;
    let breaks: Vec<f64> = if tr.kind == crate::trajectory::KIND_SEGMENTS {
        tr.breaks[..=tr.n_segments as usize].to_vec()
    } else {
        vec![0.0, tr.t_f]
    };
    simulate_open_loop(
        params,
        tr.start,
        |t| tr.at(t).u,
        &breaks,
        tr.t_f + after,
        dt,
    )
}

/// The largest true η̄ of a planned trajectory's open-loop run over
/// [0, t_f + `after`]: sampled every 1 ms, the largest sample refined by the
/// parabola through it and its neighbours. η̄ is smooth at its peak, so the
/// refinement's error is O((ω dt)⁴), ~1e-11 relative at ω = 19 rad/s, where
/// a 1 ms sample alone may miss the peak by (ω dt)²/8 ≈ 5e-5 (the guard's
/// margin is 1e-5), and a 0.1 ms run costs ~3× more.
pub fn peak_eta(params: &Params, tr: &crate::Trajectory, after: f64) -> Result<f64, PlanError> {
    let run = simulate_trajectory(params, tr, after, 1e-3)?;
    let (i, top) = run
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |b, (i, s)| {
            if s.eta > b.1 {
                (i, s.eta)
            } else {
                b
            }
        });
    if i == 0 || i + 1 >= run.len() {
        return Ok(top.max(0.0));
    }
    let (a, b, c) = (run[i - 1].eta, top, run[i + 1].eta);
    let curv = a - 2.0 * b + c;
    if curv >= 0.0 {
        return Ok(top);
    }
    Ok(top.max(b - (a - c) * (a - c) / (8.0 * curv)))
}
