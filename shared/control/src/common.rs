//! Small pieces the controllers share.

use slosh_model::Input;

/// sgn(s) (sgn(0) = 0), or sat(s/φ) inside a boundary layer φ > 0.
#[inline]
pub fn switch(s: f64, phi: f64) -> f64 {
    if phi > 0.0 {
        (s / phi).clamp(-1.0, 1.0)
    } else if s > 0.0 {
        1.0
    } else if s < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Bumpless transfer by a fading offset: after a swap the law's first
/// command u₀ differs from the applied u_prev by Δ; Δ is added and decays
/// as exp(−t/τ), so the applied command is continuous and converges to the law.
#[derive(Debug, Clone, Copy, Default)]
pub struct FadeOffset {
    offset: Input,
    armed: Option<Input>,
}

/// Decay time of the offset (s).
pub const FADE_TAU: f64 = 0.05;

impl FadeOffset {
    /// Ask for the next command to equal `u_prev`.
    pub fn arm(&mut self, u_prev: Input) {
        self.armed = Some(u_prev);
    }

    /// Apply to the law's raw command for this cycle.
    #[inline]
    pub fn apply(&mut self, u_law: Input, dt: f64) -> Input {
        if let Some(u_prev) = self.armed.take() {
            let d = u_prev - u_law;
            self.offset = if d.iter().all(|v| v.is_finite()) {
                d
            } else {
                Input::zeros()
            };
            return u_law + self.offset;
        }
        if self.offset != Input::zeros() {
            self.offset *= (-dt / FADE_TAU).exp();
            if self.offset.amax() < 1e-12 {
                self.offset = Input::zeros();
            }
        }
        u_law + self.offset
    }
}

pub(crate) fn check_pos4(field: &'static str, v: &[f64; 4]) -> Result<(), crate::ControlError> {
    if v.iter().any(|x| !x.is_finite() || *x <= 0.0) {
        return Err(crate::ControlError::config(
            field,
            format!("every entry must be finite and > 0, got {v:?}"),
        ));
    }
    Ok(())
}

pub(crate) fn check_nonneg(field: &'static str, v: f64) -> Result<(), crate::ControlError> {
    if !v.is_finite() || v < 0.0 {
        return Err(crate::ControlError::config(
            field,
            format!("must be finite and >= 0, got {v}"),
        ));
    }
    Ok(())
}
