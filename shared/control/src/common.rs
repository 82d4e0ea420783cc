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

/// Bumpless transfer by a fading offset: after a swap the law's output
/// differs from what was applied by Δ; Δ is added to its outputs and decays
/// as exp(−t/τ), so the applied command is continuous and converges to the law.
#[derive(Debug, Clone, Copy, Default)]
pub struct FadeOffset {
    offset: Input,
}

/// Decay time of the offset (s).
pub const FADE_TAU: f64 = 0.05;

impl FadeOffset {
    /// Start fading `offset` (added to the following commands, decaying
    /// from the next one on); a non-finite offset is dropped.
    pub fn start(&mut self, offset: Input) {
        self.offset = if offset.iter().all(|v| v.is_finite()) {
            offset
        } else {
            Input::zeros()
        };
    }

    /// Apply to the law's raw command for this cycle.
    #[inline]
    pub fn apply(&mut self, u_law: Input, dt: f64) -> Input {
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
