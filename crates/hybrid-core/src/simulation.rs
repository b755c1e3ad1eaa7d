//! Optional hooks a model offers to a simulator: external forces, failure
//! detection, physical limits, event reports, a moving reference frame and
//! recorded outputs.
//! The `sim` crate drives any [`SimulationModel`]; apart from the force and
//! frame types, the defaults make every [`HybridSystem`] one.

use nalgebra::SVector;

use crate::{HybridSystem, Problem};

/// What a model reports about one event (impact) at the pre-event state.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EventReport {
    /// The impulse of the event, if the model has one (e.g. the ground impulse on the foot).
    pub impulse: Vec<f64>,
    /// Named violations of the event's admissibility conditions (empty: admissible).
    pub violations: Vec<&'static str>,
}

/// A physical limit that a state and the control applied there break: what
/// a real machine could not do although the model computes it (a pinned
/// foot pulling on the ground, a knee bent backwards, a joint faster than
/// its actuator). A simulator that enforces the limits ends a run once a
/// violation of one group of limits ([`SimulationModel::limit_groups`]) has
/// lasted longer than its [`LimitViolation::grace`]
/// (`sim::Outcome::Violated`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LimitViolation {
    /// What is broken, in words ("stance foot pulling on the ground").
    pub limit: &'static str,
    /// The quantity the limit bounds, with its symbol ("f_n").
    pub quantity: &'static str,
    /// Its value at the sample.
    pub value: f64,
    /// The bound it passed.
    pub bound: f64,
    /// The unit of both ("N", "rad", "rad/s", "m", "" for a ratio).
    pub unit: &'static str,
    /// How long a violation of this limit may last before it counts \[s\]
    /// (0: at once).
    pub grace: f64,
}

impl std::fmt::Display for LimitViolation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let unit = if self.unit.is_empty() { String::new() } else { format!(" {}", self.unit) };
        write!(f, "{}: {} = {:.4}{unit} beyond its bound {}{unit}", self.limit, self.quantity, self.value, self.bound)
    }
}

/// The external force of a model without one: [`SimulationModel::Force`] of
/// a model that takes no disturbance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct NoForce;

impl std::ops::Add for NoForce {
    type Output = NoForce;
    fn add(self, _: NoForce) -> NoForce {
        NoForce
    }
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
    /// An external force on the model (a walker's: a force on its hip;
    /// [`NoForce`] for none). Forces of overlapping pushes add; the default
    /// value is no force, which the simulator integrates with the plain flow.
    type Force: Copy + Default + PartialEq + std::fmt::Debug + std::ops::Add<Output = Self::Force> + Send + Sync;

    /// Where the model's reference frame is in the world (a walker's: the
    /// stance foot; `()` for a model whose frame never moves). A run records
    /// it at every sample and event.
    type Frame: Copy + Default + PartialEq + std::fmt::Debug + Send + Sync;

    /// The flow under an external force `force`. Default: the force is ignored.
    fn forced_flow(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, force: &Self::Force) -> SVector<f64, NX> {
        let _ = force;
        self.flow(x, u)
    }

    /// The reference frame after an event at the pre-event state `x_minus`,
    /// the frame before it being `frame` (a walker's moves to the new stance
    /// foot). Default: unchanged.
    fn next_frame(&self, frame: &Self::Frame, x_minus: &SVector<f64, NX>) -> Self::Frame {
        let _ = x_minus;
        *frame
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

    /// The model's groups of physical limits, by name (a walker's: its
    /// joints' stops, its joints' speeds, its stance contact). The limits of
    /// one group count as one violation while any of them is broken (a foot
    /// pulling on the ground, then slipping: one infeasible contact); each
    /// group's violation lasts on its own. Default: none.
    fn limit_groups(&self) -> &'static [&'static str] {
        &[]
    }

    /// The limit of group `group` ([`Self::limit_groups`]) that the state
    /// `x` with the applied control `u` (after [`Self::saturate`]) under
    /// `force` breaks, if any. A simulator that enforces the limits asks at
    /// every sample and ends the run once a group has been broken without
    /// interruption for longer than the grace of its violation. Default: none.
    fn limit_violation(
        &self,
        group: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        force: &Self::Force,
    ) -> Option<LimitViolation> {
        let _ = (group, x, u, force);
        None
    }

