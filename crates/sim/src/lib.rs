//! # sim
//!
//! A fixed-step RK4 simulator for any [`hybrid_core::SimulationModel`]
//! (docs/model.md section 10).
//!
//! * Steps of `dt` (default 1 ms); the policy is evaluated at the start of
//!   each step and its torque held (zero-order hold).
//! * Event location: when the guard goes from positive to non-positive
//!   inside a step (and the model's `guard_enabled` holds at the crossing),
//!   the crossing time is located on `s -> g(RK4(x, u, s))` (a bracket
//!   closed by Illinois regula falsi) to
//!   [`SimSettings::event_tolerance`] (1e-10 s), the reset is applied there,
//!   the policy is evaluated again at the post-event state (the old torque
//!   is in the old coordinates), and the rest of the step is integrated. An
//!   event exactly at a step boundary is taken once: a crossing needs a
//!   strictly positive guard at the start of a (sub)step.
//! * A guard positive at both ends of a substep may have dipped below zero
//!   inside it (a foot touching the ground and rising again between two
//!   samples, likelier the longer the step). When the guard is within one
//!   substep's change of zero (this substep's or the last one's) and its
//!   rates along the flow (exact, by a dual number) fall at the start and
//!   rise at the end, the minimum inside is searched by golden section; a
//!   dip to zero or below brackets the first crossing, located as above.
//! * Actuator limits belong to the model: every control a policy commands
//!   passes through [`SimulationModel::saturate`] before it reaches the
//!   plant; a run reports the commanded and the applied peaks and the time
//!   spent in saturation.
//! * External pushes ([`Push`]) act through the model's `forced_flow`; a
//!   step is split at the start and end of every push, so the applied
//!   impulse is exact up to the integration error.
//! * Events are never lost silently: when the state is found past the
//!   surface (`g < 0`) at an enabled guard without a located crossing (the
//!   guard was disabled while it crossed, or the run started below the
//!   surface), the model's [`hybrid_core::Penetration`] decides: end the run
//!   with [`Outcome::Penetration`] (the default) or take the event at the
//!   moment the guard became enabled. A state just reset onto the surface
//!   is not a penetration while it does not sink further.
//! * The run stops early with a named reason when the model reports a
//!   failure (a fall), or when no event happened for
//!   [`SimSettings::max_time_without_event`].
//! * Physical limits ([`SimSettings::physical_limits`], default on): at
//!   every sample the model says which of its groups of limits the state
//!   and the applied control break ([`SimulationModel::limit_violation`]: a
//!   foot pulling on the ground, a knee bent backwards); a group's
//!   violation that lasts longer than its grace ends the run,
//!   [`Outcome::Violated`], naming the limit, when it began, and by how much.
//! * A model whose flow, guard or limits depend on where its frame is in
//!   the world (a walker on a ground that bends) is asked for itself in the
//!   current frame at the start and after every event
//!   ([`SimulationModel::in_frame`]).
//! * Inadmissible events are recorded with the model's named violations.
//! * For survival tests: a run can end as soon as it repeats its step
//!   ([`Until::or_periodic`], [`Outcome::Periodic`]), and runs that differ
//!   only in pushes after some time branch from one checkpoint there
//!   ([`Simulator::checkpoint`], [`Simulator::resume`]), bit for bit the
//!   runs from the start.
//!
//! ```
//! use hybrid_core::systems::BouncingBall;
//! use sim::{Simulator, SimSettings, ZeroControl};
//! use nalgebra::vector;
//!
//! let ball = BouncingBall::default();
//! let sim = Simulator::new(&ball, SimSettings::default()).unwrap();
//! let run = sim.run(&mut ZeroControl, &vector![1.0, 0.0], 1.0, &[]);
//! // dropped from 1 m it lands at sqrt(2 / g)
//! let t1 = (2.0f64 / ball.gravity).sqrt();
//! assert!((run.events[0].time - t1).abs() < 1e-9);
//! ```

use nalgebra::SVector;
use serde::Serialize;

use hybrid_core::num_dual::Dual64;
use hybrid_core::{InvalidSetting, LimitViolation, Penetration, Rk4, SimulationModel};

/// `d g(x(t)) / dt` along the flow `xdot` at `x`: the guard's directional
/// derivative, exact by a dual number.
fn guard_rate<Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
    xdot: &SVector<f64, NX>,
) -> f64 {
    sys.guard(&SVector::<Dual64, NX>::from_fn(|i, _| Dual64::new(x[i], xdot[i]))).eps
}

/// Errors of this crate (misuse only: a fall is an [`Outcome`], not an error).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A setting is outside its allowed range.
    #[error("invalid simulator setting {0}")]
    InvalidSetting(#[from] hybrid_core::InvalidSetting),
    /// A run resumed from a checkpoint with a push that starts before it.
    #[error("a push starts at {start} s, before the checkpoint at {checkpoint} s it is resumed from")]
    PushBeforeCheckpoint {
        /// Start of the push \[s\].
        start: f64,
        /// Time of the checkpoint \[s\].
        checkpoint: f64,
    },
}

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
    /// than their grace ([`SimulationModel::limit_violation`],
    /// [`Outcome::Violated`]), default true; false simulates the model as it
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

