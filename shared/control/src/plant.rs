//! The plant below the loop: the actuator clamp, the simulated plant
//! (2.19) and its disturbance, and [`SimAxis`], the simulated axis as a
//! [`Stage`]: the in-process chain, the plant process' simulation bridge
//! and the gate's last line of defence all use these, once.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use slosh_model::dynamics::Mismatch;
use slosh_model::{Input, Params, Plant, PlantOptions, State, Q4};
use slosh_scenario::Scenario;

use crate::chain::Stage;
use crate::ControlError;

/// The actuator: non-finite components become 0, the rest saturate at ±bound.
#[inline]
pub fn actuator(u: Input, bound: f64) -> Input {
    u.map(|v| {
        if v.is_finite() {
            v.clamp(-bound, bound)
        } else {
            0.0
        }
    })
}

/// The simulated plant: nonlinear (2.19) with the scenario's mismatch option.
#[derive(Debug, Clone)]
pub struct PlantSim {
    plant: Plant,
    x: State,
    k: u64,
    dt: f64,
    substeps: usize,
    u_bound: f64,
}

impl PlantSim {
    /// At rest at the scenario's start position.
    pub fn new(scenario: &Scenario, params: &Params) -> Self {
        let options = PlantOptions {
            mismatch: scenario.disturbance.mismatch.then(Mismatch::default),
        };
        let mut x = State::zeros();
        x[2] = scenario.start.x;
        x[3] = scenario.start.y;
        Self {
            plant: Plant {
                params: *params,
                options,
            },
            x,
            k: 0,
            dt: 1.0 / scenario.loop_.rate_hz,
            substeps: scenario.loop_.plant_substeps.max(1),
            u_bound: scenario.limits.u_hard(),
        }
    }

    /// Current state x_k.
    pub fn state(&self) -> State {
        self.x
    }

    /// Overwrite the state (tests, restarts).
    pub fn set_state(&mut self, x: State) {
        self.x = x;
    }

    /// Cycle index k of the current state.
    pub fn cycle(&self) -> u64 {
        self.k
    }

    /// Time t_k = k·dt of the current state.
    pub fn time(&self) -> f64 {
        self.k as f64 * self.dt
    }

    /// Measured q = [x1, y1, x0, y0].
    pub fn measure(&self) -> Q4 {
        self.x.fixed_rows::<4>(0).into_owned()
    }

    /// Advance one period with command u (through the actuator) and lumped D.
    pub fn step(&mut self, u: Input, d: Q4) {
        let u = actuator(u, self.u_bound);
        let t = self.time();
        let plant = self.plant;
        let mut f = |tt: f64, x: &State| plant.deriv(tt, x, &u, &d);
        self.x = slosh_model::integrate::rk4_substeps(&mut f, t, &self.x, self.dt, self.substeps);
        self.k += 1;
    }
}

/// Band-limited white noise: i.i.d. normal input-acceleration disturbance w
/// (σ per axis) held for 1/(2·band) s, entering as the lumped D = −J w, so
/// the plant sees the container acceleration u + w. Random access: the value
/// of hold interval j comes from a ChaCha8 stream (seed, j), so `sample(k)` is
/// the same whatever order it is called in.
#[derive(Debug, Clone)]
pub struct WhiteNoise {
    seed: u64,
    normal: Option<Normal<f64>>,
    hold_cycles: u64,
    cached: Option<(u64, Q4)>,
}

impl WhiteNoise {
    /// From the scenario's disturbance settings at control rate `rate_hz`.
    pub fn new(
        d: &slosh_scenario::Disturbance,
        rate_hz: f64,
        seed: u64,
    ) -> Result<Self, ControlError> {
        if !d.sigma.is_finite() || d.sigma < 0.0 {
            return Err(ControlError::config(
                "disturbance.sigma",
                format!("must be finite and >= 0, got {}", d.sigma),
            ));
        }
        if !d.band_hz.is_finite() || d.band_hz <= 0.0 {
            return Err(ControlError::config(
                "disturbance.band_hz",
                format!("must be finite and > 0, got {}", d.band_hz),
            ));
        }
        let hold_cycles = (rate_hz / (2.0 * d.band_hz)).round().max(1.0) as u64;
        let normal = if d.sigma > 0.0 {
            Some(
                Normal::new(0.0, d.sigma)
                    .map_err(|e| ControlError::config("disturbance.sigma", e.to_string()))?,
            )
        } else {
            None
        };
        Ok(Self {
            seed,
            normal,
            hold_cycles,
            cached: None,
        })
    }

    /// Cycles each value is held.
    pub fn hold_cycles(&self) -> u64 {
        self.hold_cycles
    }

    /// The input-acceleration noise w of cycle k (m/s²).
    pub fn sample_input(&mut self, k: u64) -> Input {
        let d = self.sample(k);
        Input::new(d[2], d[3])
    }

    /// The lumped D of cycle k.
    pub fn sample(&mut self, k: u64) -> Q4 {
        let Some(normal) = self.normal else {
            return Q4::zeros();
        };
        let j = k / self.hold_cycles;
        if let Some((cj, d)) = self.cached {
            if cj == j {
                return d;
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(j);
        let wx = normal.sample(&mut rng);
        let wy = normal.sample(&mut rng);
        // D = −J w with J = [−I; I]: M q̈ = J(u + w) − C q̇ − G.
        let d = Q4::new(wx, wy, -wx, -wy);
        self.cached = Some((j, d));
        d
    }
}

/// The simulated axis: the plant and its disturbance, stepped as one
/// stage. Given the actuation of cycle k it applies it over [t_k, t_{k+1}]
/// with d_k and answers the measurement q_{k+1}.
#[derive(Debug, Clone)]
pub struct SimAxis {
    /// The plant.
    pub plant: PlantSim,
    /// Its disturbance.
    pub noise: WhiteNoise,
}

impl Stage for SimAxis {
    type In<'a> = Input;
    type Out = Q4;

    #[inline]
    fn step(&mut self, k: u64, u: Input) -> Q4 {
        let d = self.noise.sample(k);
        self.plant.step(u, d);
        self.plant.measure()
    }
}
