//! A sparse SQP method for [`NlpProblem`](crate::NlpProblem)s with clarabel QP subproblems.
//!
//! Each iteration
//! 1. evaluates the problem and checks the KKT conditions (on the scaled
//!    problem, see below);
//! 2. builds a convex model of the Lagrangian Hessian from its elements
//!    ([`Convexification`]): by default the *exact* Hessian plus `rho A_S^T
//!    A_S` over the equalities and the currently active inequalities, with
//!    the smallest `rho` for which faer's sparse Cholesky of the QP Hessian
//!    succeeds, and where no `rho <= max_augmentation` does, shifted by the
//!    smallest `delta I` of an IPOPT-like ladder (an inertia correction): on
//!    the QP's active constraints the added term vanishes, so where the
//!    reduced Hessian is positive definite this is the exact-Hessian SQP
//!    step, which converges quadratically. Where no shift up to 1e12 works,
//!    and far from the solution under [`Convexification::Augmented`], every
//!    element is replaced by its absolute-value modification (negative
//!    eigenvalues mirrored, tiny ones floored at `hessian_floor` times the
//!    element's largest), which keeps the QP convex and sparse;
//! 3. solves the QP `min 1/2 d'Bd + g'd  s.t.  c + J d (=, <=) 0`, bounds and a
//!    step box, by the QP backend chain (`qp::BackendChain`): first the active-set
//!    shortcut (the equality-constrained QP on the last QP's active set, or
//!    at the first QP on the rows active at the iterate, one sparse LDL^T
//!    factorisation, corrected a few times as in a primal-dual active-set
//!    method and kept only if it satisfies the QP's KKT conditions, so it
//!    is the QP's solution), else clarabel, set up for the
//!    QP at hand; the QP's pattern is fixed, so the shortcut's symbolic
//!    factorisation is made once and only values are updated; an infeasible
//!    QP is replaced by its elastic (l1)
//!    relaxation, and a stalled elastic step triggers a feasibility test that
//!    reports a locally infeasible problem;
//! 4. takes a backtracking line search ([`LineSearch`]): by default
//!    Wächter and Biegler's filter (`crate::filter`: a trial point is taken
//!    when it lowers the violation or the objective enough and no earlier
//!    point dominates it; a search that finds none away from feasibility
//!    starts the restoration phase), or the l1 merit function `f + nu
//!    (|c_E|_1 + |max(0, c_I)|_1)` with an Armijo test (always for the
//!    elastic QP's steps), trying a second-order correction (the QP with
//!    shifted constraints) when the full step is rejected (the Maratos
//!    effect). The step box doubles after full steps that reach half of it
//!    (a simple trust region on top of the line search); except under
//!    [`Convexification::Exact`] it shrinks to a backtracked step's length.
//!
//! # Scaling and the convergence tests, exactly
//!
//! Write `D` for the variable scales ([`NlpProblem::variable_scales`](crate::NlpProblem::variable_scales), else
//! `D_i = max(1, |P(w0)_i|)` with `P` the projection onto the bounds), `w~ = w / D` for the scaled variables, and
//! `g_max` for `gradient_scaling`. At the start `w0`, as IPOPT does, the
//! objective is multiplied by `s_f = min(1, g_max / |D grad f(w0)|_inf)` and
//! constraint row `r` by `s_r = min(1, g_max / |D grad c_r(w0)|_inf)`
//! (`g_max = 0`: all 1). In the scaled problem `f~ = s_f f`, `c~_r = s_r c_r`,
//! `g~ = s_f D grad f`, `J~ = diag(s_r) J D`; `y` are the multipliers of
//! `c~`, `z_up` and `z_lo` those of the bounds on `w~`. At every iterate:
//!
//! - the violation `V = max(max_{r in E} |c~_r|, max_{r in I} max(0, c~_r))`
//!   (the iterates stay within the bounds);
//! - the stationarity `S = |g~ + J~^T y + z_up - z_lo|_inf / max(floor,
//!   |g~|_inf)` with `floor = min(s_f, s_f |D grad f(w0)|_inf)`: 1 in the
//!   user's objective units, so that neither multiplying the objective by a
//!   constant nor its gradient scaling makes the test absolute in other
//!   units; and the start's whole scaled gradient when that is smaller, so
//!   that a start on a plateau (a gradient of 1e-8 everywhere around it) is
//!   not taken for a stationary point. A start with a zero gradient keeps
//!   `floor = 1`;
//! - the complementarity `C = max(max_{r in I} |y_r c~_r|, max_i |z_i|
//!   (distance of w~_i to its bound))`.
//!
//! [`SqpStatus::Converged`]: `V <= tol_primal`, `S <= tol_stationarity` and
//! `C <= tol_complementarity` at an iterate. [`SqpStatus::Acceptable`]: the
//! run stopped (the line search found no step, or the iteration or time
//! limit came) at an iterate meeting the three with every tolerance
//! multiplied by `acceptable_factor`. [`SqpStatus::Infeasible`]: either the
//! feasibility QP (the linearised l1 violation with a unit proximal term)
//! finds no step that lowers the linearised violation of a point with `V >
//! tol_primal` (a first-order stationary point of the violation), or the
//! restoration phase ends without bringing `V` below `100 tol_primal` (no
//! such certificate: see `restoration_iterations`).

mod restoration;
mod settings;
mod solution;
mod solver;
mod state;
mod subproblem;

pub use crate::qp::QpDirectSolver;
pub use settings::{Convexification, LineSearch, SqpSettings};
pub use solution::{IterationRecord, Profile, SqpSolution, SqpStatus};
pub use solver::solve;