pub use hybrid_core::{Policy, PolicyContext};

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

/// A constant external force `F` on the model over `[start, start + duration)`
/// (`F` is the model's [`SimulationModel::Force`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Push<F> {
    /// Start time \[s\].
    pub start: f64,
    /// Duration \[s\].
    pub duration: f64,
    /// The force.
    pub force: F,
}

impl<F: std::ops::Div<f64, Output = F>> Push<F> {
    /// A push of `impulse` (a force times seconds) spread evenly over `duration` \[s\].
    pub fn impulse(start: f64, duration: f64, impulse: F) -> Self {
        Self { start, duration, force: impulse / duration }
    }
}

/// Where a run starts: its initial state, reached `time_since_event`
/// seconds after the last event (the policy's context and a sampled
/// policy's sample times count from that event).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start<const NX: usize> {
    /// The initial state.
    pub state: SVector<f64, NX>,
    /// Time since the last event \[s\] (0: the run starts at an event).
    pub time_since_event: f64,
}

/// When a run ends: after `duration` seconds, or, [`Outcome::Completed`],
/// right after the `max_events`-th event (its post-event state is the final
/// state and the policy is not asked for a control there), or,
/// [`Outcome::Periodic`], once it repeats its step ([`Until::or_periodic`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Until {
    /// Longest duration \[s\].
    pub duration: f64,
    /// Number of events after which the run ends.
    pub max_events: usize,
    /// End the run as periodic when two successive steps repeat the one
    /// before to this tolerance (see [`Until::or_periodic`]); `None`: never.
    pub periodic: Option<f64>,
}

impl Until {
    /// After `duration` seconds, whatever the events.
    pub fn time(duration: f64) -> Self {
        Self { duration, max_events: usize::MAX, periodic: None }
    }

    /// Right after the next event (one step of a walker), or after `duration` seconds.
    pub fn next_event(duration: f64) -> Self {
        Self { duration, max_events: 1, periodic: None }
    }

    /// Also end the run, [`Outcome::Periodic`], right after an event whose
    /// post-event state and the two before it agree to `tolerance` in the
    /// max norm, and whose two steps' durations agree to `tolerance`
    /// seconds, all three events after every push has ended: the closed loop
    /// is on a periodic orbit (to `tolerance`), and the rest of the run would
    /// repeat its last step. For a survival test of a time-invariant policy
    /// (one that is a function of the state and the time since the last
    /// event, or of a clock whose period is the step's), which then need not
    /// simulate the repetitions.
    pub fn or_periodic(self, tolerance: f64) -> Self {
        Self { periodic: Some(tolerance), ..self }
    }
}

/// Whether the last three events' post-event states agree to `tol` (max
/// norm) and the two steps between them last the same to `tol` seconds,
/// with every push over before the first of them.
fn repeats_its_step<const NX: usize, Frame, F>(
    events: &[EventRecord<NX, Frame>],
    pushes: &[Push<F>],
    tol: f64,
) -> bool {
    let [a, b, c] = match events {
        [.., a, b, c] => [a, b, c],
        _ => return false,
    };
    let agree = |p: &[f64; NX], q: &[f64; NX]| p.iter().zip(q).all(|(u, v)| (u - v).abs() <= tol);
    pushes.iter().all(|p| p.start + p.duration < a.time)
        && ((c.time - b.time) - (b.time - a.time)).abs() <= tol
        && agree(&a.x_plus, &b.x_plus)
        && agree(&b.x_plus, &c.x_plus)
}

/// One event of a run of a model whose reference frame is a `Frame`.
#[derive(Debug, Clone, PartialEq)]
pub struct EventRecord<const NX: usize, Frame> {
    /// Time of the event \[s\].
    pub time: f64,
    /// State before the event.
    pub x_minus: [f64; NX],
    /// State after the event.
    pub x_plus: [f64; NX],
    /// The model's impulse.
    pub impulse: Vec<f64>,
    /// Named admissibility violations (empty: admissible).
    pub violations: Vec<&'static str>,
    /// The model's reference frame after the event ([`SimulationModel::next_frame`]).
    pub frame: Frame,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Outcome {
    /// The run reached its duration.
    Completed,
    /// The model failed (fell) at `time` for `reason`.
    Failed {
        /// Time of the failure \[s\].
        time: f64,
        /// The named reason.
        reason: String,
    },
    /// The state was found past the guard surface at an enabled guard
    /// without a located crossing, at the end of the step at `time`, and the
    /// model asks for [`hybrid_core::Penetration::Fail`].
    Penetration {
        /// End of the step where it was found \[s\].
        time: f64,
        /// The model's name for it (`SimulationModel::penetration_reason`).
        reason: String,
    },
    /// The caller's watch ([`Simulator::run_watched`]) ended the run at the
    /// sample taken at `time`.
    Stopped {
        /// Time of the sample \[s\].
        time: f64,
    },
    /// The run repeated its step ([`Until::or_periodic`]) at the event at
    /// `time`, before its duration: survived, as the periodic rest would.
    Periodic {
        /// Time of the event \[s\].
        time: f64,
    },
    /// A physical limit of the model ([`SimSettings::physical_limits`]) was
    /// broken from the sample at `since` without interruption until the
    /// sample at `time`, longer than its grace.
    Violated {
        /// The sample at which the violation had lasted longer than its grace \[s\].
        time: f64,
        /// The first sample of the uninterrupted violation \[s\].
        since: f64,
        /// The limit broken at `time`, and by how much.
        violation: LimitViolation,
    },
}

impl Outcome {
    /// Whether the run completed (or ended periodic).
    pub fn survived(&self) -> bool {
        matches!(self, Outcome::Completed | Outcome::Periodic { .. })
    }
    /// The failure reason, if any.
    pub fn reason(&self) -> Option<String> {
        match self {
            Outcome::Completed | Outcome::Periodic { .. } => None,
            Outcome::Failed { reason, .. } | Outcome::Penetration { reason, .. } => Some(reason.clone()),
            Outcome::Stopped { .. } => Some("stopped by the caller's watch".to_string()),
            Outcome::Violated { since, violation, .. } => Some(format!("{violation} (from {since:.3} s)")),
        }
    }

