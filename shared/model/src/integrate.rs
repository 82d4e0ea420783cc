//! ODE integrators on static vectors: fixed-step RK4 (the plant's sub-steps,
//! allocation-free) and adaptive Dormand-Prince 5(4) with error control and
//! a 4th-order dense output (what Simulink's ode45 is), for offline runs.

use nalgebra::SVector;

/// One classical RK4 step of size `h` from (t, x). Allocation-free.
#[inline]
pub fn rk4_step<const N: usize>(
    f: &mut impl FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    t: f64,
    x: &SVector<f64, N>,
    h: f64,
) -> SVector<f64, N> {
    let k1 = f(t, x);
    let k2 = f(t + 0.5 * h, &(x + k1 * (0.5 * h)));
    let k3 = f(t + 0.5 * h, &(x + k2 * (0.5 * h)));
    let k4 = f(t + h, &(x + k3 * h));
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

/// `n` RK4 sub-steps covering [t, t + dt].
#[inline]
pub fn rk4_substeps<const N: usize>(
    f: &mut impl FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    t: f64,
    x: &SVector<f64, N>,
    dt: f64,
    n: usize,
) -> SVector<f64, N> {
    let n = n.max(1);
    let h = dt / n as f64;
    let mut y = *x;
    for i in 0..n {
        y = rk4_step(f, t + i as f64 * h, &y, h);
    }
    y
}

// Dormand-Prince 5(4) tableau (Dormand & Prince 1980; Hairer, Nørsett & Wanner,
// Solving ODEs I, Table 5.2).
const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// 5th-order weights (= last row of A: the FSAL property).
const B5: [f64; 7] = [
    35.0 / 384.0,
    0.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
    0.0,
];
/// Error weights b5 − b4.
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];
/// Dense-output polynomial coefficients: y(t + θh) = y + h Σ_i k_i Σ_j P[i][j] θ^(j+1)
/// (Shampine's continuous extension as used by Hairer's DOPRI5 and SciPy's RK45).
const P: [[f64; 4]; 7] = [
    [
        1.0,
        -8048581381.0 / 2820520608.0,
        8663915743.0 / 2820520608.0,
        -12715105075.0 / 11282082432.0,
    ],
    [0.0, 0.0, 0.0, 0.0],
    [
        0.0,
        131558114200.0 / 32700410799.0,
        -68118460800.0 / 10900136933.0,
        87487479700.0 / 32700410799.0,
    ],
    [
        0.0,
        -1754552775.0 / 470086768.0,
        14199869525.0 / 1410260304.0,
        -10690763975.0 / 1880347072.0,
    ],
    [
        0.0,
        127303824393.0 / 49829197408.0,
        -318862633887.0 / 49829197408.0,
        701980252875.0 / 199316789632.0,
    ],
    [
        0.0,
        -282668133.0 / 205662961.0,
        2019193451.0 / 616988883.0,
        -1453857185.0 / 822651844.0,
    ],
    [
        0.0,
        40617522.0 / 29380423.0,
        -110615467.0 / 29380423.0,
        69997945.0 / 29380423.0,
    ],
];

/// Settings of the adaptive integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dp54Settings {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: f64,
    /// Largest step (s); also the first step tried.
    pub h_max: f64,
    /// Smallest step before giving up (s).
    pub h_min: f64,
}

impl Default for Dp54Settings {
    fn default() -> Self {
        Self {
            rtol: 1e-9,
            atol: 1e-12,
            h_max: 1e-2,
            h_min: 1e-12,
        }
    }
}

/// One accepted step with what dense output needs.
#[derive(Debug, Clone, Copy)]
pub struct Dp54Step<const N: usize> {
    /// Start time of the step.
    pub t0: f64,
    /// Step size.
    pub h: f64,
    /// State at t0.
    pub y0: SVector<f64, N>,
    /// Stage derivatives k1..k7.
    pub k: [SVector<f64, N>; 7],
}

