//! Physics of the sloshing model, each property against an independent
//! derivation (closed-form linear oscillator, energy balance, Lagrangian
//! mechanics by numerical differentiation, exact polynomial kinematics).
//! Run with `--nocapture` to see the measured numbers.

use std::f64::consts::PI;

use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slosh_model::dynamics::{accelerations, mass_matrix, MassBlock, Mismatch};
use slosh_model::integrate::{rk4_step, rk4_substeps, Dp54, Dp54Settings, Dp54Step};
use slosh_model::linear::{a_linear, b_linear};
use slosh_model::{Input, ModelConfig, Params, Plant, PlantOptions, State, Q4};

fn params(zeta: f64) -> Params {
    Params::from_config(&ModelConfig {
        zeta_override: Some(zeta),
        ..ModelConfig::default()
    })
    .unwrap()
}

fn table41() -> Params {
    Params::from_config(&ModelConfig::default()).unwrap()
}

fn tight() -> Dp54Settings {
    Dp54Settings {
        rtol: 1e-12,
        atol: 1e-18,
        h_max: 1e-2,
        h_min: 1e-14,
    }
}

/// Free motion (u = 0, D = 0) with DP54; every accepted step is kept.
fn free_steps(p: Params, x0: &State, t_end: f64, s: Dp54Settings) -> Vec<Dp54Step<8>> {
    let plant = Plant::new(p);
    let (u, d) = (Input::zeros(), Q4::zeros());
    let mut f = |t: f64, x: &State| plant.deriv(t, x, &u, &d);
    let mut steps = Vec::new();
    Dp54::new(s)
        .integrate(&mut f, 0.0, x0, t_end, |st| steps.push(*st))
        .unwrap();
    steps
}

/// Times where component `i` crosses zero (dir > 0 upward, < 0 downward,
/// 0 either way), by bisection on the dense output.
fn crossings(steps: &[Dp54Step<8>], i: usize, dir: i32) -> Vec<f64> {
    let mut out = Vec::new();
    for st in steps {
        let (a, b) = (st.y0[i], st.dense(st.t1())[i]);
        let up = a < 0.0 && b >= 0.0;
        let down = a > 0.0 && b <= 0.0;
        if !((dir >= 0 && up) || (dir <= 0 && down)) {
            continue;
        }
        let (mut lo, mut hi) = (st.t0, st.t1());
        for _ in 0..80 {
            let m = 0.5 * (lo + hi);
            if (st.dense(m)[i] < 0.0) == (a < 0.0) {
                lo = m;
            } else {
                hi = m;
            }
        }
        out.push(0.5 * (lo + hi));
    }
    out
}

fn dense_at(steps: &[Dp54Step<8>], t: f64) -> State {
    let st = steps
        .iter()
        .find(|s| s.t0 <= t && t <= s.t1())
        .expect("t inside the run");
    st.dense(t)
}

fn small_release() -> State {
    let mut x = State::zeros();
    x[0] = 1e-5; // 10 µm: the β and α terms are ~1e-7 of the linear ones
    x
}

#[test]
fn small_amplitude_period_is_two_pi_over_omega_d() {
    for zeta in [0.0042, 0.0] {
        let p = params(zeta);
        let omega_d = p.omega1 * (1.0 - zeta * zeta).sqrt();
        let expect = 2.0 * PI / omega_d;
        let steps = free_steps(p, &small_release(), 20.0 * expect, tight());
        // Zero crossings of a damped linear oscillator are exactly π/ω_d apart.
        let tz = crossings(&steps, 0, 0);
        assert!(tz.len() >= 38, "only {} crossings", tz.len());
        let period = 2.0 * (tz[tz.len() - 1] - tz[0]) / (tz.len() - 1) as f64;
        let rel = (period - expect) / expect;
        println!("zeta {zeta}: period {period:.9} s, 2pi/omega_d {expect:.9} s, rel err {rel:.2e}");
        assert!(rel.abs() < 1e-3, "period off by {rel:e}");
        // And against the undamped 2π/ω1 (differs by ζ²/2 ≈ 9e-6).
        let rel1 = (period - 2.0 * PI / p.omega1) / (2.0 * PI / p.omega1);
        assert!(rel1.abs() < 1e-3);
    }
}

