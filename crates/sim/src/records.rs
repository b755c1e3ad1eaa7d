//! What a run is given and what it returns: pushes, where it starts and
//! when it ends, its events, its outcome, its records.

use hybrid_core::LimitViolation;
use nalgebra::SVector;
use serde::Serialize;

/// A constant external force `F` on the model over `[start, start + duration)`
/// (`F` is the model's [`SimulationModel::Force`](hybrid_core::SimulationModel::Force)).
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
pub(crate) fn repeats_its_step<const NX: usize, Frame, F>(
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
    /// The model's reference frame after the event ([`SimulationModel::next_frame`](hybrid_core::SimulationModel::next_frame)).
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
    /// The caller's watch ([`Simulator::run_watched`](crate::Simulator::run_watched)) ended the run at the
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
    /// A physical limit of the model ([`SimSettings::physical_limits`](crate::SimSettings::physical_limits)) was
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
    /// The model's reference frame at the samples ([`SimulationModel::Frame`](hybrid_core::SimulationModel::Frame)).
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
    pub(crate) fn charge(&mut self, u: &SVector<f64, NU>, saturated: bool, h: f64) {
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
