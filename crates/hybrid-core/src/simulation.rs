//! Optional hooks a model offers to a simulator: external forces, failure
//! detection, event reports and recorded outputs. The `sim` crate drives any
//! [`SimulationModel`]; the defaults make every [`HybridSystem`] one.

use nalgebra::SVector;

use crate::HybridSystem;

/// What a model reports about one event (impact) at the pre-event state.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EventReport {
    /// The impulse of the event, if the model has one (e.g. the ground impulse on the foot).
    pub impulse: Vec<f64>,
    /// Named violations of the event's admissibility conditions (empty: admissible).
    pub violations: Vec<&'static str>,
    /// Displacement of the model's reference frame at the event (for a walker:
    /// the new stance foot in the old step frame), used to track world positions.
    pub frame_shift: [f64; 2],
}

/// What a simulator does when it finds the state past the guard surface
/// (`g(x) < 0` with [`HybridSystem::guard_enabled`] true) without having
/// located a downward crossing: the guard was disabled while it crossed
/// (e.g. a walker's swing foot passing under the ground while behind the
/// stance foot, then moving ahead), the state started below the surface, or
/// it sank into it right after an event. An event is never lost silently:
/// the run either ends or takes the event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Penetration {
    /// End the run with `sim::Outcome::Penetration` (the default).
    #[default]
    Fail,
    /// Take the event at the moment the guard became enabled (or at once,
    /// if it already was): the reset is applied to the state there.
    Event,
}

/// A [`HybridSystem`] that a simulator can drive with disturbances, stop when
/// it fails, and record outputs of.
pub trait SimulationModel<const NX: usize, const NU: usize>: HybridSystem<NX, NU> {
    /// The flow under an external force `force` (model-defined meaning, e.g.
    /// a horizontal and vertical force on the hip). Default: the force is ignored.
    fn forced_flow(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, force: &[f64; 2]) -> SVector<f64, NX> {
        let _ = force;
        self.flow(x, u)
    }

    /// The control that reaches the plant when `u` is commanded: the
    /// actuators' limits (saturation). A simulator applies it to whatever a
    /// policy commands, so the limits belong to the model, not to a
    /// controller. Default: no limits, `u` itself.
    fn saturate(&self, u: &SVector<f64, NU>) -> SVector<f64, NU> {
        *u
    }

    /// What to do when the state is found past the guard surface without a
    /// located crossing ([`Penetration`]). Default: [`Penetration::Fail`].
    fn penetration(&self) -> Penetration {
        Penetration::Fail
    }

    /// The named reason of a penetration that ends a run. Default: generic.
    fn penetration_reason(&self) -> &'static str {
        "the state penetrated the guard surface with the guard enabled and no located crossing"
    }

    /// The reason the state is a failure (a fall), if it is one. Default: none.
    fn failure(&self, x: &SVector<f64, NX>) -> Option<&'static str> {
        let _ = x;
        None
    }

    /// The guard value and the failure reason of one state together (the
    /// simulator needs both after every step). Default: [`HybridSystem::guard`]
    /// and [`Self::failure`]; override it when the two share work (the
    /// biped's share the sines and cosines of its angles).
    fn guard_and_failure(&self, x: &SVector<f64, NX>) -> (f64, Option<&'static str>) {
        (self.guard(x), self.failure(x))
    }

    /// The report of an event at the pre-event state `x_minus`. Default: empty.
    fn event_report(&self, x_minus: &SVector<f64, NX>) -> EventReport {
        let _ = x_minus;
        EventReport::default()
    }

    /// Names of the outputs [`Self::outputs`] writes.
    fn output_names(&self) -> &'static [&'static str] {
        &[]
    }

    /// Outputs to record at `(x, u)` under the external force `force`, one per name.
    fn outputs(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, force: &[f64; 2], out: &mut [f64]) {
        let _ = (x, u, force, out);
    }
}