#[test]
fn log_decrement_gives_zeta() {
    for (zeta, periods) in [(0.02, 30.0), (0.0042, 60.0)] {
        let p = params(zeta);
        let td = 2.0 * PI / (p.omega1 * (1.0 - zeta * zeta).sqrt());
        let steps = free_steps(p, &small_release(), periods * td, tight());
        // Maxima of x1: ẋ1 crosses zero downward.
        let tp = crossings(&steps, 4, -1);
        let peaks: Vec<f64> = tp.iter().map(|&t| dense_at(&steps, t)[0]).collect();
        let n = peaks.len() - 1;
        assert!(n as f64 >= periods - 2.0, "{n} periods");
        let delta = (peaks[0] / peaks[n]).ln() / n as f64;
        let z = delta / (4.0 * PI * PI + delta * delta).sqrt();
        let rel = (z - zeta) / zeta;
        println!("zeta {zeta}: log decrement over {n} periods gives {z:.7}, rel err {rel:.2e}");
        assert!(rel.abs() < 0.02, "log decrement zeta {z} vs {zeta}");
    }
}

/// A large nonlinear rotary-sloshing state: r1 = 20 mm (η̄ ≈ 30 mm), β r1² ≈ 0.5.
fn rotary_release() -> State {
    let mut x = State::zeros();
    x[0] = 0.02;
    x[1] = -0.005;
    x[4] = 0.05;
    x[5] = 0.25;
    x
}

#[test]
fn undamped_energy_is_conserved() {
    let plant = Plant::new(params(0.0));
    let steps = free_steps(plant.params, &rotary_release(), 5.0, tight());
    let e0 = plant.energy(&rotary_release());
    let mut worst: f64 = 0.0;
    for st in &steps {
        let e = plant.energy(&st.dense(st.t1()));
        worst = worst.max(((e - e0) / e0).abs());
    }
    println!(
        "zeta 0: {} steps over 5 s, max relative energy drift {worst:.2e}",
        steps.len()
    );
    assert!(worst < 1e-8, "energy drift {worst:e}");
}

/// Rayleigh function per unit mass (2.10) with the squared ż term.
fn rayleigh(p: &Params, x: &State) -> f64 {
    let zd = x[0] * x[4] + x[1] * x[5];
    p.zeta1 * p.omega1 * (x[4] * x[4] + x[5] * x[5] + p.beta * zd * zd)
}

#[test]
fn damped_energy_never_increases_and_matches_dissipation() {
    for zeta in [0.0042, 0.05] {
        let plant = Plant::new(params(zeta));
        let steps = free_steps(plant.params, &rotary_release(), 5.0, tight());
        let mut e_prev = plant.energy(&rotary_release());
        let e0 = e_prev;
        // dE/dt = −2 D along solutions; integrate 2D by Simpson on each step.
        let mut dissipated = 0.0;
        for st in &steps {
            let e = plant.energy(&st.dense(st.t1()));
            assert!(
                e <= e_prev,
                "energy rose at t = {}: {e_prev} -> {e}",
                st.t1()
            );
            e_prev = e;
            let f = |t: f64| 2.0 * rayleigh(&plant.params, &st.dense(t));
            dissipated += st.h / 6.0 * (f(st.t0) + 4.0 * f(st.t0 + 0.5 * st.h) + f(st.t1()));
        }
        let rel = ((e0 - e_prev) - dissipated) / dissipated;
        println!(
            "zeta {zeta}: energy {e0:.4e} -> {e_prev:.4e} over 5 s, never rose in {} steps; \
             loss vs integral of 2D: rel err {rel:.2e}",
            steps.len()
        );
        assert!(rel.abs() < 1e-6, "energy balance off by {rel:e}");
    }
}

fn swap_xy(x: &State) -> State {
    let mut y = *x;
    for k in [0, 2, 4, 6] {
        y.swap_rows(k, k + 1);
    }
    y
}