    /// The physical limit that ended the run, if one did.
    pub fn violation(&self) -> Option<&LimitViolation> {
        match self {
            Outcome::Violated { violation, .. } => Some(violation),
            _ => None,
        }
    }
}

/// The result of a run of a model whose reference frame is a `Frame`.
#[derive(Debug, Clone)]
pub struct Run<const NX: usize, const NU: usize, Frame> {
    /// Sample times (step starts, and the final time).
    pub times: Vec<f64>,
    /// States at the sample times.
    pub states: Vec<SVector<f64, NX>>,
    /// Controls held from the sample times.
    pub controls: Vec<SVector<f64, NU>>,
    /// Model outputs at the samples, row-major (`outputs[k * names.len() + i]`).
    pub outputs: Vec<f64>,
    /// Names of the outputs.
    pub output_names: &'static [&'static str],
    /// The model's reference frame at the samples ([`SimulationModel::Frame`]).
    pub frames: Vec<Frame>,
    /// Events.
    pub events: Vec<EventRecord<NX, Frame>>,
    /// How the run ended.
    pub outcome: Outcome,
    /// Final time \[s\].
    pub final_time: f64,
    /// Final state.
    pub final_state: SVector<f64, NX>,
    /// Integral of `u^T u dt` over the run (exact for the held controls).
    pub torque_cost: f64,
    /// Largest `|u_i|` applied (after the model's saturation).
    pub peak_control: f64,
    /// Largest `|u_i|` the policy commanded (before the saturation).
    pub peak_commanded_control: f64,
    /// Time during which some control was saturated \[s\] (the applied
    /// control differed from the commanded one).
    pub saturated_time: f64,
}

impl<const NX: usize, const NU: usize, Frame> Run<NX, NU, Frame> {
    /// The column of one named output over the samples.
    pub fn output(&self, name: &str) -> Option<Vec<f64>> {
        let n = self.output_names.len();
        let i = self.output_names.iter().position(|s| *s == name)?;
        Some((0..self.times.len()).map(|k| self.outputs[k * n + i]).collect())
    }

    /// Accounts for the control `u` applied for `h` seconds (saturated or not).
    fn charge(&mut self, u: &SVector<f64, NU>, saturated: bool, h: f64) {
        self.torque_cost += u.norm_squared() * h;
        self.peak_control = self.peak_control.max(u.amax());
        if saturated {
            self.saturated_time += h;
        }
    }

    /// Every named violation of every event, with its time.
    pub fn contact_violations(&self) -> Vec<(f64, &'static str)> {
        self.events.iter().flat_map(|e| e.violations.iter().map(move |v| (e.time, *v))).collect()
    }
}

/// The simulator of a model.
#[derive(Debug, Clone)]
pub struct Simulator<'a, Sys> {
    sys: &'a Sys,
    settings: SimSettings,
}

impl<'a, Sys> Simulator<'a, Sys> {
    /// A simulator with validated settings.
    pub fn new(sys: &'a Sys, settings: SimSettings) -> Result<Self, Error> {
        settings.validate()?;
        Ok(Self { sys, settings })
    }

    /// The settings.
    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }
}

#[derive(Debug, Clone)]
struct State<const NX: usize, Frame> {
    x: SVector<f64, NX>,
    t: f64,
    last_event: f64,
    events: usize,
    frame: Frame,
}

/// Where a run stands at the start of one of the simulator's steps, before
/// any push: its records so far and the simulator's own state
/// ([`Simulator::checkpoint`]). Runs with different pushes branch from it
/// ([`Simulator::resume`], each with a clone of the policy as it was there)
/// instead of each simulating the common start again.
#[derive(Debug, Clone)]
pub struct Checkpoint<const NX: usize, const NU: usize, Frame> {
    run: Run<NX, NU, Frame>,
    st: State<NX, Frame>,
    next_sample: Option<f64>,
    u: SVector<f64, NU>,
    saturated: bool,
    g0: f64,
    g_rate: f64,
    fresh: bool,
    /// The first sample of the violation under way of each group of physical limits.
    violated_since: Vec<Option<f64>>,
    step: usize,
}

