//! The feedback law a simulator drives: the interface between the
//! controllers and the simulator, so that neither depends on the other for it.

use nalgebra::SVector;

/// What a policy knows besides time and state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyContext {
    /// Time since the last event (or since the start) \[s\].
    pub time_since_event: f64,
    /// Number of events so far.
    pub events: usize,
}

/// A feedback law: state and time in, controls out.
pub trait Policy<const NX: usize, const NU: usize> {
    /// The control to hold from time `t` at state `x`.
    fn control(&mut self, t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU>;

    /// For a sampled policy, the time since the last event at which it wants
    /// its next sample after `time_since_event` (the simulator then holds the
    /// control between samples, splits its steps at the sample times, and
    /// samples again right after every event). `None` (the default): the
    /// policy is evaluated at the start of every simulator step.
    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        let _ = time_since_event;
        None
    }
}
