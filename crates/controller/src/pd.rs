//! The PD servo of the paper's comparison.

use hybrid_core::{Policy, PolicyContext};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// How the PD servo's reference is timed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceTiming {
    /// `tau = t mod period`: the optimal trajectory as a function of the
    /// clock, started on the orbit at `t = 0` (the plain reading of "a stiff
    /// PD controller to track the optimal trajectory"). A disturbance that
    /// delays or advances the step is not forgiven.
    Clock {
        /// The period of the reference \[s\].
        period: f64,
    },
    /// `tau` = the time since the last impact: the reference restarts at
    /// each impact, so the servo re-synchronises with the robot every step.
    SinceImpact,
}

/// The PD servo baseline: `u = [u_ref(tau)] + Kp (q_ref(tau) - q) + Kd (qdot_ref(tau) - qdot)`
/// on every joint, `tau` per [`ReferenceTiming`], the reference linearly
/// interpolated on its grid and held at its end.
#[derive(Debug, Clone)]
pub struct PdServo<const NQ: usize, const NX: usize, const NU: usize> {
    /// Grid step of the reference \[s\].
    pub dt: f64,
    /// Reference states on the grid.
    pub states: Vec<SVector<f64, NX>>,
    /// Reference torques on the grid (used when `feedforward`).
    pub controls: Vec<SVector<f64, NU>>,
    /// Proportional gain, default 1000.
    pub kp: f64,
    /// Derivative gain, default 10.
    pub kd: f64,
    /// Add the reference torque (`pd+ff`).
    pub feedforward: bool,
    /// How `tau` is timed.
    pub timing: ReferenceTiming,
}

impl<const NQ: usize, const NX: usize, const NU: usize> PdServo<NQ, NX, NU> {
    /// The reference at `tau`.
    pub fn reference(&self, tau: f64) -> (SVector<f64, NX>, SVector<f64, NU>) {
        let n = self.states.len() - 1;
        let s = (tau / self.dt).max(0.0);
        let k = (s.floor() as usize).min(n);
        if k >= n {
            return (self.states[n], *self.controls.last().expect("a reference has controls"));
        }
        let a = s - k as f64;
        let x = self.states[k] * (1.0 - a) + self.states[k + 1] * a;
        let u = self.controls[k.min(self.controls.len() - 1)];
        (x, u)
    }
}

impl<const NQ: usize, const NX: usize, const NU: usize> Policy<NX, NU> for PdServo<NQ, NX, NU> {
    fn control(&mut self, t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        let tau = match self.timing {
            ReferenceTiming::Clock { period } => t.rem_euclid(period),
            ReferenceTiming::SinceImpact => ctx.time_since_event,
        };
        let (xr, ur) = self.reference(tau);
        let mut u = if self.feedforward { ur } else { SVector::zeros() };
        for i in 0..NU.min(NQ) {
            u[i] += self.kp * (xr[i] - x[i]) + self.kd * (xr[NQ + i] - x[NQ + i]);
        }
        u
    }
}
