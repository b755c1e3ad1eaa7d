//! # collocation
//!
//! Periodic trajectory optimization of hybrid systems (Liu and Atkeson,
//! section 2.2, eqs. 6-12) and the sparse SQP solver behind it.
//!
//! * [`sqp`]: an SQP method for sparse NLPs ([`NlpProblem`]) with QP
//!   subproblems solved by clarabel (its faer sparse LDL backend), each
//!   first tried by an active-set shortcut (the equality-constrained QP on
//!   the last QP's active set, one faer sparse LDL^T factorisation, kept only
//!   when it satisfies the QP's KKT conditions: stage 1 of the biped in 0.17
//!   s instead of 2.3 s), the exact Lagrangian Hessian with an inertia
//!   correction (augmented on the active constraints, then shifted), a
//!   filter line search (Wächter and Biegler's, IPOPT's) with second-order
//!   correction, an elastic mode for infeasible QPs,
//!   variable scaling (the problem's [`NlpProblem::variable_scales`], else
//!   `max(1, |w0_i|)` from the start projected onto the bounds: a problem
//!   and its copy in variables multiplied by a constant take the same
//!   steps), a step box that grows with success, gradient-based scaling of
//!   the objective and the constraints, and a restoration phase. The exact
//!   tests behind every status are in the module docs of [`sqp`] ("Scaling
//!   and the convergence tests, exactly"). On 66 problems of Hock and
//!   Schittkowski and 21 scaled copies, from their standard starts
//!   (`tests/hock_schittkowski.rs`), every status agrees with an
//!   independent KKT evaluation; `examples/hs_server.rs` serves the same
//!   problems to IPOPT (`scripts/ipopt_hock_schittkowski.py`).
//! * [`transcription`]: the multiple-shooting transcription of a periodic
//!   hybrid trajectory of any [`hybrid_core::OptimalControlProblem`]: RK4 defects
//!   (with substeps), event conditions through the guard and the reset map,
//!   bounds, path and node inequalities, and the discounted infinite-horizon
//!   cost, with exact sparse derivatives; [`transcription::PeriodicTrajectory::resample`]
//!   puts a solution on the grid of a DDP refinement.
//!
//! A periodic orbit of a bouncing ball, start to end: `cargo run --release -p
//! collocation --example bouncing_ball_orbit` (`examples/bouncing_ball_orbit.rs`).

mod active_set;
mod filter;
pub mod nlp;
mod qp;
mod sparse;
pub mod sqp;
pub mod transcription;

pub use nlp::{Evaluation, HessianElement, NlpProblem};
pub use sqp::{
    Convexification, IterationRecord, LineSearch, QpDirectSolver, SqpSettings, SqpSolution, SqpStatus, solve,
};

/// Errors for misuse (a solver that does not converge returns a status).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A setting is outside its range.
    #[error("invalid setting {0}")]
    InvalidSetting(#[from] hybrid_core::InvalidSetting),
    /// A vector has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    Dimension {
        /// What was given.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A lower bound exceeds its upper bound.
    #[error("bounds of variable {index} are inverted: lo = {lo} > hi = {hi}")]
    InvertedBounds {
        /// Variable index.
        index: usize,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// The problem's structure is inconsistent.
    #[error("inconsistent problem structure: {0}")]
    Structure(String),
    /// clarabel refused a QP (not an infeasibility: a malformed QP).
    #[error("QP subproblem: {0}")]
    Qp(String),
    /// A transcription parameter is invalid.
    #[error("invalid transcription: {0}")]
    Transcription(String),
}