#[test]
fn x_y_symmetry() {
    let p = table41();
    for mismatch in [None, Some(Mismatch::default())] {
        let plant = Plant {
            params: p,
            options: PlantOptions { mismatch },
        };
        let d = Q4::zeros();
        let u = |t: f64| Input::new(0.5 * (3.0 * t).sin(), 0.3 * (5.0 * t).cos() + 0.2);
        let mut fa = |t: f64, x: &State| plant.deriv(t, x, &u(t), &d);
        let mut fb = |t: f64, x: &State| {
            let w = u(t);
            plant.deriv(t, x, &Input::new(w.y, w.x), &d)
        };
        let mut a = State::from_column_slice(&[0.01, -0.004, 0.3, -0.2, 0.05, 0.1, 0.1, -0.05]);
        let mut b = swap_xy(&a);
        let (h, mut worst, mut asym): (f64, f64, f64) = (1e-3, 0.0, 0.0);
        for k in 0..3000 {
            let t = k as f64 * h;
            a = rk4_step(&mut fa, t, &a, h);
            b = rk4_step(&mut fb, t, &b, h);
            worst = worst.max((swap_xy(&a) - b).amax());
            asym = asym.max((a[0] - a[1]).abs());
        }
        println!(
            "mismatch {}: swapped run differs by {worst:.2e} (trajectory itself x1-y1 up to {asym:.3e})",
            mismatch.is_some()
        );
        assert!(asym > 1e-3, "the test motion must not be symmetric itself");
        assert!(worst < 1e-12, "x/y symmetry broken by {worst:e}");
    }
}

#[test]
fn mass_matrix_is_spd_with_det_one_plus_beta_r2() {
    let p = table41();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for k in 0..2000 {
        // Physical range (r1 < R) and far beyond it.
        let s = if k % 2 == 0 { 0.05 } else { 1.0 };
        let q = Q4::new(
            rng.random_range(-s..s),
            rng.random_range(-s..s),
            rng.random_range(-10.0..10.0),
            rng.random_range(-10.0..10.0),
        );
        let m = mass_matrix(&p, &q);
        assert_eq!(m, m.transpose());
        let r2 = q[0] * q[0] + q[1] * q[1];
        // I + β q1 q1ᵀ on the sloshing block: eigenvalues 1, 1 + β r², plus 1, 1.
        let mut ev: Vec<f64> = m.symmetric_eigen().eigenvalues.iter().copied().collect();
        ev.sort_by(f64::total_cmp);
        assert!(ev[0] > 0.0);
        for e in &ev[..3] {
            assert!((e - 1.0).abs() < 1e-9 * (1.0 + p.beta * r2));
        }
        let big = 1.0 + p.beta * r2;
        assert!((ev[3] - big).abs() < 1e-12 * big, "{} vs {big}", ev[3]);
        assert!((m.determinant() - big).abs() < 1e-10 * big);
        let blk = MassBlock::at(&p, q[0], q[1]);
        assert!((blk.det() - big).abs() < 1e-12 * big);
        // The exact 2×2 solve agrees with a general LU solve.
        let rhs = Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let m2 = Matrix2::new(blk.m11, blk.m12, blk.m12, blk.m22);
        let lu = m2.lu().solve(&rhs).unwrap();
        assert!((blk.solve(rhs) - lu).amax() < 1e-12 * (1.0 + lu.amax()));
        let (ia, ib, ic) = blk.inverse();
        let inv = Matrix2::new(ia, ib, ib, ic);
        assert!((inv * m2 - Matrix2::identity()).amax() < 1e-12);
    }
}

/// Bang-bang container acceleration, piecewise constant on [0, 5] s.
fn bang_bang(t: f64) -> Input {
    let ux = if t < 2.0 {
        0.5
    } else if t < 4.0 {
        -0.5
    } else {
        0.0
    };
    let uy = if t < 1.5 {
        0.3
    } else if t < 3.0 {
        -0.3
    } else {
        0.0
    };
    Input::new(ux, uy)
}

