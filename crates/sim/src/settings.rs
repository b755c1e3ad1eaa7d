//! The simulator's settings.

use hybrid_core::InvalidSetting;
use serde::Serialize;

use crate::Error;

/// Simulator settings.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Step \[s\], default 1e-3.
    pub dt: f64,
    /// Event location tolerance \[s\], default 1e-10.
    pub event_tolerance: f64,
    /// Stop with a failure when no event happened for this long \[s\], default 2.0.
    /// (Not a failure for systems without events: set it to infinity.)
    pub max_time_without_event: f64,
    /// Record the state, control and outputs at every step (default true);
    /// false keeps only the events, the outcome and the integrals (for sweeps).
    pub record: bool,
    /// End a run when the model's physical limits are broken for longer
    /// than their grace ([`SimulationModel::limit_violation`](hybrid_core::SimulationModel::limit_violation),
    /// [`Outcome::Violated`](crate::Outcome::Violated)), default true; false simulates the model as it
    /// is, whatever it asks of the machine (for the biped: a pinned foot
    /// that may pull on the ground, joints without stops), and only falls
    /// end a run.
    pub physical_limits: bool,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self { dt: 1e-3, event_tolerance: 1e-10, max_time_without_event: 2.0, record: true, physical_limits: true }
    }
}

impl SimSettings {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), Error> {
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 0.1) {
            return Err(InvalidSetting { name: "dt", value: self.dt, reason: "must be in (0, 0.1] s" }.into());
        }
        if !(self.event_tolerance > 0.0 && self.event_tolerance < self.dt) {
            return Err(InvalidSetting {
                name: "event_tolerance",
                value: self.event_tolerance,
                reason: "must be in (0, dt) s",
            }
            .into());
        }
        if !(self.max_time_without_event > 0.0) {
            return Err(InvalidSetting {
                name: "max_time_without_event",
                value: self.max_time_without_event,
                reason: "must be > 0 s (may be infinite)",
            }
            .into());
        }
        Ok(())
    }
}
