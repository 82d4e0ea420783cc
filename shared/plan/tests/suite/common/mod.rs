//! Helpers shared by the planner tests.
#![allow(dead_code)]

use slosh_model::integrate::{Dp54, Dp54Settings};
use slosh_model::{Params, Reference};
use slosh_plan::trajectory::KIND_SEGMENTS;
use slosh_plan::{FlatModel, Trajectory};
use slosh_scenario::Scenario;

/// A scenario shipped in deploy/scenarios, planned as the thesis states
/// its problem: at η̄max itself, without the closed loop's room
/// (`planner.eta_margin = 0`; the margin has its own test).
pub fn scenario(name: &str) -> Scenario {
    let mut s = shipped(name);
    s.planner.eta_margin = 0.0;
    s
}

/// A scenario shipped in deploy/scenarios, as shipped.
pub fn shipped(name: &str) -> Scenario {
    let p = format!(
        "{}/../../deploy/scenarios/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    Scenario::load(&p).unwrap_or_else(|e| panic!("{p}: {e}"))
}

/// Table 4.1 parameters.
pub fn params() -> Params {
    Params::from_config(&Default::default()).expect("defaults are valid")
}

pub fn model() -> FlatModel {
    FlatModel::from_params(&params())
}

/// Times where the trajectory's input may jump.
pub fn breaks(tr: &Trajectory) -> Vec<f64> {
    if tr.kind == KIND_SEGMENTS {
        tr.breaks[..=tr.n_segments as usize].to_vec()
    } else {
        vec![0.0, tr.t_f]
    }
}

/// Integrate the approximate model (2.38) per axis, in (v, v̇, q0, q̇0), under
/// the trajectory's u_r; returns (t, [v_x, v_y, x0, y0]) every `dt`.
pub fn simulate_approx(m: &FlatModel, tr: &Trajectory, dt: f64) -> Vec<(f64, [f64; 4])> {
    type S = nalgebra::SVector<f64, 8>;
    let (w, z) = (m.omega1, m.zeta1);
    let mut x = S::zeros();
    x[4] = tr.start[0];
    x[6] = tr.start[1];
    let mut out = vec![(0.0, [x[0], x[2], x[4], x[6]])];
    let mut knots = breaks(tr);
    knots.retain(|&b| b > 0.0);
    let n_out = (tr.t_f / dt).round() as usize;
    let mut next = 1;
    let mut t = 0.0;
    for &tk in &knots {
        let (a, b) = (t, tk);
        let mut f = |tt: f64, y: &S| {
            let u = tr.at(tt.clamp(a + 1e-12 * (b - a), b - 1e-12 * (b - a))).u;
            let mut d = S::zeros();
            for ax in 0..2 {
                let o = 2 * ax;
                d[o] = y[o + 1];
                d[o + 1] = -u[ax] - 2.0 * w * z * y[o + 1] - w * w * y[o];
                d[4 + o] = y[5 + o];
                d[5 + o] = u[ax];
            }
            d
        };
        let mut dp = Dp54::new(Dp54Settings {
            rtol: 1e-12,
            atol: 1e-15,
            h_max: 2e-3,
            h_min: 1e-14,
        });
        let mut local = Vec::new();
        x = dp
            .integrate(&mut f, t, &x, tk, |st| {
                while next <= n_out {
                    let tg = next as f64 * dt;
                    if tg > st.t1() + 1e-12 {
                        break;
                    }
                    let y = st.dense(tg);
                    local.push((tg, [y[0], y[2], y[4], y[6]]));
                    next += 1;
                }
            })
            .expect("integrates");
        out.extend(local);
        t = tk;
    }
    out
}

/// Deterministic pseudo-random numbers in [-1, 1] (no test depends on a seed library).
pub fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// State → flat output → state (and input) within 1e-12; the reference point.
pub fn assert_round_trip(
    m: &FlatModel,
    x: &slosh_model::State,
    u: &slosh_model::Input,
) -> slosh_model::RefPoint {
    let (zx, zy) = m.flat_from_state(x, u);
    let r = m.ref_point(0.0, &zx, &zy);
    for i in 0..4 {
        assert!(
            (r.q[i] - x[i]).abs() <= 1e-12 * (1.0 + x[i].abs()),
            "q[{i}]"
        );
        assert!(
            (r.dq[i] - x[4 + i]).abs() <= 1e-12 * (1.0 + x[4 + i].abs()),
            "dq[{i}]"
        );
    }
    assert!((r.u - u).norm() <= 1e-12 * (1.0 + u.norm()));
    r
}