#[test]
fn rk4_1ms_matches_dp54_tight_on_bang_bang() {
    let plant = Plant::new(table41());
    let d = Q4::zeros();
    let breaks = [0.0, 1.5, 2.0, 3.0, 4.0, 5.0];
    let mut x_rk = State::zeros();
    let mut x_dp = State::zeros();
    let mut dp = Dp54::new(Dp54Settings {
        rtol: 1e-11,
        atol: 1e-15,
        ..Dp54Settings::default()
    });
    let (mut worst_q1, mut worst_q0): (f64, f64) = (0.0, 0.0);
    let mut peak: f64 = 0.0;
    // Both integrators restart at every switch; u is constant in between.
    for w in breaks.windows(2) {
        let uk = bang_bang(0.5 * (w[0] + w[1]));
        let mut f = |t: f64, x: &State| plant.deriv(t, x, &uk, &d);
        let chunks = ((w[1] - w[0]) / 0.05).round() as usize;
        for c in 0..chunks {
            let t0 = w[0] + c as f64 * 0.05;
            let t1 = w[0] + (c + 1) as f64 * 0.05;
            x_rk = rk4_substeps(&mut f, t0, &x_rk, t1 - t0, 50);
            x_dp = dp.integrate(&mut f, t0, &x_dp, t1, |_| {}).unwrap();
            for i in 0..2 {
                worst_q1 = worst_q1.max((x_rk[i] - x_dp[i]).abs());
                worst_q0 = worst_q0.max((x_rk[i + 2] - x_dp[i + 2]).abs());
            }
            peak = peak.max(x_dp[0].hypot(x_dp[1]));
        }
    }
    // Independent check of the container: piecewise-constant u integrates exactly.
    // ½at² up and down again: x0 = 2·½·0.5·2² = 2 m, y0 = 2·½·0.3·1.5² = 0.675 m, at rest.
    for (x, name) in [(&x_rk, "rk4"), (&x_dp, "dp54")] {
        assert!(
            (x[2] - 2.0).abs() < 1e-9 && (x[3] - 0.675).abs() < 1e-9,
            "{name}"
        );
        assert!(x[6].abs() < 1e-12 && x[7].abs() < 1e-12, "{name}");
    }
    println!(
        "bang-bang 5 s: |r1| peak {peak:.4e} m; RK4 1 ms vs DP54 rtol 1e-11: sloshing {worst_q1:.2e} m, container {worst_q0:.2e} m"
    );
    assert!(peak > 1e-3, "the profile must excite the liquid");
    assert!(worst_q1 < 2e-9, "RK4 vs DP54 sloshing {worst_q1:e} m");
    assert!(worst_q0 < 1e-9, "RK4 vs DP54 container {worst_q0:e} m");
}

#[test]
fn linear_model_eigenvalues_and_jacobian() {
    for zeta in [0.0042, 0.3] {
        let p = params(zeta);
        let a = a_linear(&p);
        let mut ev: Vec<_> = a.complex_eigenvalues().iter().copied().collect();
        ev.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
        // Characteristic polynomial per sloshing axis: s² + 2ζω s + ω².
        let re = -zeta * p.omega1;
        let im = p.omega1 * (1.0 - zeta * zeta).sqrt();
        for e in &ev[..4] {
            assert!(e.norm() < 1e-7, "zero eigenvalue {e}");
        }
        let (mut pos, mut neg) = (0, 0);
        for e in &ev[4..] {
            assert!((e.re - re).abs() < 1e-9 * p.omega1, "{e} vs {re}");
            assert!((e.im.abs() - im).abs() < 1e-9 * p.omega1, "{e} vs {im}");
            if e.im > 0.0 {
                pos += 1
            } else {
                neg += 1
            }
        }
        assert_eq!((pos, neg), (2, 2));
        println!(
            "zeta {zeta}: eigenvalues {:?}",
            ev.iter().map(|e| format!("{e:.6}")).collect::<Vec<_>>()
        );

        // (4.1)-(4.2) is the Jacobian of the nonlinear plant at rest.
        let plant = Plant::new(p);
        let (x0, u0, d) = (State::zeros(), Input::zeros(), Q4::zeros());
        let eps = 1e-6;
        let mut ja = SMatrix::<f64, 8, 8>::zeros();
        for j in 0..8 {
            let mut e = State::zeros();
            e[j] = eps;
            let col = (plant.deriv(0.0, &(x0 + e), &u0, &d) - plant.deriv(0.0, &(x0 - e), &u0, &d))
                / (2.0 * eps);
            ja.set_column(j, &col);
        }
        let mut jb = SMatrix::<f64, 8, 2>::zeros();
        for j in 0..2 {
            let mut e = Input::zeros();
            e[j] = eps;
            let col = (plant.deriv(0.0, &x0, &(u0 + e), &d) - plant.deriv(0.0, &x0, &(u0 - e), &d))
                / (2.0 * eps);
            jb.set_column(j, &col);
        }
        assert!(
            (ja - a).amax() < 1e-6,
            "A_linear vs Jacobian {}",
            (ja - a).amax()
        );
        assert!((jb - b_linear()).amax() < 1e-9);
    }
}

