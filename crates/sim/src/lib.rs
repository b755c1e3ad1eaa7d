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
//!   passes through [`SimulationModel::saturate`](hybrid_core::SimulationModel::saturate) before it reaches the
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
//!   and the applied control break ([`SimulationModel::limit_violation`](hybrid_core::SimulationModel::limit_violation): a
//!   foot pulling on the ground, a knee bent backwards); a group's
//!   violation that lasts longer than its grace ends the run,
//!   [`Outcome::Violated`], naming the limit, when it began, and by how much.
//! * A model whose flow, guard or limits depend on where its frame is in
//!   the world (a walker on a ground that bends) is asked for itself in the
//!   current frame at the start and after every event
//!   ([`SimulationModel::in_frame`](hybrid_core::SimulationModel::in_frame)).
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

mod events;
mod policies;
mod records;
mod settings;
mod simulator;
mod stepping;

pub use hybrid_core::{Policy, PolicyContext};
pub use policies::{LinearFeedback, OpenLoop, ZeroControl};
pub use records::{EventRecord, Outcome, Push, Run, Start, Until};
pub use settings::SimSettings;
pub use simulator::{Checkpoint, Reached, Simulator};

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
