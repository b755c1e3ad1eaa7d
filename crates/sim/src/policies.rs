//! Simple policies: zero control, an open-loop sequence, a linear feedback.

use nalgebra::SVector;

use crate::{Policy, PolicyContext};

/// Zero control (a passive system).
#[derive(Debug, Clone, Copy, Default)]
pub struct ZeroControl;

impl<const NX: usize, const NU: usize> Policy<NX, NU> for ZeroControl {
    fn control(&mut self, _t: f64, _x: &SVector<f64, NX>, _ctx: &PolicyContext) -> SVector<f64, NU> {
        SVector::zeros()
    }
}

/// An open-loop control sequence, `u_k` held on `[k dt, (k+1) dt)`; the last
/// one is held after the end.
#[derive(Debug, Clone)]
pub struct OpenLoop<const NU: usize> {
    /// Interval of the sequence \[s\].
    pub dt: f64,
    /// The controls.
    pub controls: Vec<SVector<f64, NU>>,
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> for OpenLoop<NU> {
    fn control(&mut self, t: f64, _x: &SVector<f64, NX>, _ctx: &PolicyContext) -> SVector<f64, NU> {
        let k = ((t / self.dt + 1e-9).floor() as usize).min(self.controls.len().saturating_sub(1));
        self.controls.get(k).copied().unwrap_or_else(SVector::zeros)
    }
}

/// A linear feedback `u = u_ref - K (x - x_ref)`.
#[derive(Debug, Clone)]
pub struct LinearFeedback<const NX: usize, const NU: usize> {
    /// Reference state.
    pub x_ref: SVector<f64, NX>,
    /// Feedforward control.
    pub u_ref: SVector<f64, NU>,
    /// Gain.
    pub gain: nalgebra::SMatrix<f64, NU, NX>,
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> for LinearFeedback<NX, NU> {
    fn control(&mut self, _t: f64, x: &SVector<f64, NX>, _ctx: &PolicyContext) -> SVector<f64, NU> {
        self.u_ref - self.gain * (x - self.x_ref)
    }
}