#[test]
fn table41_parameters() {
    let p = table41();
    // Table 4.1 prints ω1 = 18.8968 rad/s; (2.3) with its own inputs (ξ11 = 1.841)
    // gives 18.8960: equal to 4 significant digits (the table's value needs
    // ξ11 ≈ 1.84115; neither 1.841 nor the exact root 1.84118 gives it).
    let (g, r, h, xi): (f64, f64, f64, f64) = (9.81, 0.05, 0.07, 1.841);
    let omega_23 = (g * xi / r * (xi * h / r).tanh()).sqrt();
    assert!((p.omega1 - omega_23).abs() < 1e-12);
    assert_eq!(format!("{:.3e}", p.omega1), format!("{:.3e}", 18.8968));
    assert!(((p.omega1 - 18.8968) / 18.8968).abs() < 5e-5);
    assert_eq!(p.zeta1, 0.0042);
    // (2.4) for these values: the ≈ 0.0049 the thesis text mentions.
    assert!((p.zeta1_eq24 - 0.0049).abs() < 5e-5, "{}", p.zeta1_eq24);
    assert!((p.beta - p.omega1.powi(4) / (g * g)).abs() < 1e-9);
    println!(
        "Table 4.1: omega1 {:.6} rad/s (table 18.8968), zeta1(2.4) {:.6}, m1/mF {:.6}, beta {:.3}, eta_gain {:.6}",
        p.omega1,
        p.zeta1_eq24,
        p.m1_over_mf(),
        p.beta,
        p.eta_gain
    );
}

/// Lagrangian per unit sloshing mass, (2.8)-(2.9) with w = 2 and the squared ż
/// term: T = ½[(ẋ0+ẋ1)² + (ẏ0+ẏ1)² + β(x1ẋ1+y1ẏ1)²], V = ½ω²r² + ¼ω²(α/R²)r⁴.
fn lagrangian(p: &Params, q: &Q4, dq: &Q4) -> f64 {
    let (x, y, xd, yd, x0d, y0d) = (q[0], q[1], dq[0], dq[1], dq[2], dq[3]);
    let zd = x * xd + y * yd;
    let t = 0.5 * ((x0d + xd).powi(2) + (y0d + yd).powi(2) + p.beta * zd * zd);
    let r2 = x * x + y * y;
    let w2 = p.omega1 * p.omega1;
    t - (0.5 * w2 * r2 + 0.25 * w2 * p.alpha_over_r2 * r2 * r2)
}

/// Rayleigh dissipation per unit mass (2.10) as a function of (q, q̇).
fn rayleigh_q(p: &Params, q: &Q4, dq: &Q4) -> f64 {
    let zd = q[0] * dq[0] + q[1] * dq[1];
    p.zeta1 * p.omega1 * (dq[0] * dq[0] + dq[1] * dq[1] + p.beta * zd * zd)
}

/// Five-point derivative of f at 0; exact for polynomials up to degree 4.
fn d5(f: impl Fn(f64) -> f64, h: f64) -> f64 {
    (f(-2.0 * h) - 8.0 * f(-h) + 8.0 * f(h) - f(2.0 * h)) / (12.0 * h)
}

fn unit(i: usize) -> Q4 {
    let mut e = Q4::zeros();
    e[i] = 1.0;
    e
}

/// Euler-Lagrange residual of the sloshing rows i = 0, 1:
/// d/dt ∂L/∂q̇ − ∂L/∂q + ∂D/∂q̇, every derivative taken numerically; the
/// container rows are prescribed (q̈0 = u), so they carry no equation here.
fn el_residual(p: &Params, q: &Q4, dq: &Q4, ddq: &Q4) -> Vector2<f64> {
    let h = 1e-3;
    let mom = |i: usize, q: Q4, dq: Q4| d5(|s| lagrangian(p, &q, &(dq + unit(i) * s)), h);
    let mut r = Vector2::zeros();
    for i in 0..2 {
        // Total time derivative of the momentum along (q̇, q̈).
        let dmom = d5(|s| mom(i, q + dq * s, dq + ddq * s), h);
        let dl_dq = d5(|s| lagrangian(p, &(q + unit(i) * s), dq), h);
        let dd_dqd = d5(|s| rayleigh_q(p, q, &(dq + unit(i) * s)), h);
        r[i] = dmom - dl_dq + dd_dqd;
    }
    r
}