impl<const NX: usize, const NU: usize, Frame> Checkpoint<NX, NU, Frame> {
    /// Its time (the start of a simulator step) \[s\].
    pub fn time(&self) -> f64 {
        self.st.t
    }

    /// The run up to it.
    pub fn run(&self) -> &Run<NX, NU, Frame> {
        &self.run
    }
}

/// How far a run got: to a checkpoint, or to its end before it.
#[derive(Debug, Clone)]
pub enum Reached<const NX: usize, const NU: usize, Frame> {
    /// The checkpoint.
    Checkpoint(Checkpoint<NX, NU, Frame>),
    /// The run ended before it (a fall, say): the whole run.
    Ended(Run<NX, NU, Frame>),
}

impl<Sys> Simulator<'_, Sys> {
    /// Simulates from `x0` at `t = 0` for `duration` seconds under `policy`
    /// and the external `pushes`.
    pub fn run<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        x0: &SVector<f64, NX>,
        duration: f64,
        pushes: &[Push<Sys::Force>],
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        self.run_from(policy, Start { state: *x0, time_since_event: 0.0 }, Until::time(duration), pushes)
    }

    /// [`Simulator::run`] from a state `start` part way through a step, to
    /// `until`: `Until::next_event` with `time_since_event` 0 is one step of
    /// a walker, with `tau` the rest of a step.
    pub fn run_from<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        start: Start<NX>,
        until: Until,
        pushes: &[Push<Sys::Force>],
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        self.simulate(policy, start, until, pushes, None)
    }

    /// [`Simulator::run_from`] that shows the run to `watch` after every
    /// recorded sample (with [`SimSettings::record`]; without it `watch` is
    /// never called) and ends it with [`Outcome::Stopped`] as soon as
    /// `watch` returns `false`: a test of the run that need not see the rest
    /// once it has failed. Until then the run is the same as `run_from`'s.
    pub fn run_watched<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        start: Start<NX>,
        until: Until,
        pushes: &[Push<Sys::Force>],
        watch: &mut dyn FnMut(&Run<NX, NU, Sys::Frame>) -> bool,
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        self.simulate(policy, start, until, pushes, Some(watch))
    }

    /// [`Simulator::run_from`] without pushes up to the start of the last
    /// simulator step that begins at or before `time`: the checkpoint there,
    /// or the run if it ended before. Resumed with [`Simulator::resume`], a
    /// policy in the state this one is left in and pushes that start at or
    /// after the checkpoint, the run is bit for bit [`Simulator::run_from`]'s
    /// with those pushes.
    pub fn checkpoint<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        start: Start<NX>,
        time: f64,
    ) -> Reached<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        let step = (time / self.settings.dt + 1e-9).floor().max(0.0) as usize;
        let until = Until::time(step as f64 * self.settings.dt);
        match self.begin(start, until) {
            Reached::Checkpoint(c) => self.advance(policy, c, until, &[], None, Some(step)),
            ended => ended,
        }
    }

    /// The run from `checkpoint` to `until` under `policy` (the policy as it
    /// was at the checkpoint) and `pushes`; `Err` if a push starts before
    /// the checkpoint.
    pub fn resume<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        checkpoint: Checkpoint<NX, NU, Sys::Frame>,
        until: Until,
        pushes: &[Push<Sys::Force>],
    ) -> Result<Run<NX, NU, Sys::Frame>, Error>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        if let Some(p) = pushes.iter().find(|p| !(p.start >= checkpoint.time())) {
            return Err(Error::PushBeforeCheckpoint { start: p.start, checkpoint: checkpoint.time() });
        }
        match self.advance(policy, checkpoint, until, pushes, None, None) {
            Reached::Ended(run) => Ok(run),
            Reached::Checkpoint(c) => Ok(c.run),
        }
    }

    fn simulate<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        start: Start<NX>,
        until: Until,
        pushes: &[Push<Sys::Force>],
        watch: Option<&mut dyn FnMut(&Run<NX, NU, Sys::Frame>) -> bool>,
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        let reached = match self.begin(start, until) {
            Reached::Checkpoint(c) => self.advance(policy, c, until, pushes, watch, None),
            ended => ended,
        };
        match reached {
            Reached::Ended(run) => run,
            Reached::Checkpoint(c) => c.run,
        }
    }

    /// The state of a run at its start (or the run, failed there).
    fn begin<const NX: usize, const NU: usize>(&self, start: Start<NX>, until: Until) -> Reached<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
    {
        let (x0, time_since_event) = (&start.state, start.time_since_event);
        let steps = (until.duration / self.settings.dt - 1e-9).ceil().max(0.0) as usize;
        let names = self.sys.output_names();
        let nout = names.len();
        let cap = if self.settings.record { steps + 1 } else { 0 };
        let mut run = Run {
            times: Vec::with_capacity(cap),
            states: Vec::with_capacity(cap),
            controls: Vec::with_capacity(cap),
            outputs: Vec::with_capacity(cap * nout),
            output_names: names,
            frames: Vec::with_capacity(cap),
            events: Vec::new(),
            outcome: Outcome::Completed,
            final_time: 0.0,
            final_state: *x0,
            torque_cost: 0.0,
            peak_control: 0.0,
            peak_commanded_control: 0.0,
            saturated_time: 0.0,
        };
        let st = State { x: *x0, t: 0.0, last_event: -time_since_event, events: 0, frame: Sys::Frame::default() };
        let framed = self.sys.in_frame(&st.frame);
        let sys = framed.as_ref().unwrap_or(self.sys);
        if let Some(reason) = sys.failure(&st.x) {
            run.outcome = Outcome::Failed { time: 0.0, reason: reason.to_string() };
            return Reached::Ended(run);
        }
        Reached::Checkpoint(Checkpoint {
            run,
            // the guard at the current state, carried from step to step
            g0: sys.guard(&st.x),
            // the guard's last change per second (unknown: infinite)
            g_rate: f64::INFINITY,
            st,
            // the next sample time of a sampled policy (absolute), and the held control
            next_sample: None,
            u: SVector::zeros(),
            saturated: false,
            // the state is on the surface as an event left it (or as the run
            // starts): not a penetration while it does not sink further
            fresh: true,
            violated_since: vec![None; sys.limit_groups().len()],
            step: 0,
        })
    }

    /// The run from `from` to `until`, or to the checkpoint at the start of
    /// step `stop_at`.
    fn advance<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        from: Checkpoint<NX, NU, Sys::Frame>,
        until: Until,
        pushes: &[Push<Sys::Force>],
        mut watch: Option<&mut dyn FnMut(&Run<NX, NU, Sys::Frame>) -> bool>,
        stop_at: Option<usize>,
    ) -> Reached<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        let Until { duration, max_events, .. } = until;
        let dt = self.settings.dt;
        let steps = (duration / dt - 1e-9).ceil().max(0.0) as usize;
        let nout = self.sys.output_names().len();
        let mut outbuf = vec![0.0; nout];
        let Checkpoint {
            mut run,
            mut st,
            mut next_sample,
            mut u,
            mut saturated,
            mut g0,
            mut g_rate,
            mut fresh,
            mut violated_since,
            step,
        } = from;
        // the model in the current frame (for one that depends on it), renewed after every event
        let mut framed = self.sys.in_frame(&st.frame);
        macro_rules! sys {
            () => {
                framed.as_ref().unwrap_or(self.sys)
            };
        }
        let sample_after =
            |policy: &P, last_event: f64, t: f64| policy.next_sample(t - last_event).map(|s| last_event + s);
        // the policy's command, through the model's actuator limits
        let command =
            |policy: &mut P, t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext, run: &mut Run<NX, NU, Sys::Frame>| {
                let uc = policy.control(t, x, ctx);
                let ua = self.sys.saturate(&uc);
                run.peak_commanded_control = run.peak_commanded_control.max(uc.amax());
                (ua, ua != uc)
            };
        let checkpoint =
            |run, st: State<NX, Sys::Frame>, next_sample, u, saturated, g0, g_rate, fresh, violated_since, step| {
                Reached::Checkpoint(Checkpoint {
                    run,
                    st,
                    next_sample,
                    u,
                    saturated,
                    g0,
                    g_rate,
                    fresh,
                    violated_since,
                    step,
                })
            };
        // the flow at the end of the last step (with its outputs in `carried_out`
        // when recording), computed with its guard for a step expected to
        // start there with the same control and force; used only if it does
        let mut carried: Option<Slope<NX, NU, Sys::Force>> = None;
        let mut carried_out = vec![0.0; nout];
        for k in step..steps {
            let t0 = k as f64 * dt;
            if stop_at == Some(k) {
                st.t = t0;
                return checkpoint(run, st, next_sample, u, saturated, g0, g_rate, fresh, violated_since, k);
            }
            let t1 = ((k + 1) as f64 * dt).min(duration);
            st.t = t0;
            if next_sample.is_none_or(|ts| ts <= t0 + 1e-12) {
                let ctx = PolicyContext { time_since_event: t0 - st.last_event, events: st.events };
                (u, saturated) = command(policy, t0, &st.x, &ctx, &mut run);
                next_sample = sample_after(policy, st.last_event, t0);
            }
            // the flow at the sample, computed with its outputs: the first slope of its step
            let mut slope = carried.take();
            if self.settings.record {
                let f = push_force(pushes, t0);
                let flow = match slope.filter(|(x, v, g, _)| *x == st.x && *v == u && *g == f) {
                    Some((.., flow)) => {
                        std::mem::swap(&mut outbuf, &mut carried_out);
                        flow
                    }
                    None => sys!().outputs_and_flow(&st.x, &u, &f, &mut outbuf),
                };
                slope = Some((st.x, u, f, flow));
                run.times.push(t0);
                run.states.push(st.x);
                run.controls.push(u);
                run.outputs.extend_from_slice(&outbuf);
                run.frames.push(st.frame);
                if let Some(w) = watch.as_mut() {
                    if !w(&run) {
                        return Reached::Ended(self.finish(run, st, Outcome::Stopped { time: t0 }));
                    }
                }
            }
            if self.settings.physical_limits {
                let force = push_force(pushes, t0);
                violated_since.resize(sys!().limit_groups().len(), None);
                for (group, since) in violated_since.iter_mut().enumerate() {
                    match sys!().limit_violation(group, &st.x, &u, &force) {
                        Some(violation) => {
                            let since = *since.get_or_insert(t0);
                            // longer than the grace on the clock (its resolution as for the samples)
                            if violation.grace <= 0.0 || t0 - since > violation.grace + 1e-12 {
                                let outcome = Outcome::Violated { time: t0, since, violation };
                                return Reached::Ended(self.finish(run, st, outcome));
                            }
                        }
                        None => *since = None,
                    }
                }
            }
            // integrate [t0, t1] piecewise between push boundaries and events
            while st.t < t1 - 1e-15 {
                let mut tb = next_boundary(pushes, st.t, t1);
                if let Some(ts) = next_sample {
                    if ts > st.t + 1e-12 && ts < tb {
                        tb = ts;
                    } else if ts <= st.t + 1e-12 {
                        let ctx = PolicyContext { time_since_event: st.t - st.last_event, events: st.events };
                        (u, saturated) = command(policy, st.t, &st.x, &ctx, &mut run);
                        next_sample = sample_after(policy, st.last_event, st.t);
                        continue;
                    }
                }
                let force = push_force(pushes, st.t);
                let h = tb - st.t;
                let k1 = slope.as_ref().filter(|(x, v, f, _)| *x == st.x && *v == u && *f == force).map(|s| &s.3);
                let start = SubstepStart { sys: sys!(), x: &st.x, u: &u, force: &force, k1 };
                let x_end = rk4_step(&start, h);
                // the next step starts at x_end with this control and force
                // unless an event, a sample or a push boundary comes first
                let next_t0 = (k + 1) as f64 * dt;
                let carries = tb == t1
                    && k + 1 < steps
                    && next_sample.is_some_and(|ts| ts > next_t0 + 1e-12)
                    && push_force(pushes, next_t0) == force;
                let (g1, mut failure) = if carries {
                    let out = if self.settings.record { Some(&mut carried_out[..]) } else { None };
                    let (g1, failure, flow) = sys!().guard_failure_and_flow(&x_end, &u, &force, out);
                    carried = Some((x_end, u, force, flow));
                    (g1, failure)
                } else {
                    sys!().guard_and_failure(&x_end)
                };
                let mut advanced = false;
                // the event of this substep: a located downward crossing at an
                // enabled guard, or a penetration taken as the event
                let mut event: Option<(f64, SVector<f64, NX>)> = None;
                // a crossing, or a dip below the surface and back within the
                // substep when the guard is within one substep's change of it
                let bracket = if g0 > 0.0 && g1 <= 0.0 {
                    Some((h, g1))
                } else if g0 > 0.0 && g1 > 0.0 && g0.min(g1) <= (g1 - g0).abs().max(g_rate * h) {
                    let f_end = carried.as_ref().map(|c| &c.3);
                    self.dip(&start, h, (&x_end, f_end))
                } else {
                    None
                };
                if let Some((b, gb)) = bracket {
                    let s = self.locate(&start, b, (g0, gb));
                    let xm = rk4_step(&start, s);
                    if sys!().guard_enabled(&xm) {
                        event = Some((s, xm));
                    }
                }
                // past the surface at an enabled guard without a crossing: the
                // state just reset onto the surface may stay there while it
                // does not sink further (`fresh`)
                if event.is_none() && g1 < 0.0 && !(fresh && g1 >= g0) && sys!().guard_enabled(&x_end) {
                    match sys!().penetration() {
                        Penetration::Fail => {
                            run.charge(&u, saturated, h);
                            st.x = x_end;
                            st.t = tb;
                            let (time, reason) = (st.t, sys!().penetration_reason().to_string());
                            return Reached::Ended(self.finish(run, st, Outcome::Penetration { time, reason }));
                        }
                        Penetration::Event => {
                            let s = self.locate_enabling(&start, h);
                            event = Some((s, rk4_step(&start, s)));
                        }
                    }
                }
                if let Some((s, xm)) = event {
                    run.charge(&u, saturated, s);
                    let report = sys!().event_report(&xm);
                    let xp = sys!().reset(&xm);
                    st.frame = sys!().next_frame(&st.frame, &xm);
                    framed = self.sys.in_frame(&st.frame);
                    st.t += s;
                    st.last_event = st.t;
                    st.events += 1;
                    run.events.push(EventRecord {
                        time: st.t,
                        x_minus: std::array::from_fn(|i| xm[i]),
                        x_plus: std::array::from_fn(|i| xp[i]),
                        impulse: report.impulse,
                        violations: report.violations,
                        frame: st.frame,
                    });
                    st.x = xp;
                    (g0, failure) = sys!().guard_and_failure(&st.x);
                    g_rate = f64::INFINITY;
                    fresh = true;
                    if st.events >= max_events && failure.is_none() {
                        return Reached::Ended(self.finish(run, st, Outcome::Completed));
                    }
                    if failure.is_none() && until.periodic.is_some_and(|tol| repeats_its_step(&run.events, pushes, tol))
                    {
                        let time = st.t;
                        return Reached::Ended(self.finish(run, st, Outcome::Periodic { time }));
                    }
                    let ctx = PolicyContext { time_since_event: 0.0, events: st.events };
                    (u, saturated) = command(policy, st.t, &st.x, &ctx, &mut run);
                    next_sample = sample_after(policy, st.last_event, st.t);
                    advanced = true;
                }
                if !advanced {
                    run.charge(&u, saturated, h);
                    st.x = x_end;
                    st.t = tb;
                    if g1 > 0.0 || (fresh && g1 <= 0.0 && !sys!().guard_enabled(&st.x)) {
                        fresh = false;
                    }
                    g_rate = (g1 - g0).abs() / h;
                    g0 = g1;
                }
                if let Some(reason) = failure {
                    let time = st.t;
                    return Reached::Ended(self.finish(run, st, Outcome::Failed { time, reason: reason.to_string() }));
                }
            }
            st.t = t1;
            if st.t - st.last_event > self.settings.max_time_without_event {
                let reason = format!("no impact for {} s", self.settings.max_time_without_event);
                let time = st.t;
                return Reached::Ended(self.finish(run, st, Outcome::Failed { time, reason }));
            }
        }
        if stop_at.is_some_and(|k| k >= steps) {
            st.t = steps as f64 * dt;
            return checkpoint(run, st, next_sample, u, saturated, g0, g_rate, fresh, violated_since, steps);
        }
        Reached::Ended(self.finish(run, st, Outcome::Completed))
    }

    fn finish<const NX: usize, const NU: usize>(
        &self,
        mut run: Run<NX, NU, Sys::Frame>,
        st: State<NX, Sys::Frame>,
        outcome: Outcome,
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
    {
        run.outcome = outcome;
        run.final_time = st.t;
        run.final_state = st.x;
        run
    }

    /// The crossing time of `s -> g(RK4(x, u, s))` in `(0, h]`, given the
    /// guard at both ends (`g_start > 0 >= g_end`): a bracket
    /// `g(a) > 0 >= g(b)` shrunk by the Illinois variant of regula falsi
    /// (superlinear on the smooth guard, about 4 guard evaluations instead of
    /// bisection's 24 for a 1 ms step), each trial point kept at least half
    /// the tolerance inside the bracket so that it closes to the tolerance;
    /// a bisection step when the secant point is not finite (a non-finite
    /// guard), and an end when no trial point lies strictly inside the
    /// bracket (a tolerance below the clock's resolution). Returns `b`.
    fn locate<const NX: usize, const NU: usize>(
        &self,
        start: &SubstepStart<'_, Sys, NX, NU>,
        h: f64,
        (g_start, g_end): (f64, f64),
    ) -> f64
    where
        Sys: SimulationModel<NX, NU>,
    {
        let tol = self.settings.event_tolerance;
        let g = |s: f64| start.sys.guard(&rk4_step(start, s));
        let (mut a, mut b) = (0.0, h);
        let (mut ga, mut gb) = (g_start, g_end);
        // which end the previous trial point replaced (Illinois halves the other's value)
        let mut last_side = 0i8;
        while b - a > tol {
            let secant = b - gb * (b - a) / (gb - ga);
            let m = if secant.is_finite() { secant.clamp(a + 0.5 * tol, b - 0.5 * tol) } else { 0.5 * (a + b) };
            if !(a < m && m < b) {
                // the bracket is as narrow as the clock resolves (a tolerance below it)
                break;
            }
            let gm = g(m);
            if gm > 0.0 {
                (a, ga) = (m, gm);
                if last_side == 1 {
                    gb *= 0.5;
                }
                last_side = 1;
            } else {
                (b, gb) = (m, gm);
                if last_side == -1 {
                    ga *= 0.5;
                }
                last_side = -1;
            }
        }
        b
    }
}

