//! The liquid on a real rig is not measured by the drive: its encoders
//! give the container only. This virtual sensor predicts [x1, y1] with the
//! nonlinear model (2.19) driven by the applied container acceleration,
//! with the container's own states taken from the encoders each cycle.

use slosh_control::plant::actuator;
use slosh_model::{integrate::rk4_substeps, Input, Params, Plant, State, Q4};

/// The model-based sloshing estimate.
#[derive(Debug, Clone)]
pub struct VirtualLiquid {
    plant: Plant,
    x: State,
    dt: f64,
    substeps: usize,
    u_bound: f64,
}

impl VirtualLiquid {
    /// The liquid at rest in a container at rest at `start`.
    pub fn new(params: Params, start: [f64; 2], dt: f64, substeps: usize, u_bound: f64) -> Self {
        let mut x = State::zeros();
        x[2] = start[0];
        x[3] = start[1];
        Self {
            plant: Plant::new(params),
            x,
            dt,
            substeps: substeps.max(1),
            u_bound,
        }
    }

    /// The container's measured x position and velocity.
    pub fn correct_x(&mut self, x0: f64, v0: f64) {
        self.x[2] = x0;
        self.x[6] = v0;
    }

    /// Predict over one period under input `u` (through the actuator).
    pub fn predict(&mut self, u: Input) {
        let u = actuator(u, self.u_bound);
        let plant = self.plant;
        let d = Q4::zeros();
        let mut f = |t: f64, x: &State| plant.deriv(t, x, &u, &d);
        self.x = rk4_substeps(&mut f, 0.0, &self.x, self.dt, self.substeps);
    }

    /// q = [x1, y1, x0, y0].
    pub fn q(&self) -> Q4 {
        self.x.fixed_rows::<4>(0).into_owned()
    }

    /// The whole state.
    pub fn state(&self) -> State {
        self.x
    }
}