impl<const N: usize> Dp54Step<N> {
    /// State at t in [t0, t0 + h] from the continuous extension (4th order).
    pub fn dense(&self, t: f64) -> SVector<f64, N> {
        let th = ((t - self.t0) / self.h).clamp(0.0, 1.0);
        let pw = [th, th * th, th * th * th, th * th * th * th];
        let mut y = self.y0;
        for (i, k) in self.k.iter().enumerate() {
            let w: f64 = (0..4).map(|j| P[i][j] * pw[j]).sum();
            if w != 0.0 {
                y += k * (self.h * w);
            }
        }
        y
    }

    /// End time t0 + h.
    pub fn t1(&self) -> f64 {
        self.t0 + self.h
    }
}

/// Why an adaptive integration stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntegrateError {
    /// The step size fell below `h_min`: the problem is too stiff or singular.
    #[error("step size underflow at t = {t}")]
    StepUnderflow {
        /// Time reached.
        t: f64,
    },
    /// The state became NaN or infinite.
    #[error("non-finite state at t = {t}")]
    NonFinite {
        /// Time reached.
        t: f64,
    },
}

/// Adaptive Dormand-Prince 5(4) integrator state.
#[derive(Debug, Clone)]
pub struct Dp54 {
    /// Tolerances and step limits.
    pub settings: Dp54Settings,
    h: f64,
    /// Accepted steps so far.
    pub accepted: usize,
    /// Rejected steps so far.
    pub rejected: usize,
}

impl Dp54 {
    /// New integrator with the given settings.
    pub fn new(settings: Dp54Settings) -> Self {
        Self {
            h: settings.h_max,
            settings,
            accepted: 0,
            rejected: 0,
        }
    }

    /// Advance from (t, y) to `t_end` exactly, calling `on_step` after every
    /// accepted step (for dense output). Returns y(t_end).
    pub fn integrate<const N: usize>(
        &mut self,
        f: &mut impl FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
        t: f64,
        y: &SVector<f64, N>,
        t_end: f64,
        mut on_step: impl FnMut(&Dp54Step<N>),
    ) -> Result<SVector<f64, N>, IntegrateError> {
        let s = self.settings;
        let mut t = t;
        let mut y = *y;
        let mut k1 = f(t, &y);
        while t < t_end {
            let last = t + self.h >= t_end - 1e-15 * t_end.abs().max(1.0);
            let h = if last { t_end - t } else { self.h };
            let mut k = [k1; 7];
            for i in 1..7 {
                let mut yi = y;
                for (j, kj) in k.iter().enumerate().take(i) {
                    if A[i][j] != 0.0 {
                        yi += kj * (h * A[i][j]);
                    }
                }
                k[i] = f(t + C[i] * h, &yi);
            }
            let mut y5 = y;
            let mut err_v = SVector::<f64, N>::zeros();
            for i in 0..7 {
                if B5[i] != 0.0 {
                    y5 += k[i] * (h * B5[i]);
                }
                err_v += k[i] * (h * E[i]);
            }
            let mut err = 0.0;
            for i in 0..N {
                let sc = s.atol + s.rtol * y[i].abs().max(y5[i].abs());
                err += (err_v[i] / sc).powi(2);
            }
            let err = (err / N as f64).sqrt();
            if !err.is_finite() {
                return Err(IntegrateError::NonFinite { t });
            }
            if err <= 1.0 {
                on_step(&Dp54Step { t0: t, h, y0: y, k });
                t = if last { t_end } else { t + h };
                y = y5;
                k1 = k[6];
                self.accepted += 1;
                let fac = if err == 0.0 {
                    5.0
                } else {
                    (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
                };
                if !last {
                    self.h = (h * fac).min(s.h_max);
                }
            } else {
                self.rejected += 1;
                self.h = h * (0.9 * err.powf(-0.2)).clamp(0.1, 1.0);
                if self.h < s.h_min {
                    return Err(IntegrateError::StepUnderflow { t });
                }
            }
        }
        Ok(y)
    }
}