impl<Sys> Simulator<'_, Sys> {
    /// A dip of the guard below the surface and back inside a substep of
    /// length `h` from `x` to `x_end` (the guard positive at both ends; the
    /// flows at the ends `k1` and `f_end`, computed when not given): when
    /// the guard's rates along the flow say it has a minimum inside (falling
    /// at the start, rising at the end) and the guard is enabled at an end,
    /// that minimum of `s -> g(RK4(x, u, s))` is searched by golden section
    /// to the event tolerance, stopping at the first `s` where the guard is
    /// at or below zero. Returns that `s` and the guard there: a bracket
    /// for [`Self::locate`].
    fn dip<const NX: usize, const NU: usize>(
        &self,
        start: &SubstepStart<'_, Sys, NX, NU>,
        h: f64,
        (x_end, f_end): (&SVector<f64, NX>, Option<&SVector<f64, NX>>),
    ) -> Option<(f64, f64)>
    where
        Sys: SimulationModel<NX, NU>,
    {
        let SubstepStart { sys, x, u, force, k1 } = *start;
        let f0 = k1.copied().unwrap_or_else(|| sys.forced_flow(x, u, force));
        if !(guard_rate(sys, x, &f0) < 0.0) {
            return None;
        }
        let f1 = f_end.copied().unwrap_or_else(|| sys.forced_flow(x_end, u, force));
        if !(guard_rate(sys, x_end, &f1) > 0.0) || !(sys.guard_enabled(x) || sys.guard_enabled(x_end)) {
            return None;
        }
        let g = |s: f64| start.sys.guard(&rk4_step(start, s));
        let r = 0.5 * (5f64.sqrt() - 1.0);
        let (mut a, mut b) = (0.0, h);
        let (mut c, mut d) = (b - r * h, a + r * h);
        let (mut gc, mut gd) = (g(c), g(d));
        // each iteration shrinks the bracket by r; the cap ends a search whose
        // tolerance is below the step's floating-point resolution
        for _ in 0..200 {
            if gc <= 0.0 {
                return Some((c, gc));
            }
            if gd <= 0.0 {
                return Some((d, gd));
            }
            if !(b - a > self.settings.event_tolerance) {
                break;
            }
            if gc < gd {
                (b, d, gd) = (d, c, gc);
                c = b - r * (b - a);
                gc = g(c);
            } else {
                (a, c, gc) = (c, d, gd);
                d = a + r * (b - a);
                gd = g(d);
            }
        }
        None
    }

    /// The first `s` in `[0, h]` at which the state `RK4(x, u, s)` is past
    /// the surface with its guard enabled (bisection to the event
    /// tolerance; 0 if it already is at `s = 0`), for a penetration taken
    /// as the event.
    fn locate_enabling<const NX: usize, const NU: usize>(&self, start: &SubstepStart<'_, Sys, NX, NU>, h: f64) -> f64
    where
        Sys: SimulationModel<NX, NU>,
    {
        let past = |s: f64| {
            let y = rk4_step(start, s);
            start.sys.guard(&y) <= 0.0 && start.sys.guard_enabled(&y)
        };
        if past(0.0) {
            return 0.0;
        }
        let (mut a, mut b) = (0.0, h);
        while b - a > self.settings.event_tolerance {
            let m = 0.5 * (a + b);
            if !(a < m && m < b) {
                break;
            }
            if past(m) {
                b = m;
            } else {
                a = m;
            }
        }
        b
    }
}