#[test]
fn equations_of_motion_satisfy_euler_lagrange() {
    let p = table41();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst: f64 = 0.0;
    for k in 0..300 {
        let q = Q4::new(
            rng.random_range(-0.04..0.04),
            rng.random_range(-0.04..0.04),
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
        );
        let dq = Q4::new(
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
        );
        let u = Input::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
        let d = Q4::zeros();
        let ddq = accelerations(&p, &q, &dq, &u, &d);
        if k % 2 == 1 {
            // The lumped disturbance is a generalised force: M Δq̈ = −D,
            // checked with a general LU solve of the full 4×4 M.
            let dist = Q4::from_fn(|_, _| rng.random_range(-0.5..0.5));
            let delta = accelerations(&p, &q, &dq, &u, &dist) - ddq;
            let lu = mass_matrix(&p, &q).lu().solve(&(-dist)).unwrap();
            assert!((delta - lu).amax() < 1e-12, "D enters wrongly");
        }
        // The container rows are driven: q̈0 = u.
        assert_eq!(ddq[2], u.x);
        assert_eq!(ddq[3], u.y);
        let r = el_residual(&p, &q, &dq, &ddq);
        // Scale: the largest single force term, ω²(1 + α r²/R²) r.
        let scale = p.omega1.powi(2) * q[0].hypot(q[1]) + u.amax() + 1.0;
        worst = worst.max(r.amax() / scale);
        // The residual detects a 1e-6 m/s² error in the sloshing acceleration.
        let mut off = ddq;
        off[0] += 1e-6;
        let r_off = el_residual(&p, &q, &dq, &off);
        assert!(
            r_off[0].abs() > 5e-7,
            "residual blind to an error: {}",
            r_off[0]
        );
    }
    println!("EoM vs numerical Euler-Lagrange: worst scaled residual {worst:.2e}");
    assert!(
        worst < 1e-8,
        "EoM do not follow from the Lagrangian: {worst:e}"
    );
}

#[test]
fn dp54_dense_output_ends_at_the_step_end_and_is_accurate() {
    // Harmonic oscillator y'' = −ω² y, exact solution cos ωt.
    let w = 3.0;
    let mut f = |_: f64, y: &SVector<f64, 2>| SVector::<f64, 2>::new(y[1], -w * w * y[0]);
    let y0 = SVector::<f64, 2>::new(1.0, 0.0);
    let mut steps: Vec<Dp54Step<2>> = Vec::new();
    let s = Dp54Settings {
        rtol: 1e-9,
        atol: 1e-12,
        h_max: 0.1,
        h_min: 1e-12,
    };
    let y_end = Dp54::new(s)
        .integrate(&mut f, 0.0, &y0, 10.0, |st| steps.push(*st))
        .unwrap();
    let mut worst_end: f64 = 0.0;
    let mut worst_mid: f64 = 0.0;
    for (k, st) in steps.iter().enumerate() {
        assert_eq!(st.dense(st.t0), st.y0);
        let next = steps.get(k + 1).map_or(y_end, |n| n.y0);
        worst_end = worst_end.max((st.dense(st.t1()) - next).amax());
        for th in [0.25, 0.5, 0.75] {
            let t = st.t0 + th * st.h;
            worst_mid = worst_mid.max((st.dense(t)[0] - (w * t).cos()).abs());
        }
    }
    println!(
        "dense output: |dense(theta=1) - step end| {worst_end:.2e}, interior error vs cos {worst_mid:.2e} ({} steps)",
        steps.len()
    );
    assert!(worst_end < 1e-14, "dense(1) != step end: {worst_end:e}");
    assert!(worst_mid < 1e-7, "dense output error {worst_mid:e}");
    assert!(((y_end[0] - (w * 10.0).cos()).abs()) < 1e-7);
}

#[test]
fn mismatch_scales_accelerations_only() {
    let p = table41();
    let m = Mismatch::default();
    let nominal = Plant::new(p);
    let off = Plant {
        params: p,
        options: PlantOptions { mismatch: Some(m) },
    };
    let x = State::from_column_slice(&[0.01, 0.005, 1.0, 2.0, 0.1, -0.2, 0.5, 0.3]);
    let (u, d) = (Input::new(0.4, -0.2), Q4::new(0.01, 0.02, 0.03, 0.04));
    for t in [0.0, 0.01, 0.031, 1.0] {
        let a = nominal.deriv(t, &x, &u, &d);
        let b = off.deriv(t, &x, &u, &d);
        // (4.4): q̈ = (1 + 0.1 sin 50t) q̈_nominal; q̇ rows untouched.
        let k = 1.0 + 0.1 * (50.0 * t).sin();
        for i in 0..4 {
            assert_eq!(a[i], b[i]);
            assert!((b[i + 4] - k * a[i + 4]).abs() < 1e-14 * (1.0 + a[i + 4].abs()));
        }
    }
}
