//! A policy sampled on a grid and held between samples.

use hybrid_core::{Policy, PolicyContext};
use nalgebra::SVector;

/// Samples an inner policy every `period` seconds, counted from the last
/// event (impact), with the control held in between (the simulator splits
/// its steps at the sample times, see [`hybrid_core::Policy::next_sample`]).
///
/// The local models of DDP are optimal for the discrete system whose control
/// is held over each grid step `dt = T/N` from the impact; sampled at that
/// rate from each impact, the local-model controller applies exactly the law
/// the models were computed for. Evaluated at every 1 ms simulator step
/// instead, a state between two grid points is "corrected" by `K (x - x_bar_k)`
/// for the motion along the orbit itself, which with DDP's stiff gains is a
/// large spurious torque.
#[derive(Debug, Clone)]
pub struct SampleHold<P> {
    /// The policy sampled.
    pub inner: P,
    /// Sampling period \[s\].
    pub period: f64,
}

impl<P> SampleHold<P> {
    /// Samples `inner` every `period` seconds from each event.
    pub fn new(inner: P, period: f64) -> Self {
        Self { inner, period }
    }
}

impl<P: Policy<NX, NU>, const NX: usize, const NU: usize> Policy<NX, NU> for SampleHold<P> {
    fn control(&mut self, t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        self.inner.control(t, x, ctx)
    }

    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        Some(next_grid_sample(time_since_event, self.period))
    }
}

/// The first multiple of `period` after `time_since_event` (a sample
/// exactly on the grid, to 1e-9 of a period, counts as taken).
pub(crate) fn next_grid_sample(time_since_event: f64, period: f64) -> f64 {
    ((time_since_event / period + 1e-9).floor() + 1.0) * period
}
