//! # controller
//!
//! Feedback laws for periodic tasks, as [`hybrid_core::Policy`]s (DDP's
//! local models to a walking compass gait under pushes: `cargo run --release
//! -p experiments --example compass_gait`):
//!
//! * [`PhaseInterpolated`]: eq. (30) as a function of the state alone: the
//!   local models of eq. (29) interpolated along the orbit at the phase of
//!   the state (a [`PhaseCoordinate`]), evaluated at every simulator step;
//!   [`selection_diagnosis`] measures why the nearest-model rule below can
//!   pick models of the wrong phase.
//! * [`LocalModelController`]: the paper's literal controller, eq. (30): the local
//!   linear models `u = u_bar - K (x - x_bar)` of DDP (eq. 29), of which the
//!   one nearest to the current state (Euclidean distance in `x`, the paper's
//!   choice, by default) is applied. The nearest neighbour is found exactly by
//!   a k-d tree ([`kiddo`]), which stays fast for tens of thousands of
//!   models. Clearly named alternatives, never the default: a weighted
//!   metric ([`Metric::Weighted`]), a phase window that only admits models
//!   near the expected phase of the step ([`Selection::PhaseWindow`]), and an
//!   inverse-distance blend of the `k` nearest models ([`Selection::Blend`]).
//! * [`PdServo`]: the baseline of the paper's comparison, a stiff PD on every
//!   joint tracking the optimal trajectory timed by the clock or by the time
//!   since the last impact ([`ReferenceTiming`]), with or without the optimal
//!   torque as feedforward (the paper says neither).

/// Errors for misuse.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The controller needs at least one model.
    #[error("a local-model controller needs at least one model")]
    NoModels,
    /// A model or a weight is not finite.
    #[error("{0}")]
    Invalid(String),
}

pub use ddp::LocalModel;

mod library;
mod local_model;
mod lookahead;
mod pd;
mod phase;
mod sample_hold;

pub use library::*;
pub use local_model::*;
pub use lookahead::*;
pub use pd::*;
pub use phase::*;
pub use sample_hold::*;