    /// The model as it is when its frame is at `frame` in the world, for a
    /// model whose flow, guard, failures or limits depend on where it is (a
    /// walker on a ground that is not the same everywhere); `None` (the
    /// default): the model is the same everywhere. A simulator asks at the
    /// start of a run and after every event ([`Self::next_frame`]).
    fn in_frame(&self, frame: &Self::Frame) -> Option<Self>
    where
        Self: Sized,
    {
        let _ = frame;
        None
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
    fn outputs(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, force: &Self::Force, out: &mut [f64]) {
        let _ = (x, u, force, out);
    }

    /// [`Self::outputs`] and the flow at `(x, u)` under `force` together,
    /// bit for bit the two calls' values: [`Self::forced_flow`], or
    /// [`HybridSystem::flow`] when `force` is the default (no force), as a
    /// simulator's step evaluates it. Default: the two calls; override it
    /// when they share work (the biped's accelerations give its ground force).
    fn outputs_and_flow(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        force: &Self::Force,
        out: &mut [f64],
    ) -> SVector<f64, NX> {
        self.outputs(x, u, force, out);
        if *force == Self::Force::default() { self.flow(x, u) } else { self.forced_flow(x, u, force) }
    }

    /// [`Self::guard_and_failure`] at `x` together with the flow there under
    /// `u` and `force` and, if `out` is given, [`Self::outputs`]: a
    /// simulator asks for them at the end of a step whose successor starts
    /// there with the same control and force, the flow being that step's
    /// first slope. Bit for bit the separate calls' values (the flow as in
    /// [`Self::outputs_and_flow`]). Default: the separate calls; override it
    /// when they share work (the biped's share the sines and cosines).
    fn guard_failure_and_flow(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        force: &Self::Force,
        out: Option<&mut [f64]>,
    ) -> (f64, Option<&'static str>, SVector<f64, NX>) {
        let (guard, failure) = self.guard_and_failure(x);
        let flow = match out {
            Some(out) => self.outputs_and_flow(x, u, force, out),
            None if *force == Self::Force::default() => self.flow(x, u),
            None => self.forced_flow(x, u, force),
        };
        (guard, failure, flow)
    }
}

/// A problem is simulated as its system: the task plays no part in a run.
impl<Sys: SimulationModel<NX, NU>, T: Sync + Clone, const NX: usize, const NU: usize> SimulationModel<NX, NU>
    for Problem<Sys, T>
{
    type Force = Sys::Force;
    type Frame = Sys::Frame;
    fn forced_flow(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, force: &Self::Force) -> SVector<f64, NX> {
        self.system.forced_flow(x, u, force)
    }
    fn next_frame(&self, frame: &Self::Frame, x_minus: &SVector<f64, NX>) -> Self::Frame {
        self.system.next_frame(frame, x_minus)
    }
    fn saturate(&self, u: &SVector<f64, NU>) -> SVector<f64, NU> {
        self.system.saturate(u)
    }
    fn penetration(&self) -> Penetration {
        self.system.penetration()
    }
    fn penetration_reason(&self) -> &'static str {
        self.system.penetration_reason()
    }
    fn failure(&self, x: &SVector<f64, NX>) -> Option<&'static str> {
        self.system.failure(x)
    }
    fn guard_and_failure(&self, x: &SVector<f64, NX>) -> (f64, Option<&'static str>) {
        self.system.guard_and_failure(x)
    }
    fn limit_groups(&self) -> &'static [&'static str] {
        self.system.limit_groups()
    }
    fn limit_violation(
        &self,
        group: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        force: &Self::Force,
    ) -> Option<LimitViolation> {
        self.system.limit_violation(group, x, u, force)
    }
    fn in_frame(&self, frame: &Self::Frame) -> Option<Self> {
        self.system.in_frame(frame).map(|system| Problem { system, task: self.task.clone() })
    }
    fn event_report(&self, x_minus: &SVector<f64, NX>) -> EventReport {
        self.system.event_report(x_minus)
    }
    fn output_names(&self) -> &'static [&'static str] {
        self.system.output_names()
    }
    fn outputs(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, force: &Self::Force, out: &mut [f64]) {
        self.system.outputs(x, u, force, out)
    }
    fn outputs_and_flow(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        force: &Self::Force,
        out: &mut [f64],
    ) -> SVector<f64, NX> {
        self.system.outputs_and_flow(x, u, force, out)
    }
    fn guard_failure_and_flow(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        force: &Self::Force,
        out: Option<&mut [f64]>,
    ) -> (f64, Option<&'static str>, SVector<f64, NX>) {
        self.system.guard_failure_and_flow(x, u, force, out)
    }
}
