//! Physical parameters of the first sloshing mode, derived from geometry and
//! liquid properties (thesis (2.1)-(2.4), (2.16), Table 4.1).

use serde::{Deserialize, Serialize};

/// Geometry and liquid as a user describes them; all SI units.
///
/// Defaults are thesis Table 4.1 (water in a 50 mm radius cylinder filled to
/// 70 mm) with the table's damping override ζ1 = 0.0042.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Container radius R (m).
    pub radius: f64,
    /// Liquid fill height h (m).
    pub fill_height: f64,
    /// Gravity g (m/s²).
    pub g: f64,
    /// Liquid density ρ (kg/m³).
    pub density: f64,
    /// Kinematic viscosity ν (m²/s).
    pub viscosity: f64,
    /// Nonlinear spring coefficient α (dimensionless, (2.9)).
    pub alpha: f64,
    /// Spring exponent w of (2.9); the equations (2.11) are written for w = 2.
    pub w: f64,
    /// First root of J1' (ξ11 = 1.841 for the first mode).
    pub xi11: f64,
    /// Damping ratio in use instead of (2.4); `None` uses (2.4).
    pub zeta_override: Option<f64>,
    /// Height of the container wall above the bottom (m), if known: then
    /// η̄ max must fit in the free board above the liquid.
    pub wall_height: Option<f64>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            radius: 0.05,
            fill_height: 0.07,
            g: 9.81,
            density: 997.0,
            viscosity: 1e-6,
            alpha: 0.58,
            w: 2.0,
            xi11: 1.841,
            zeta_override: Some(0.0042),
            wall_height: None,
        }
    }
}

/// A parameter that cannot describe a physical container.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ParamError {
    /// Name of the offending field, as in the scenario file.
    pub field: &'static str,
    /// Why it was refused, with the value.
    pub reason: String,
}

impl ParamError {
    pub(crate) fn new(field: &'static str, reason: impl Into<String>) -> Self {
        Self {
            field,
            reason: reason.into(),
        }
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), ParamError> {
    if !v.is_finite() {
        return Err(ParamError::new(field, format!("must be finite, got {v}")));
    }
    if v <= 0.0 {
        return Err(ParamError::new(field, format!("must be > 0, got {v}")));
    }
    Ok(())
}

/// Derived parameters of mode n = 1, the constants the equations use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Container radius R (m).
    pub radius: f64,
    /// Fill height h (m).
    pub fill_height: f64,
    /// Gravity (m/s²).
    pub g: f64,
    /// Total liquid mass m_F = ρπR²h (kg).
    pub m_f: f64,
    /// First sloshing mass m1 (2.2) (kg).
    pub m1: f64,
    /// Natural frequency ω1 (2.3) (rad/s).
    pub omega1: f64,
    /// Damping ratio in use (override or (2.4)).
    pub zeta1: f64,
    /// Damping ratio of (2.4), whatever is in use.
    pub zeta1_eq24: f64,
    /// β = ω1⁴/g² (1/m²).
    pub beta: f64,
    /// Nonlinear spring coefficient α over R² (1/m²), as it appears in (2.11).
    pub alpha_over_r2: f64,
    /// Height gain of (2.16): η̄ = eta_gain · r1, eta_gain = ξ11² h m1 / (m_F R).
    pub eta_gain: f64,
}

impl Params {
    /// Validate a configuration and derive the mode-1 constants.
    pub fn from_config(c: &ModelConfig) -> Result<Self, ParamError> {
        positive("radius", c.radius)?;
        positive("fill_height", c.fill_height)?;
        positive("g", c.g)?;
        positive("density", c.density)?;
        positive("viscosity", c.viscosity)?;
        positive("xi11", c.xi11)?;
        if !c.alpha.is_finite() || c.alpha < 0.0 {
            return Err(ParamError::new(
                "alpha",
                format!("must be finite and >= 0, got {}", c.alpha),
            ));
        }
        if c.w != 2.0 {
            return Err(ParamError::new(
                "w",
                format!(
                    "only w = 2 (the cubic spring of eq. 2.11) is supported, got {}",
                    c.w
                ),
            ));
        }
        if c.xi11 <= 1.0 {
            return Err(ParamError::new(
                "xi11",
                format!("must be > 1 (root of J1'), got {}", c.xi11),
            ));
        }
        if let Some(z) = c.zeta_override {
            if !z.is_finite() || !(0.0..1.0).contains(&z) {
                return Err(ParamError::new(
                    "zeta_override",
                    format!("must be in [0, 1), got {z}"),
                ));
            }
        }
        if let Some(wh) = c.wall_height {
            positive("wall_height", wh)?;
            if wh <= c.fill_height {
                return Err(ParamError::new(
                    "wall_height",
                    format!("must exceed fill_height {} m, got {wh}", c.fill_height),
                ));
            }
        }
        let (r, h, g, xi) = (c.radius, c.fill_height, c.g, c.xi11);
        let th = (xi * h / r).tanh();
        let m_f = c.density * std::f64::consts::PI * r * r * h;
        let m1 = m_f * 2.0 * r / (xi * h * (xi * xi - 1.0)) * th;
        let omega1 = (g * xi / r * th).sqrt();
        let zeta1_eq24 =
            2.89 / std::f64::consts::PI * (c.viscosity / (r.powf(1.5) * g.sqrt())).sqrt();
        let zeta1 = c.zeta_override.unwrap_or(zeta1_eq24);
        let beta = omega1.powi(4) / (g * g);
        let eta_gain = xi * xi * h * m1 / (m_f * r);
        Ok(Self {
            radius: r,
            fill_height: h,
            g,
            m_f,
            m1,
            omega1,
            zeta1,
            zeta1_eq24,
            beta,
            alpha_over_r2: c.alpha / (r * r),
            eta_gain,
        })
    }

    /// Ratio m1 / m_F of the sloshing mass to the liquid mass.
    pub fn m1_over_mf(&self) -> f64 {
        self.m1 / self.m_f
    }

    /// Largest η̄ max the model can mean: the first-mode wave may neither bare
    /// the bottom (η̄ < h) nor put the sloshing mass outside the wall (r1 < R);
    /// a known wall height further limits it to the free board.
    pub fn eta_max_bound(&self, wall_height: Option<f64>) -> f64 {
        let mut b = self.fill_height.min(self.eta_gain * self.radius);
        if let Some(wh) = wall_height {
            b = b.min(wh - self.fill_height);
        }
        b
    }

    /// Check a sloshing-height limit against [`Params::eta_max_bound`].
    pub fn check_eta_max(&self, eta_max: f64, wall_height: Option<f64>) -> Result<(), ParamError> {
        positive("eta_max", eta_max)?;
        let b = self.eta_max_bound(wall_height);
        if eta_max >= b {
            return Err(ParamError::new(
                "eta_max",
                format!(
                    "must be < {b:.4} m, the largest sloshing height this container can mean, got {eta_max}"
                ),
            ));
        }
        Ok(())
    }
}
