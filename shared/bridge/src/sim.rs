//! The simulated axis: the nonlinear model (2.19) integrated with the same
//! RK4 sub-steps and the same seeded disturbance as `slosh sim`, so
//! lockstep reproduces it.

use std::time::Duration;

use slosh_control::chain::Stage;
use slosh_control::SimAxis;
use slosh_model::{Input, State, Q4};

use crate::{BridgeError, BridgeKind, Fault, LiquidSource, ServoBridge};

/// The simulation behind the bridge interface.
pub struct SimBridge {
    axis: SimAxis,
}

impl SimBridge {
    /// The simulated axis the in-process chain steps.
    pub fn new(axis: SimAxis) -> Self {
        Self { axis }
    }
}

impl ServoBridge for SimBridge {
    fn kind(&self) -> BridgeKind {
        BridgeKind::Sim
    }

    fn liquid(&self) -> LiquidSource {
        LiquidSource::Simulated
    }

    fn prepare(&mut self) -> Result<(), BridgeError> {
        Ok(())
    }

    fn enable(&mut self) -> Result<(), BridgeError> {
        Ok(())
    }

    #[inline]
    fn measure(&mut self, _late: Option<Duration>) -> Q4 {
        // The model's periods are exact.
        self.axis.plant.measure()
    }

    #[inline]
    fn apply(&mut self, k: u64, u: Input) {
        // The chain's plant stage: d_k from the seeded noise, then the RK4
        // sub-steps through the actuator saturation.
        let _ = self.axis.step(k, u);
    }

    #[inline]
    fn state(&self) -> State {
        self.axis.plant.state()
    }

    #[inline]
    fn container_velocity(&self) -> [f64; 2] {
        let x = self.axis.plant.state();
        [x[6], x[7]]
    }

    fn fault(&self) -> Option<Fault> {
        None
    }

    fn disable(&mut self) {}
}
