//! The reference point a tracking controller and the safety filter consume
//! each cycle, and the trait every planned trajectory implements. Lives here
//! so slosh-control does not depend on the planner.

use serde::{Deserialize, Serialize};

use crate::dynamics::{Input, Q4};

/// Everything a controller needs from the plan at one instant (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RefPoint {
    /// Time on the plan (s).
    pub t: f64,
    /// q_r = [x1, y1, x0, y0] (m).
    pub q: Q4,
    /// q̇_r (m/s).
    pub dq: Q4,
    /// q̈_r (m/s²).
    pub ddq: Q4,
    /// Feed-forward input u_r = q̈0_r (m/s²).
    pub u: Input,
    /// Planned maximum sloshing height η̄_r (m).
    pub eta: f64,
}

/// A reference that can be evaluated at any time, cheaply and without
/// allocation. Before the start it holds the start, after t_f the goal.
pub trait Reference {
    /// Evaluate at time `t` (s since the start of the move).
    fn at(&self, t: f64) -> RefPoint;
    /// Duration of the move t_f (s).
    fn duration(&self) -> f64;
}

/// A constant reference: hold still at container position (x0, y0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// Container position held (m).
    pub x0: f64,
    /// Container position held (m).
    pub y0: f64,
}

impl Reference for Hold {
    fn at(&self, t: f64) -> RefPoint {
        RefPoint {
            t,
            q: Q4::new(0.0, 0.0, self.x0, self.y0),
            ..Default::default()
        }
    }
    fn duration(&self) -> f64 {
        0.0
    }
}
