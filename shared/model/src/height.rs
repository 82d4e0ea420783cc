//! Sloshing heights: the maximum η̄ (2.16) and the wall heights (2.18).

use crate::params::Params;

/// Maximum sloshing height η̄ = ξ11² h m1/(m_F R) · sqrt(x1² + y1²) (2.16), m.
#[inline]
pub fn eta_bar(p: &Params, x1: f64, y1: f64) -> f64 {
    p.eta_gain * x1.hypot(y1)
}

/// Wall heights (η_x, η_y) at (R, 0) and (R, π/2) (2.18), m.
#[inline]
pub fn wall_heights(p: &Params, x1: f64, y1: f64) -> (f64, f64) {
    (p.eta_gain * x1, p.eta_gain * y1)
}

/// Sloshing-mass radius that gives a sloshing height η̄ (inverse of (2.16)).
#[inline]
pub fn radius_for_eta(p: &Params, eta: f64) -> f64 {
    eta / p.eta_gain
}