/// Where a substep starts: the model (in the current frame), the state,
/// the held control, the push force and, when known, the flow there (the
/// first RK4 slope). Steps of any length from it are [`rk4_step`]'s, the event
/// searches' trial points among them.
struct SubstepStart<'a, Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize> {
    sys: &'a Sys,
    x: &'a SVector<f64, NX>,
    u: &'a SVector<f64, NU>,
    force: &'a Sys::Force,
    k1: Option<&'a SVector<f64, NX>>,
}

impl<Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize> Clone for SubstepStart<'_, Sys, NX, NU> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize> Copy for SubstepStart<'_, Sys, NX, NU> {}

/// The RK4 step of length `h` from `start`.
fn rk4_step<Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize>(
    start: &SubstepStart<'_, Sys, NX, NU>,
    h: f64,
) -> SVector<f64, NX> {
    let SubstepStart { sys, x, u, force, k1 } = *start;
    if *force == Sys::Force::default() {
        return match k1 {
            Some(k1) => Rk4::new(1).step_state_from(sys, x, u, h, k1),
            None => Rk4::new(1).step_state(sys, x, u, h),
        };
    }
    let f = |y: &SVector<f64, NX>| sys.forced_flow(y, u, force);
    let k1 = k1.copied().unwrap_or_else(|| f(x));
    let k2 = f(&(x + k1 * (0.5 * h)));
    let k3 = f(&(x + k2 * (0.5 * h)));
    let k4 = f(&(x + k3 * h));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

/// A state, the control and force there, and the flow: a step's first slope.
type Slope<const NX: usize, const NU: usize, F> = (SVector<f64, NX>, SVector<f64, NU>, F, SVector<f64, NX>);

fn push_force<F: Copy + Default + std::ops::Add<Output = F>>(pushes: &[Push<F>], t: f64) -> F {
    let mut f = F::default();
    for p in pushes {
        if t >= p.start - 1e-12 && t < p.start + p.duration - 1e-12 {
            f = f + p.force;
        }
    }
    f
}

fn next_boundary<F>(pushes: &[Push<F>], t: f64, t1: f64) -> f64 {
    let mut tb = t1;
    for p in pushes {
        for b in [p.start, p.start + p.duration] {
            if b > t + 1e-12 && b < tb {
                tb = b;
            }
        }
    }
    tb
}
