//! A sparse SQP method for [`NlpProblem`]s with clarabel QP subproblems.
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
//! Write `D` for the variable scales ([`NlpProblem::variable_scales`], else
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

use std::time::Instant;

use clarabel::solver::{SolverStatus as QpStatus, SupportedConeT};
use hybrid_core::{InvalidSetting, settings};
use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::filter::{Filter, Verdict};
use crate::nlp::{Evaluation, HessianElement, NlpProblem};
use crate::qp::{Backend, BackendChain, QpData, QpSolution};
use crate::sparse::{PatternMatrix, PermutedSymmetric};

/// Settings of the SQP solver.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SqpSettings {
    /// Maximum SQP iterations. Default 200.
    pub max_iterations: usize,
    /// Constraint violation tolerance (scaled rows, absolute). Default 1e-8.
    pub tol_primal: f64,
    /// Relative stationarity tolerance. Default 1e-6.
    pub tol_stationarity: f64,
    /// Complementarity tolerance (scaled). Default 1e-6.
    pub tol_complementarity: f64,
    /// Armijo constant of the line search. Default 1e-4.
    pub armijo: f64,
    /// Backtracking factor. Default 0.5.
    pub backtrack: f64,
    /// Smallest step length before the line search fails. Default 1e-8.
    pub min_step: f64,
    /// Largest merit penalty (scaled problem). Default 1e8.
    pub max_penalty: f64,
    /// Relative eigenvalue floor of the convexified Hessian elements. Default 1e-8.
    pub hessian_floor: f64,
    /// Diagonal regularisation of the QP Hessian (scaled). Default 1e-9.
    pub regularization: f64,
    /// Gradient-based scaling target `g_max` of the objective and of each
    /// constraint row at the start (module docs; 0 disables it). Default
    /// 100. Measured without it: the biped's gait unchanged (the same
    /// optimum in the same 10 iterations; its rows are below 100); on the
    /// Hock-Schittkowski collection HS35 with its objective x1e8 ends
    /// `acceptable` after 200 iterations instead of `converged` in 1 (test
    /// `gradient_scaling_makes_an_objective_weighted_by_1e8_converge`).
    pub gradient_scaling: f64,
    /// Try a second-order correction when the full step is rejected (the
    /// Maratos effect). Default true. Measured without it: under the
    /// default filter and exact Hessian, the biped's gait the same (J =
    /// 7.178630 in 10 iterations), HS6 and HS27 the same (2 and 26
    /// iterations); with the l1 merit function and the `Augmented` model,
    /// HS6 takes 40 iterations instead of 2 and HS27 ends `acceptable` after
    /// 200 instead of `converged` in 18 (test
    /// `the_second_order_correction_overcomes_the_maratos_effect_of_the_merit_function`).
    pub second_order_correction: bool,
    /// clarabel's direct solver of the QP's KKT system. Default `faer`.
    pub qp_direct_solver: QpDirectSolver,
    /// clarabel iteration limit per QP. Default 200.
    pub qp_max_iterations: u32,
    /// clarabel feasibility and gap tolerance. Default 1e-10.
    pub qp_tolerance: f64,
    /// Wall-clock limit \[s\]. Default infinity.
    pub time_limit: f64,
    /// Initial step box `|d|_inf` of the QP, in the scaled variables
    /// `w / scale` ([`crate::NlpProblem::variable_scales`]): after a full
    /// step that reached half of it the box doubles (without bound but
    /// 1e8: a trust region that grows with success); except under
    /// [`Convexification::Exact`], after a backtracked step it shrinks to
    /// the accepted step and the exact-Hessian phase starts again from this;
    /// an infeasible QP does too. Default 10.
    pub step_box: f64,
    /// Enter feasibility restoration after this many iterations without a
    /// 1 % fall of the constraint violation. Default 25.
    pub restoration_after: usize,
    /// Iterations of one restoration phase (minimising the l1 violation
    /// alone). A phase that ends at a stationary point of the violation with
    /// the violation above `100 tol_primal` ends the solve
    /// [`SqpStatus::Infeasible`]; one that runs out first ends it
    /// [`SqpStatus::RestorationFailed`]. Default 500.
    pub restoration_iterations: usize,
    /// How the QP Hessian is made convex. Default `Exact`.
    pub convexification: Convexification,
    /// How the line search accepts a trial point. Default `Filter`.
    pub line_search: LineSearch,
    /// Largest augmentation weight before falling back to element-wise
    /// shift (scaled problem). Default 1e4.
    pub max_augmentation: f64,
    /// Try each QP first on a working set (the last QP's active set, or at
    /// a pattern's first QP the rows active at the iterate), corrected a few
    /// times: one sparse KKT factorisation per try, kept only when the
    /// result satisfies the QP's KKT conditions (to `10 qp_tolerance`), so
    /// each step is the QP's solution, as clarabel's is to its tolerance
    /// (step 3 of the module docs). Default true. Measured without it on the biped's gait: the
    /// same optimum, stage 1 in 2.3 s against 0.17 s; clarabel's tolerance,
    /// amplified by the augmented Hessian, leaves two of the four starts
    /// `acceptable` (test `the_active_set_shortcut_leaves_the_gait_unchanged`).
    pub active_set_shortcut: bool,
    /// The acceptable level, a factor on the three tolerances: a solve that
    /// stops without converging (the line search, the iteration or the time
    /// limit) at a point with violation <= `acceptable_factor tol_primal`,
    /// relative stationarity <= `acceptable_factor tol_stationarity` and
    /// complementarity <= `acceptable_factor tol_complementarity` ends
    /// [`SqpStatus::Acceptable`]. Default 100 (1e-6, 1e-4, 1e-4 with the
    /// default tolerances); 1 reports only `Converged` points as good.
    pub acceptable_factor: f64,
}

/// clarabel's direct solver of the QP's KKT system.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpDirectSolver {
    /// faer's supernodal LDL^T (the default).
    Faer,
    /// QDLDL, clarabel's own simplicial LDL^T: on the biped's gait the same
    /// optimum as faer, in 8 iterations against 10 (clarabel answers the
    /// first QPs of each start, and its answers differ below its
    /// tolerance), stage 1 in 0.16 s against 0.17 s (one run each).
    Qdldl,
}

impl QpDirectSolver {
    /// The name clarabel's settings take.
    pub(crate) fn clarabel_name(self) -> &'static str {
        match self {
            Self::Faer => "faer",
            Self::Qdldl => "qdldl",
        }
    }
}

/// How the QP's Hessian is made convex.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Convexification {
    /// The exact Lagrangian Hessian from the first iteration, made positive
    /// definite as `Augmented` does near the solution (`rho A_S^T A_S`, then
    /// the shift `delta I`; the element-wise projection only where no shift
    /// up to 1e12 works), the inertia correction of IPOPT. With the filter
    /// line search, on the biped's gait at 0.5 m/s the multi-start's best
    /// optimum (J = 7.178630) comes from three of its four starts in 10
    /// iterations (`cargo xtask optimize`).
    Exact,
    /// The element-wise projection far from the solution (until a full step
    /// ends with a violation below 1e-6 and a stationarity below 1e-4, and
    /// after any backtracked step); near it keep the exact Lagrangian
    /// Hessian `H` and add `rho A_S^T A_S` with the smallest `rho` (a
    /// factor-10 ladder) for which a sparse Cholesky factorisation (faer) of
    /// the QP Hessian succeeds. On the QP's equality
    /// constraints `rho |J_E d + c_E|^2 = 0`, so the QP's solution is that of
    /// the exact-Hessian QP whenever the reduced Hessian is positive definite:
    /// this keeps SQP's fast local convergence. Where no `rho <= max_augmentation`
    /// works (the reduced Hessian is indefinite), the Hessian is shifted by
    /// `delta I` with the smallest `delta` of an IPOPT-like ladder. On the
    /// biped's gait the same optimum in 110 iterations against 10 for
    /// `Exact`: the element-wise model's steps converge linearly until the
    /// switch.
    Augmented,
    /// Only the global model: every element replaced by its absolute-value
    /// modification (eigenvalues mirrored and floored). On the biped's gait
    /// at 0.5 m/s it reaches the same optimum (J = 7.178630) in 173
    /// iterations against 10 for `Exact` (`cargo xtask optimize --config`
    /// with `convexification = "elementwise"`); it converges linearly near
    /// a solution.
    Elementwise,
}

/// How the line search accepts a trial point (step 4 of the module docs).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LineSearch {
    /// Wächter and Biegler's filter (IPOPT's line search): a trial point is
    /// taken when it lowers the violation or the objective enough and no
    /// earlier point dominates it; near feasibility a descent step needs the
    /// Armijo decrease of the objective. A line search that finds no such
    /// point away from feasibility starts the restoration phase.
    Filter,
    /// The l1 merit function `f + nu (|c_E|_1 + |max(0, c_I)|_1)` with an
    /// Armijo test, `nu` above the largest multiplier. Measured against the
    /// filter (both with `convexification = "exact"`): on the biped's gait
    /// at 0.5 m/s the exact-Hessian steps along the curved defect
    /// constraints raise the violation by a second-order amount that `nu`
    /// (about 150) weighs above the objective's fall, so the steps are cut:
    /// the same optimum in 43 iterations against 10, stage 1 in 0.58 s
    /// against 0.17 s.
    L1Merit,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            tol_primal: 1e-8,
            tol_stationarity: 1e-6,
            tol_complementarity: 1e-6,
            armijo: 1e-4,
            backtrack: 0.5,
            min_step: 1e-8,
            max_penalty: 1e8,
            hessian_floor: 1e-8,
            regularization: 1e-9,
            gradient_scaling: 100.0,
            second_order_correction: true,
            qp_direct_solver: QpDirectSolver::Faer,
            qp_max_iterations: 200,
            qp_tolerance: 1e-10,
            time_limit: f64::INFINITY,
            convexification: Convexification::Exact,
            line_search: LineSearch::Filter,
            max_augmentation: 1e4,
            step_box: 10.0,
            restoration_after: 25,
            restoration_iterations: 500,
            active_set_shortcut: true,
            acceptable_factor: 100.0,
        }
    }
}

impl SqpSettings {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), Error> {
        let pos = settings::positive;
        settings::at_least_one("max_iterations", self.max_iterations)?;
        pos("tol_primal", self.tol_primal)?;
        pos("tol_stationarity", self.tol_stationarity)?;
        pos("tol_complementarity", self.tol_complementarity)?;
        pos("min_step", self.min_step)?;
        pos("max_penalty", self.max_penalty)?;
        pos("qp_tolerance", self.qp_tolerance)?;
        pos("step_box", self.step_box)?;
        if !(self.armijo > 0.0 && self.armijo < 0.5) {
            return Err(InvalidSetting { name: "armijo", value: self.armijo, reason: "must be in (0, 0.5)" }.into());
        }
        if !(self.backtrack > 0.0 && self.backtrack < 1.0) {
            return Err(InvalidSetting { name: "backtrack", value: self.backtrack, reason: "must be in (0, 1)" }.into());
        }
        if !(self.hessian_floor >= 0.0 && self.regularization >= 0.0 && self.gradient_scaling >= 0.0) {
            return Err(InvalidSetting {
                name: "hessian_floor",
                value: self.hessian_floor,
                reason: "hessian_floor, regularization and gradient_scaling must be >= 0",
            }
            .into());
        }
        if !(self.time_limit > 0.0) {
            return Err(InvalidSetting { name: "time_limit", value: self.time_limit, reason: "must be > 0 s" }.into());
        }
        if !(self.acceptable_factor >= 1.0 && self.acceptable_factor.is_finite()) {
            return Err(InvalidSetting {
                name: "acceptable_factor",
                value: self.acceptable_factor,
                reason: "must be a finite factor >= 1",
            }
            .into());
        }
        Ok(())
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SqpStatus {
    /// The KKT conditions hold to the tolerances: scaled violation <=
    /// `tol_primal`, relative stationarity <= `tol_stationarity`,
    /// complementarity <= `tol_complementarity`.
    Converged,
    /// The solve stopped without converging (the line search found no step,
    /// or the iteration or time limit came) at a point that meets the
    /// tolerances relaxed by `acceptable_factor`; the history's last record
    /// has its residuals.
    Acceptable,
    /// The iteration limit was reached.
    MaxIterations,
    /// The constraints could not be satisfied, with a certificate: a
    /// stationary point of the l1 constraint violation with the violation
    /// positive (no step of the feasibility QP reduces its linearisation).
    Infeasible,
    /// The restoration phase (minimising the violation alone) ran its
    /// `restoration_iterations`, or found no step that lowers the violation,
    /// without reaching feasibility or a stationary point of the violation:
    /// neither feasible nor shown infeasible.
    RestorationFailed,
    /// The line search could not find an acceptable step.
    LineSearchFailed,
    /// A QP subproblem could not be solved.
    QpFailed,
    /// The problem returned a non-finite value at the starting point.
    NonFiniteEvaluation,
    /// The time limit was reached.
    TimeLimit,
    /// The observer asked to stop.
    Stopped,
}

impl std::fmt::Display for SqpStatus {
    /// The snake-case name, as in the artifacts (`line_search_failed`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self {
            Self::Converged => "converged",
            Self::Acceptable => "acceptable",
            Self::MaxIterations => "max_iterations",
            Self::Infeasible => "infeasible",
            Self::RestorationFailed => "restoration_failed",
            Self::LineSearchFailed => "line_search_failed",
            Self::QpFailed => "qp_failed",
            Self::NonFiniteEvaluation => "non_finite_evaluation",
            Self::TimeLimit => "time_limit",
            Self::Stopped => "stopped",
        };
        f.write_str(name)
    }
}

impl SqpStatus {
    /// A one-line explanation.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::Converged => "converged: KKT conditions satisfied",
            Self::Acceptable => "stopped before convergence at a point meeting the acceptable tolerances",
            Self::MaxIterations => "stopped at the iteration limit before convergence",
            Self::Infeasible => "infeasible: the constraint violation cannot be reduced to zero (locally)",
            Self::RestorationFailed => {
                "the restoration phase reached neither feasibility nor a stationary point of the violation"
            }
            Self::LineSearchFailed => "the line search found no acceptable step",
            Self::QpFailed => "a QP subproblem could not be solved",
            Self::NonFiniteEvaluation => "the problem evaluated to a non-finite value at the start",
            Self::TimeLimit => "stopped at the time limit",
            Self::Stopped => "stopped by the observer",
        }
    }
}

/// One row of the iteration history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Iteration number (0: the starting point).
    pub iteration: usize,
    /// Objective (unscaled).
    pub objective: f64,
    /// Constraint violation of the scaled problem (max norm).
    pub violation: f64,
    /// Constraint violation of the unscaled problem (max norm).
    pub violation_unscaled: f64,
    /// Relative stationarity.
    pub stationarity: f64,
    /// Complementarity.
    pub complementarity: f64,
    /// Max norm of the step that led here (scaled variables).
    pub step: f64,
    /// Line-search step length that led here.
    pub alpha: f64,
    /// Merit penalty.
    pub penalty: f64,
    /// clarabel iterations of the QP that led here (0: the active-set
    /// shortcut solved it).
    pub qp_iterations: u32,
    /// Whether the step came from the elastic QP.
    pub elastic: bool,
    /// Whether the step was a second-order correction.
    pub second_order_correction: bool,
    /// Wall-clock time since the start \[s\].
    pub seconds: f64,
    /// Augmentation weight `rho` of the QP Hessian (negative: element-wise projection).
    pub augmentation: f64,
    /// Diagonal shift `delta` of the QP Hessian (0: the exact Hessian was convex enough).
    pub shift: f64,
}

/// The result of a solve: the last iterate and its history.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SqpSolution {
    /// How the solve ended.
    pub status: SqpStatus,
    /// Last iterate.
    pub w: Vec<f64>,
    /// Multipliers of the constraints for the unscaled Lagrangian `f + y . c`.
    pub multipliers: Vec<f64>,
    /// Objective at the last iterate.
    pub objective: f64,
    /// Max unscaled constraint violation at the last iterate.
    pub max_violation: f64,
    /// Relative stationarity at the last iterate.
    pub stationarity: f64,
    /// Iterations taken.
    pub iterations: usize,
    /// Wall-clock time \[s\].
    pub seconds: f64,
    /// One record per iteration.
    pub history: Vec<IterationRecord>,
    /// Where the time went \[s\].
    pub profile: Profile,
}

/// Wall-clock time spent in each part of the solve \[s\].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// Problem evaluations (values and Jacobians), line search included.
    pub evaluation: f64,
    /// Hessian elements.
    pub hessian: f64,
    /// Convexification (Cholesky tests, projections).
    pub convexification: f64,
    /// QP solves (clarabel), second-order corrections included.
    pub qp: f64,
    /// QP solves.
    pub qp_solves: usize,
    /// Of those, the ones the active-set shortcut solved (one KKT
    /// factorisation, no clarabel iterations). Absent (0) in files written
    /// before the shortcut existed.
    #[serde(default)]
    pub qp_shortcuts: usize,
}

impl Profile {
    fn count_qp(&mut self, backend: Backend) {
        self.qp_solves += 1;
        self.qp_shortcuts += usize::from(backend == Backend::ActiveSetShortcut);
    }
}

/// The QP in clarabel form with a fixed pattern.
struct Qp {
    /// Element entry -> slot of P: `(local a, local b, entry)` per element.
    emap: Vec<Vec<(usize, usize, usize)>>,
    /// `J^T J` products: `(row, A entry 1, A entry 2, P entry)` for each pair in a constraint row.
    jtj: Vec<(usize, usize, usize, usize)>,
    /// The Cholesky factorisation of P's pattern (made on first use; `None`
    /// inside if faer cannot analyse it).
    llt: Option<Option<PermutedSymmetric>>,
    p: PatternMatrix,
    a: PatternMatrix,
    q: Vec<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    backends: BackendChain,
}

impl Qp {
    /// Solves the QP with its current data by the backend chain.
    fn solve(&mut self, settings: &SqpSettings) -> Result<QpSolution, Error> {
        let data = QpData { p: &self.p, a: &self.a, q: &self.q, b: &self.b, cones: &self.cones };
        self.backends.solve(data, settings)
    }
}

struct Layout {
    n: usize,
    m_e: usize,
    m_i: usize,
    upper: Vec<usize>,
    lower: Vec<usize>,
}

/// Builds the (standard or elastic) QP pattern. The standard QP's P also
/// holds the pattern of `J_E^T J_E` (for the augmented convexification).
fn build_qp(lay: &Layout, jac: &[(usize, usize)], elements: &[Vec<usize>], elastic: bool, shortcut: bool) -> Qp {
    let n = lay.n;
    let m = lay.m_e + lay.m_i;
    let nx = if elastic { n + 2 * lay.m_e + lay.m_i } else { n };
    // A rows: equalities, inequalities, upper bounds, lower bounds, elastic slacks
    let mut aent: Vec<(usize, usize)> = jac.to_vec();
    let mut row = m;
    for &i in &lay.upper {
        aent.push((row, i));
        row += 1;
    }
    for &i in &lay.lower {
        aent.push((row, i));
        row += 1;
    }
    if elastic {
        for r in 0..lay.m_e {
            aent.push((r, n + r));
            aent.push((r, n + lay.m_e + r));
        }
        for r in 0..lay.m_i {
            aent.push((lay.m_e + r, n + 2 * lay.m_e + r));
        }
        for k in 0..(2 * lay.m_e + lay.m_i) {
            aent.push((row, n + k));
            row += 1;
        }
    }
    let mut a = PatternMatrix::new(row, nx, &aent);
    let nj = jac.len();
    for k in 0..lay.upper.len() {
        a.add(nj + k, 1.0);
    }
    for k in 0..lay.lower.len() {
        a.add(nj + lay.upper.len() + k, -1.0);
    }
    if elastic {
        let base = nj + lay.upper.len() + lay.lower.len();
        for r in 0..lay.m_e {
            a.add(base + 2 * r, -1.0);
            a.add(base + 2 * r + 1, 1.0);
        }
        let b2 = base + 2 * lay.m_e;
        for r in 0..lay.m_i {
            a.add(b2 + r, -1.0);
        }
        let b3 = b2 + lay.m_i;
        for k in 0..(2 * lay.m_e + lay.m_i) {
            a.add(b3 + k, -1.0);
        }
    }
    // P: the diagonal of d, the upper triangle of every element, and J_E^T J_E
    let mut pent: Vec<(usize, usize)> = (0..n).map(|i| (i, i)).collect();
    let mut emap = Vec::with_capacity(elements.len());
    for vars in elements {
        let mut e = Vec::new();
        for (ia, &va) in vars.iter().enumerate() {
            for (ib, &vb) in vars.iter().enumerate() {
                if va <= vb {
                    e.push((ia, ib, pent.len()));
                    pent.push((va, vb));
                }
            }
        }
        emap.push(e);
    }
    let mut jtj_pairs = Vec::new();
    let mut jtj_rows = Vec::new();
    if !elastic {
        // unique A slots of each constraint row (duplicates of the structure share a slot)
        let mut rows: Vec<Vec<(usize, usize)>> = vec![Vec::new(); m];
        for (k, &(r, c)) in jac.iter().enumerate() {
            let slot = a.slots[k];
            if !rows[r].iter().any(|&(_, s)| s == slot) {
                rows[r].push((c, slot));
            }
        }
        for (r, row) in rows.iter().enumerate() {
            for &(c1, s1) in row {
                for &(c2, s2) in row {
                    if c1 <= c2 {
                        jtj_pairs.push((s1, s2, pent.len()));
                        jtj_rows.push(r);
                        pent.push((c1, c2));
                    }
                }
            }
        }
    }
    let p = PatternMatrix::new(nx, nx, &pent);
    let jtj = jtj_pairs.into_iter().zip(jtj_rows).map(|((s1, s2, e), r)| (r, s1, s2, p.slots[e])).collect();
    let emap = emap.into_iter().map(|e| e.into_iter().map(|(ia, ib, k)| (ia, ib, p.slots[k])).collect()).collect();
    let mut cones = Vec::new();
    if lay.m_e > 0 {
        cones.push(SupportedConeT::ZeroConeT(lay.m_e));
    }
    let nn = row - lay.m_e;
    if nn > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(nn));
    }
    let backends = BackendChain::new(shortcut);
    Qp { emap, jtj, llt: None, q: vec![0.0; nx], b: vec![0.0; row], p, a, cones, backends }
}

impl Qp {
    /// Writes P: the given element values, `reg` on the diagonal of `d`, and
    /// `rho A_S^T A_S` over the augmented rows `S` (`aug_rows[r]`: constraint
    /// row r is augmented; `aug_diag[i]`: an active bound of variable i).
    fn fill_p(
        &mut self,
        values: &[Vec<f64>],
        vars: &[Vec<usize>],
        n: usize,
        reg: f64,
        rho: f64,
        aug: Option<(&[bool], &[bool])>,
    ) {
        self.p.nzval.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            let k = self.p.slots[i];
            self.p.nzval[k] += reg;
        }
        for (e, vals) in values.iter().enumerate() {
            let k = vars[e].len();
            for &(ia, ib, slot) in &self.emap[e] {
                // entries of one variable pair appearing twice in an element (ia != ib, same
                // variable) cannot happen: element variables are distinct
                self.p.nzval[slot] += vals[ia * k + ib];
            }
        }
        if let (true, Some((rows, diag))) = (rho != 0.0, aug) {
            for &(r, s1, s2, slot) in &self.jtj {
                if rows[r] {
                    self.p.nzval[slot] += rho * self.a.nzval[s1] * self.a.nzval[s2];
                }
            }
            for i in 0..n {
                if diag[i] {
                    let k = self.p.slots[i];
                    self.p.nzval[k] += rho;
                }
            }
        }
    }

    /// Whether P (its upper triangle) is positive definite: a sparse
    /// Cholesky factorisation by faer, the ordering and symbolic part made once.
    fn p_is_positive_definite(&mut self) -> bool {
        let p = &self.p;
        match self.llt.get_or_insert_with(|| PermutedSymmetric::new(p)) {
            Some(f) => {
                f.set_values(&self.p.nzval);
                f.is_positive_definite()
            }
            None => false,
        }
    }
}

struct Scaled {
    f: f64,
    g: Vec<f64>,
    c: Vec<f64>,
}

/// The SQP solver state for one problem.
struct Sqp<'a, P: NlpProblem + ?Sized> {
    prob: &'a mut P,
    set: &'a SqpSettings,
    lay: Layout,
    jac: Vec<(usize, usize)>,
    scale: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    sigma_f: f64,
    /// The floor of the stationarity test's reference (see the module docs).
    stationarity_floor: f64,
    sigma_c: Vec<f64>,
    elements: Vec<HessianElement>,
    /// The variables of each Hessian element.
    element_vars: Vec<Vec<usize>>,
    /// Step box (max norm, scaled variables) of the QP.
    delta: f64,
}

impl<'a, P: NlpProblem + ?Sized> Sqp<'a, P> {
    /// The solver state of `problem` after checking its sizes and structure
    /// against a start of `n0` variables.
    fn new(problem: &'a mut P, w0: &[f64], settings: &'a SqpSettings) -> Result<Self, Error> {
        let n0 = w0.len();
        let n = problem.num_variables();
        let m_e = problem.num_equalities();
        let m_i = problem.num_inequalities();
        let m = m_e + m_i;
        if n0 != n {
            return Err(Error::Dimension { what: "starting point", expected: n, got: n0 });
        }
        let (lo, hi) = problem.bounds();
        if lo.len() != n || hi.len() != n {
            return Err(Error::Dimension { what: "bounds", expected: n, got: lo.len().min(hi.len()) });
        }
        for i in 0..n {
            if !(lo[i] <= hi[i]) {
                return Err(Error::InvertedBounds { index: i, lo: lo[i], hi: hi[i] });
            }
        }
        // the start projected onto the bounds: a start outside them is
        // moved there before the first iteration
        let typical = |i: usize| {
            let v = w0[i].clamp(lo[i], hi[i]);
            if v.is_finite() { v.abs().max(1.0) } else { 1.0 }
        };
        let scale = problem.variable_scales().unwrap_or_else(|| (0..n).map(typical).collect());
        if scale.len() != n || scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::Dimension { what: "positive finite variable scales", expected: n, got: scale.len() });
        }
        let jac = problem.jacobian_structure();
        if let Some(&(r, c)) = jac.iter().find(|(r, c)| *r >= m || *c >= n) {
            return Err(Error::Structure(format!("Jacobian entry ({r}, {c}) outside {m}x{n}")));
        }
        let element_vars = problem.hessian_structure();
        if let Some(v) = element_vars.iter().flatten().find(|v| **v >= n) {
            return Err(Error::Structure(format!("Hessian element variable {v} >= n = {n}")));
        }
        let elements = element_vars
            .iter()
            .map(|v| HessianElement { vars: v.clone(), values: vec![0.0; v.len() * v.len()] })
            .collect();
        let lo = lo.iter().zip(&scale).map(|(l, s)| l / s).collect();
        let hi = hi.iter().zip(&scale).map(|(h, s)| h / s).collect();
        // every variable gets both rows: the bound, or the step box where it has none
        let lay = Layout { n, m_e, m_i, upper: (0..n).collect(), lower: (0..n).collect() };
        Ok(Self {
            prob: problem,
            set: settings,
            lay,
            jac,
            scale,
            lo,
            hi,
            sigma_f: 1.0,
            stationarity_floor: 1.0,
            sigma_c: vec![1.0; m],
            elements,
            element_vars,
            delta: settings.step_box,
        })
    }

    /// Gradient-based scaling at the starting point: the objective and each
    /// constraint row scaled so that its largest gradient entry (in the
    /// scaled variables) is at most `gradient_scaling`.
    fn scale_by_gradients(&mut self, ev: &Evaluation) {
        let gi = ev.gradient.iter().zip(&self.scale).fold(0.0f64, |a, (g, s)| a.max((g * s).abs()));
        let gmax = self.set.gradient_scaling;
        if gmax > 0.0 && gi > gmax {
            self.sigma_f = gmax / gi;
        }
        // 1 in the user's objective units, or the objective's whole gradient
        // at the start when that is smaller (a plateau is not judged absolutely)
        if gi > 0.0 {
            self.stationarity_floor = self.sigma_f.min(self.sigma_f * gi);
        }
        if gmax <= 0.0 {
            return;
        }
        let mut rmax = vec![0.0f64; self.sigma_c.len()];
        for (k, &(r, c)) in self.jac.iter().enumerate() {
            rmax[r] = rmax[r].max((ev.jacobian[k] * self.scale[c]).abs());
        }
        for (s, r) in self.sigma_c.iter_mut().zip(&rmax) {
            *s = if *r > gmax { gmax / r } else { 1.0 };
        }
    }

    /// The solution at the iterate, in the user's variables and multipliers;
    /// a stop before convergence at an acceptable point is `Acceptable`.
    fn finish(&self, status: SqpStatus, it: &Iterate, stationarity: f64, mem: Memory, t0: Instant) -> SqpSolution {
        let stopped = matches!(status, SqpStatus::LineSearchFailed | SqpStatus::MaxIterations | SqpStatus::TimeLimit);
        let status = if stopped && mem.acceptable(self.set) { SqpStatus::Acceptable } else { status };
        let multipliers = it.y.iter().zip(&self.sigma_c).map(|(y, s)| y * s / self.sigma_f).collect();
        SqpSolution {
            status,
            w: self.unscale(&it.wh),
            multipliers,
            objective: it.ev.objective,
            max_violation: self.unscaled_violation(&it.ev),
            stationarity,
            iterations: mem.history.len().saturating_sub(1),
            seconds: t0.elapsed().as_secs_f64(),
            history: mem.history,
            profile: mem.profile,
        }
    }

    /// The largest violation of the unscaled constraints.
    fn unscaled_violation(&self, ev: &Evaluation) -> f64 {
        let mut vmax = 0.0f64;
        for (i, &ci) in ev.constraints.iter().enumerate() {
            vmax = vmax.max(if i < self.lay.m_e { ci.abs() } else { ci.max(0.0) });
        }
        vmax
    }

    fn unscale(&self, wh: &[f64]) -> Vec<f64> {
        wh.iter().zip(&self.scale).map(|(w, s)| w * s).collect()
    }

    fn evaluate(&mut self, wh: &[f64], ev: &mut Evaluation) -> bool {
        let w = self.unscale(wh);
        self.prob.evaluate(&w, ev);
        ev.is_finite()
    }

    fn scaled(&self, ev: &Evaluation) -> Scaled {
        Scaled {
            f: self.sigma_f * ev.objective,
            g: ev.gradient.iter().zip(&self.scale).map(|(g, s)| self.sigma_f * g * s).collect(),
            c: ev.constraints.iter().zip(&self.sigma_c).map(|(c, s)| c * s).collect(),
        }
    }

    /// Relative stationarity and complementarity of the scaled problem at
    /// `wh` with multipliers `y` (constraints) and `z_up`, `z_lo` (bounds).
    fn kkt_residuals(
        &self,
        ev: &Evaluation,
        sc: &Scaled,
        wh: &[f64],
        y: &[f64],
        z_up: &[f64],
        z_lo: &[f64],
    ) -> (f64, f64) {
        let mut r = sc.g.clone();
        for (k, &(row, c)) in self.jac.iter().enumerate() {
            r[c] += ev.jacobian[k] * self.sigma_c[row] * self.scale[c] * y[row];
        }
        for (k, &i) in self.lay.upper.iter().enumerate() {
            r[i] += z_up[k];
        }
        for (k, &i) in self.lay.lower.iter().enumerate() {
            r[i] -= z_lo[k];
        }
        let gnorm = sc.g.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let stat = r.iter().fold(0.0f64, |a, v| a.max(v.abs())) / gnorm.max(self.stationarity_floor);
        let mut comp = 0.0f64;
        for i in self.lay.m_e..y.len() {
            comp = comp.max((y[i] * sc.c[i]).abs());
        }
        for (k, &i) in self.lay.upper.iter().enumerate() {
            if self.hi[i].is_finite() {
                comp = comp.max((z_up[k] * (self.hi[i] - wh[i])).abs());
            }
        }
        for (k, &i) in self.lay.lower.iter().enumerate() {
            if self.lo[i].is_finite() {
                comp = comp.max((z_lo[k] * (wh[i] - self.lo[i])).abs());
            }
        }
        (stat, comp)
    }

    fn violation(&self, c: &[f64]) -> (f64, f64) {
        let (mut vmax, mut v1) = (0.0f64, 0.0);
        for (i, &ci) in c.iter().enumerate() {
            let v = if i < self.lay.m_e { ci.abs() } else { ci.max(0.0) };
            vmax = vmax.max(v);
            v1 += v;
        }
        (vmax, v1)
    }

    fn merit(&self, s: &Scaled, nu: f64) -> f64 {
        s.f + nu * self.violation(&s.c).1
    }

    /// Writes the scaled Jacobian into the first rows of `A` (the constant
    /// bound and slack entries live in other slots and are left alone).
    fn fill_a(&self, ev: &Evaluation, qp: &mut Qp) {
        for k in 0..self.jac.len() {
            qp.a.nzval[qp.a.slots[k]] = 0.0;
        }
        for (k, &(r, c)) in self.jac.iter().enumerate() {
            qp.a.nzval[qp.a.slots[k]] += ev.jacobian[k] * self.sigma_c[r] * self.scale[c];
        }
    }

    /// Hessian elements of the scaled Lagrangian (exact, symmetrised) into `self.elements`.
    fn exact_hessian(&mut self, wh: &[f64], y: &[f64]) {
        let w = self.unscale(wh);
        let yu: Vec<f64> = y.iter().zip(&self.sigma_c).map(|(y, s)| y * s).collect();
        self.prob.hessian(&w, self.sigma_f, &yu, &mut self.elements);
        for el in self.elements.iter_mut() {
            let k = el.vars.len();
            for a in 0..k {
                for b in 0..k {
                    el.values[a * k + b] *= self.scale[el.vars[a]] * self.scale[el.vars[b]];
                }
            }
            for a in 0..k {
                for b in 0..a {
                    let v = 0.5 * (el.values[a * k + b] + el.values[b * k + a]);
                    el.values[a * k + b] = v;
                    el.values[b * k + a] = v;
                }
            }
        }
    }

    /// The elements projected onto the PSD cone (eigenvalues floored at
    /// `hessian_floor` times the element's largest magnitude); elements that
    /// are already positive definite are kept as they are.
    fn projected_elements(&self) -> Vec<Vec<f64>> {
        let floor = self.set.hessian_floor;
        self.elements
            .iter()
            .map(|el| {
                let k = el.vars.len();
                let m = DMatrix::from_row_slice(k, k, &el.values);
                if m.clone().cholesky().is_some() {
                    return el.values.clone();
                }
                let eig = SymmetricEigen::new(m);
                let top = eig.eigenvalues.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                let fl = floor * top.max(1e-300);
                let lam = eig.eigenvalues.map(|l| l.abs().max(fl));
                let v = &eig.eigenvectors;
                let r = v * DMatrix::from_diagonal(&lam) * v.transpose();
                r.transpose().as_slice().to_vec()
            })
            .collect()
    }
}

/// The primal-dual iterate, in the scaled variables, and its evaluation.
struct Iterate {
    /// Scaled variables.
    wh: Vec<f64>,
    ev: Evaluation,
    sc: Scaled,
    /// Multipliers of the scaled constraints.
    y: Vec<f64>,
    /// Multipliers of the upper and the lower bound rows.
    z_up: Vec<f64>,
    z_lo: Vec<f64>,
}

/// What the step into the current iterate did (its iteration record).
#[derive(Debug, Clone, Copy, Default)]
struct LastStep {
    step: f64,
    alpha: f64,
    qp_iterations: u32,
    elastic: bool,
    second_order_correction: bool,
}

/// The Hessian of an iteration's QP.
#[derive(Debug, Clone, Copy, PartialEq)]
enum HessianModel {
    /// The exact Hessian plus `rho A_S^T A_S` over the active rows `S`
    /// (shifted by `Memory::shift` where that alone was not convex).
    Augmented { rho: f64 },
    /// Each element projected onto the PSD cone.
    Projected,
}

impl HessianModel {
    /// The augmentation weight (0 for the projection).
    fn rho(self) -> f64 {
        match self {
            Self::Augmented { rho } => rho,
            Self::Projected => 0.0,
        }
    }

    /// The iteration record's `augmentation` (negative: the projection).
    fn recorded(self) -> f64 {
        match self {
            Self::Augmented { rho } => rho,
            Self::Projected => -1.0,
        }
    }
}

/// What the solver carries from one iteration to the next, besides the iterate.
struct Memory {
    /// Penalty of the l1 merit function.
    nu: f64,
    model: HessianModel,
    /// Diagonal shift of this iteration's augmented Hessian (0: none).
    shift: f64,
    /// The last nonzero shift: the next ladder starts at a third of it.
    last_shift: f64,
    /// Whether the next iteration tries the augmented exact Hessian: after
    /// the element-wise model took a full step near feasibility, and as long
    /// as the augmented model's steps are taken whole.
    try_augmented: bool,
    /// The lowest violation so far and the iterations since it last fell by 1%.
    best_violation: f64,
    stalled: usize,
    last: LastStep,
    history: Vec<IterationRecord>,
    profile: Profile,
    /// The filter of [`LineSearch::Filter`].
    filter: Filter,
    /// The filter's line search found no step away from feasibility: the
    /// next iteration restores.
    restore_now: bool,
}

impl Memory {
    /// Whether the last recorded point meets the tolerances relaxed by
    /// `acceptable_factor`.
    fn acceptable(&self, set: &SqpSettings) -> bool {
        let f = set.acceptable_factor;
        self.history.last().is_some_and(|r| {
            r.violation <= f * set.tol_primal
                && r.stationarity <= f * set.tol_stationarity
                && r.complementarity <= f * set.tol_complementarity
        })
    }
}

/// The two QPs of an iteration, each solved by its own backend chain
/// ([`crate::qp::BackendChain`]): the regular QP and its elastic (l1)
/// relaxation, always feasible, made on first use.
struct Subproblems {
    regular: Qp,
    elastic: Option<Qp>,
}

impl Subproblems {
    fn elastic<P: NlpProblem + ?Sized>(&mut self, sqp: &Sqp<'_, P>) -> &mut Qp {
        self.elastic
            .get_or_insert_with(|| build_qp(&sqp.lay, &sqp.jac, &sqp.element_vars, true, sqp.set.active_set_shortcut))
    }
}

/// The QP model of one iteration: the Hessian elements, the regularisation,
/// and the rows the augmentation acts on.
struct Convexified {
    exact: Vec<Vec<f64>>,
    projected: Option<Vec<Vec<f64>>>,
    reg: f64,
    /// Constraint rows augmented: the equalities and the inequalities active now.
    aug_rows: Vec<bool>,
    /// Variables whose bound is active now.
    aug_diag: Vec<bool>,
}

/// The step box grows by doubling after full steps that reach half of it,
/// up to this (scaled variables): a trust region that grows with success.
const MAX_STEP_BOX: f64 = 1e8;

/// A multiplier counts as positive above this.
const ACTIVE_MULTIPLIER: f64 = 1e-9;
/// A constraint or bound within this of its limit counts as on it.
const ON_BOUND: f64 = 1e-6;

/// The search direction of one iteration and the QP's multipliers.
struct Direction {
    d: Vec<f64>,
    y: Vec<f64>,
    z_up: Vec<f64>,
    z_lo: Vec<f64>,
    qp_iterations: u32,
    elastic: bool,
    /// The linearised l1 violation after the step (0 for the regular QP).
    linear_violation: f64,
}

/// A point the line search accepted.
struct Trial {
    wh: Vec<f64>,
    ev: Evaluation,
    sc: Scaled,
    alpha: f64,
    second_order_correction: bool,
}

/// What an iteration does after its QP.
enum Next {
    /// Move to the trial point.
    Take(Trial, Direction),
    /// The QP's multipliers prove the current point a KKT point: keep it,
    /// take the multipliers.
    KeepPoint(Direction),
    /// The elastic step could not reduce the violation, but a larger
    /// penalty may: raise it and solve again.
    RaisePenalty(u32),
    /// The solve ends.
    End(SqpStatus),
    /// The filter's line search found no step from an infeasible point:
    /// restore feasibility first.
    Restore,
}

/// Solves the problem from `w0`. `observer` sees every iteration and may
/// return `false` to stop. `Err` only for misuse (wrong sizes, bad settings).
///
/// Each iteration runs the phases in order: the stopping criteria
/// ([`SqpStatus`]), the restoration phase when the violation has stalled,
/// the convexification of the QP's Hessian, the direction from the QP chain
/// (regular QP, then the elastic QP), the line search (the filter or the l1
/// merit function, [`LineSearch`]) with a second-order correction, and the
/// update of the multipliers and the step box.
pub fn solve<P: NlpProblem + ?Sized>(
    problem: &mut P,
    w0: &[f64],
    settings: &SqpSettings,
    observer: &mut dyn FnMut(&IterationRecord) -> bool,
) -> Result<SqpSolution, Error> {
    settings.validate()?;
    let t0 = Instant::now();
    let mut sqp = Sqp::new(problem, w0, settings)?;
    let (n, m) = (sqp.lay.n, sqp.lay.m_e + sqp.lay.m_i);
    let wh: Vec<f64> = (0..n).map(|i| (w0[i] / sqp.scale[i]).clamp(sqp.lo[i], sqp.hi[i])).collect();
    let mut ev = Evaluation::new(n, m, sqp.jac.len());
    let mut mem = Memory {
        nu: 1.0,
        model: HessianModel::Augmented { rho: 0.0 },
        shift: 0.0,
        last_shift: 0.0,
        try_augmented: settings.convexification == Convexification::Exact,
        best_violation: f64::INFINITY,
        stalled: 0,
        last: LastStep::default(),
        history: Vec::new(),
        profile: Profile::default(),
        filter: Filter::new(0.0),
        restore_now: false,
    };
    if !sqp.evaluate(&wh, &mut ev) {
        let sc = Scaled { f: f64::NAN, g: Vec::new(), c: Vec::new() };
        let it = Iterate { wh, ev, sc, y: vec![0.0; m], z_up: Vec::new(), z_lo: Vec::new() };
        return Ok(sqp.finish(SqpStatus::NonFiniteEvaluation, &it, f64::INFINITY, mem, t0));
    }
    sqp.scale_by_gradients(&ev);
    let sc = sqp.scaled(&ev);
    mem.filter = Filter::new(sqp.violation(&sc.c).1);
    let (nu_, nl_) = (sqp.lay.upper.len(), sqp.lay.lower.len());
    let mut it = Iterate { wh, ev, sc, y: vec![0.0; m], z_up: vec![0.0; nu_], z_lo: vec![0.0; nl_] };
    let mut qps = Subproblems {
        regular: build_qp(&sqp.lay, &sqp.jac, &sqp.element_vars, false, sqp.set.active_set_shortcut),
        elastic: None,
    };
    for iter in 0..=settings.max_iterations {
        let (stat, status) = stopping_criteria(&sqp, &it, &mut mem, iter, t0, observer);
        if let Some(status) = status {
            return Ok(sqp.finish(status, &it, stat, mem, t0));
        }
        if std::mem::take(&mut mem.restore_now) || restoration_due(&sqp, &it, &mut mem) {
            match restore(&mut sqp, &mut qps, &mut it)? {
                Restoration::Feasible => {}
                Restoration::Stationary => return Ok(sqp.finish(SqpStatus::Infeasible, &it, stat, mem, t0)),
                Restoration::Unfinished => return Ok(sqp.finish(SqpStatus::RestorationFailed, &it, stat, mem, t0)),
            }
            mem.best_violation = sqp.violation(&it.sc.c).0;
            mem.filter.clear();
            it.y.iter_mut().for_each(|v| *v = 0.0);
            continue;
        }
        let mut cvx = convexify(&mut sqp, &mut qps.regular, &it, &mut mem);
        let Some(dir) = compute_direction(&mut sqp, &mut qps, &it, &mut mem, &mut cvx)? else {
            return Ok(sqp.finish(SqpStatus::QpFailed, &it, stat, mem, t0));
        };
        match try_step(&mut sqp, &mut qps, &it, &mut mem, &cvx, dir)? {
            Next::Take(trial, dir) => accept_step(&mut sqp, &mut it, &mut mem, trial, &dir, stat),
            Next::KeepPoint(dir) => {
                (it.y, it.z_up, it.z_lo) = (dir.y, dir.z_up, dir.z_lo);
                mem.last = LastStep { qp_iterations: dir.qp_iterations, ..LastStep::default() };
            }
            Next::RaisePenalty(qp_iterations) => {
                mem.nu = (mem.nu * 10.0).min(settings.max_penalty);
                mem.last = LastStep { qp_iterations, elastic: true, ..LastStep::default() };
            }
            Next::End(status) => return Ok(sqp.finish(status, &it, stat, mem, t0)),
            Next::Restore => mem.restore_now = true,
        }
    }
    unreachable!("the loop returns at max_iterations")
}

/// Records the iteration and decides whether the solve ends here; returns the
/// relative stationarity with the status, if any. `Converged`: the scaled
/// violation, the relative stationarity and the complementarity within their
/// tolerances.
fn stopping_criteria<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    it: &Iterate,
    mem: &mut Memory,
    iteration: usize,
    t0: Instant,
    observer: &mut dyn FnMut(&IterationRecord) -> bool,
) -> (f64, Option<SqpStatus>) {
    let set = sqp.set;
    let (stat, comp) = sqp.kkt_residuals(&it.ev, &it.sc, &it.wh, &it.y, &it.z_up, &it.z_lo);
    let (viol, _) = sqp.violation(&it.sc.c);
    let rec = IterationRecord {
        iteration,
        objective: it.ev.objective,
        violation: viol,
        violation_unscaled: sqp.unscaled_violation(&it.ev),
        stationarity: stat,
        complementarity: comp,
        step: mem.last.step,
        alpha: mem.last.alpha,
        penalty: mem.nu,
        qp_iterations: mem.last.qp_iterations,
        elastic: mem.last.elastic,
        second_order_correction: mem.last.second_order_correction,
        seconds: t0.elapsed().as_secs_f64(),
        augmentation: mem.model.recorded(),
        shift: mem.shift,
    };
    mem.history.push(rec);
    let keep_going = observer(&rec);
    let status = if viol <= set.tol_primal && stat <= set.tol_stationarity && comp <= set.tol_complementarity {
        Some(SqpStatus::Converged)
    } else if !keep_going {
        Some(SqpStatus::Stopped)
    } else if iteration == set.max_iterations {
        Some(SqpStatus::MaxIterations)
    } else if t0.elapsed().as_secs_f64() > set.time_limit {
        Some(SqpStatus::TimeLimit)
    } else {
        None
    };
    (stat, status)
}

/// Whether the violation has stopped falling (not by 1% for
/// `restoration_after` iterations) far from feasibility.
fn restoration_due<P: NlpProblem + ?Sized>(sqp: &Sqp<'_, P>, it: &Iterate, mem: &mut Memory) -> bool {
    let (viol, _) = sqp.violation(&it.sc.c);
    if viol < 0.99 * mem.best_violation {
        mem.best_violation = viol;
        mem.stalled = 0;
    } else {
        mem.stalled += 1;
    }
    let due = mem.stalled >= sqp.set.restoration_after && viol > 100.0 * sqp.set.tol_primal;
    if due {
        mem.stalled = 0;
    }
    due
}

/// The restoration phase: steps of the feasibility QP (the linearised l1
/// violation with a proximal term `mu/2 |d|^2` in the scaled variables),
/// each with a backtracking line search on the violation, until the
/// violation is within 10 `tol_primal`. The proximal weight adapts as a
/// Levenberg-Marquardt parameter: from 1, divided by 10 after a full step
/// that achieved at least half the predicted fall of the violation,
/// multiplied by 10 after a backtracked one (within 1e-8 and 1e8), so that
/// rows of any scale get steps of their own size. How it ended:
/// [`Restoration`].
fn restore<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    qps: &mut Subproblems,
    it: &mut Iterate,
) -> Result<Restoration, Error> {
    let set = sqp.set;
    let (n, m, nnz) = (sqp.lay.n, sqp.lay.m_e + sqp.lay.m_i, sqp.jac.len());
    qps.elastic(sqp);
    let eqp = qps.elastic.as_mut().expect("made above");
    sqp.fill_a(&it.ev, eqp);
    let saved_delta = sqp.delta;
    let mut restored = false;
    let mut stationary = false;
    let mut proximal = 1.0;
    for _ in 0..set.restoration_iterations {
        let (_, v1) = sqp.violation(&it.sc.c);
        sqp.delta = set.step_box;
        let Some((d, lin)) = feasibility_step(sqp, eqp, &it.sc.c, &it.wh, proximal, set)? else { break };
        if lin >= v1 * (1.0 - 1e-6) - 1e-12 {
            // d = 0 minimises the linearised violation plus the proximal
            // term, whose gradient vanishes there: a first-order stationary
            // point of the violation (checked again with a weight of at most
            // 1, so that a large weight cannot hide a small fall)
            if proximal > 1.0 {
                proximal = 1.0;
                continue;
            }
            stationary = true;
            break;
        }
        let mut alpha = 1.0;
        let mut took = false;
        while alpha >= set.min_step {
            let wt: Vec<f64> = (0..n).map(|i| (it.wh[i] + alpha * d[i]).clamp(sqp.lo[i], sqp.hi[i])).collect();
            let mut ev_t = Evaluation::new(n, m, nnz);
            if sqp.evaluate(&wt, &mut ev_t) {
                let st = sqp.scaled(&ev_t);
                let (_, v1t) = sqp.violation(&st.c);
                if v1t <= v1 - 1e-4 * alpha * (v1 - lin) {
                    let ratio = (v1 - v1t) / (v1 - lin);
                    proximal = if alpha < 1.0 {
                        (10.0 * proximal).min(1e8)
                    } else if ratio >= 0.5 {
                        (0.1 * proximal).max(1e-8)
                    } else {
                        proximal
                    };
                    (it.wh, it.ev, it.sc) = (wt, ev_t, st);
                    sqp.fill_a(&it.ev, eqp);
                    took = true;
                    break;
                }
            }
            alpha *= set.backtrack;
        }
        if !took {
            break;
        }
        if sqp.violation(&it.sc.c).0 <= 10.0 * set.tol_primal {
            restored = true;
            break;
        }
    }
    sqp.delta = saved_delta;
    Ok(if restored || sqp.violation(&it.sc.c).0 <= 100.0 * set.tol_primal {
        Restoration::Feasible
    } else if stationary {
        Restoration::Stationary
    } else {
        Restoration::Unfinished
    })
}

/// How a restoration phase ended.
enum Restoration {
    /// The violation within 100 `tol_primal`: back to the main phase.
    Feasible,
    /// At a stationary point of the violation with the violation positive:
    /// the certificate of [`SqpStatus::Infeasible`].
    Stationary,
    /// Out of iterations, or no step reduced the violation, without a certificate.
    Unfinished,
}

/// The QP's Hessian for this iteration, written into `qp.p`: the augmented
/// exact Hessian with the smallest `rho` of a factor-10 ladder that makes it
/// positive definite (and, where none does, the smallest shift `delta I` of
/// an IPOPT-like ladder), when `try_augmented`; else each element projected
/// onto the PSD cone. Also writes the Jacobian into `qp.a`.
fn convexify<P: NlpProblem + ?Sized>(sqp: &mut Sqp<'_, P>, qp: &mut Qp, it: &Iterate, mem: &mut Memory) -> Convexified {
    let (set, n, m_e) = (sqp.set, sqp.lay.n, sqp.lay.m_e);
    let th = Instant::now();
    sqp.exact_hessian(&it.wh, &it.y);
    mem.profile.hessian += th.elapsed().as_secs_f64();
    let tc = Instant::now();
    let exact: Vec<Vec<f64>> = sqp.elements.iter().map(|e| e.values.clone()).collect();
    sqp.fill_a(&it.ev, qp);
    let aug_rows: Vec<bool> =
        (0..it.y.len()).map(|i| i < m_e || (it.y[i] > ACTIVE_MULTIPLIER && it.sc.c[i] > -ON_BOUND)).collect();
    let mut aug_diag = vec![false; n];
    for (k, &i) in sqp.lay.upper.iter().enumerate() {
        aug_diag[i] |= it.z_up[k] > ACTIVE_MULTIPLIER && sqp.hi[i] - it.wh[i] < ON_BOUND;
    }
    for (k, &i) in sqp.lay.lower.iter().enumerate() {
        aug_diag[i] |= it.z_lo[k] > ACTIVE_MULTIPLIER && it.wh[i] - sqp.lo[i] < ON_BOUND;
    }
    let mut cvx = Convexified { exact, projected: None, reg: set.regularization, aug_rows, aug_diag };
    mem.shift = 0.0;
    mem.model = match set.convexification {
        Convexification::Exact | Convexification::Augmented if mem.try_augmented => augmented_model(sqp, qp, &cvx, mem),
        _ => HessianModel::Projected,
    };
    if mem.model == HessianModel::Projected {
        let pe = cvx.projected.get_or_insert_with(|| sqp.projected_elements());
        qp.fill_p(pe, &sqp.element_vars, n, cvx.reg, 0.0, None);
    }
    mem.profile.convexification += tc.elapsed().as_secs_f64();
    cvx
}

/// The augmented exact Hessian of [`convexify`], or the projection where no
/// shift up to 1e12 makes it positive definite.
fn augmented_model<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    qp: &mut Qp,
    cvx: &Convexified,
    mem: &mut Memory,
) -> HessianModel {
    let (set, n) = (sqp.set, sqp.lay.n);
    let (vars, augs) = (&sqp.element_vars, Some((&cvx.aug_rows[..], &cvx.aug_diag[..])));
    let previous = mem.model.rho();
    let mut r = if previous > 0.0 { previous * 0.1 } else { 0.0 };
    loop {
        qp.fill_p(&cvx.exact, vars, n, cvx.reg, r, augs);
        if qp.p_is_positive_definite() {
            mem.last_shift = 0.0;
            return HessianModel::Augmented { rho: r };
        }
        if r >= set.max_augmentation {
            break;
        }
        r = if r == 0.0 { 1e-3 } else { (r * 10.0).min(set.max_augmentation) };
    }
    // the reduced Hessian is indefinite here: shift it by delta I, the
    // smallest of an IPOPT-like ladder (start at delta_last / 3, grow by 8)
    let mut d = if mem.last_shift > 0.0 { (mem.last_shift / 3.0).max(1e-12) } else { 1e-4 };
    loop {
        qp.fill_p(&cvx.exact, vars, n, cvx.reg + d, r, augs);
        if qp.p_is_positive_definite() {
            (mem.last_shift, mem.shift) = (d, d);
            return HessianModel::Augmented { rho: r };
        }
        d *= if mem.last_shift > 0.0 { 8.0 } else { 100.0 };
        if d > 1e12 {
            return HessianModel::Projected;
        }
    }
}

/// The QP's linear term: `q = g - rho A_S^T b_S` (b = -c on constraint
/// rows, the distance to the bound on bound rows) over the augmented rows.
fn set_q<P: NlpProblem + ?Sized>(sqp: &Sqp<'_, P>, qp: &mut Qp, it: &Iterate, cvx: &Convexified, aug: f64) {
    let (n, m) = (sqp.lay.n, it.y.len());
    qp.q.iter_mut().for_each(|v| *v = 0.0);
    qp.q[..n].copy_from_slice(&it.sc.g);
    if aug > 0.0 {
        let mut bs = vec![0.0; qp.a.nrows];
        for i in 0..m {
            if cvx.aug_rows[i] {
                bs[i] = -aug * qp.b[i];
            }
        }
        for (k, &i) in sqp.lay.upper.iter().enumerate() {
            if cvx.aug_diag[i] && it.z_up[k] > ACTIVE_MULTIPLIER && qp.b[m + k] < ON_BOUND {
                bs[m + k] = -aug * qp.b[m + k];
            }
        }
        let nu_ = sqp.lay.upper.len();
        for (k, &i) in sqp.lay.lower.iter().enumerate() {
            if cvx.aug_diag[i] && it.z_lo[k] > ACTIVE_MULTIPLIER && qp.b[m + nu_ + k] < ON_BOUND {
                bs[m + nu_ + k] = -aug * qp.b[m + nu_ + k];
            }
        }
        qp.a.tr_mul_add(&bs, &mut qp.q);
    }
}

/// The direction from the QP chain: the regular QP (up to four attempts:
/// without the step box when that made it infeasible, with the projected
/// Hessian and more regularisation after a numerical failure), else the
/// elastic QP. `None`: even the elastic QP failed.
fn compute_direction<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    qps: &mut Subproblems,
    it: &Iterate,
    mem: &mut Memory,
    cvx: &mut Convexified,
) -> Result<Option<Direction>, Error> {
    let (set, n, m) = (sqp.set, sqp.lay.n, it.y.len());
    let mut solved = None;
    let tq = Instant::now();
    let qp = &mut qps.regular;
    for _attempt in 0..4 {
        fill_b(sqp, &it.sc.c, &it.wh, &mut qp.b, None);
        set_q(sqp, qp, it, cvx, mem.model.rho());
        let QpSolution { status: st, x, z, iterations, backend, .. } = qp.solve(set)?;
        mem.profile.count_qp(backend);
        match st {
            QpStatus::Solved | QpStatus::AlmostSolved => {
                solved = Some((x, z, iterations, false));
                break;
            }
            QpStatus::PrimalInfeasible | QpStatus::AlmostPrimalInfeasible => {
                // the step box may be what makes the linearisation infeasible: drop it once
                if sqp.delta < set.step_box {
                    sqp.delta = set.step_box;
                    continue;
                }
                break;
            }
            _ => {
                // a numerical failure: the projected Hessian with more regularisation
                cvx.reg = (cvx.reg * 100.0).max(1e-8);
                let pe = cvx.projected.get_or_insert_with(|| sqp.projected_elements());
                qp.fill_p(pe, &sqp.element_vars, n, cvx.reg, 0.0, None);
                mem.model = HessianModel::Projected;
            }
        }
    }
    if solved.is_none() {
        // elastic (l1) QP: always feasible; the projected Hessian (no augmentation)
        let nu_el = mem.nu.max(1.0);
        let pe = cvx.projected.get_or_insert_with(|| sqp.projected_elements());
        let eqp = qps.elastic(sqp);
        sqp.fill_a(&it.ev, eqp);
        eqp.fill_p(pe, &sqp.element_vars, n, cvx.reg, 0.0, None);
        eqp.q.iter_mut().for_each(|v| *v = nu_el);
        eqp.q[..n].copy_from_slice(&it.sc.g);
        fill_b(sqp, &it.sc.c, &it.wh, &mut eqp.b, None);
        let nb = sqp.lay.upper.len() + sqp.lay.lower.len();
        for k in 0..(2 * sqp.lay.m_e + sqp.lay.m_i) {
            eqp.b[m + nb + k] = 0.0;
        }
        let QpSolution { status: st, x, z, iterations, backend, .. } = eqp.solve(set)?;
        mem.profile.count_qp(backend);
        if !matches!(st, QpStatus::Solved | QpStatus::AlmostSolved) {
            mem.profile.qp += tq.elapsed().as_secs_f64();
            return Ok(None);
        }
        solved = Some((x, z, iterations, true));
    }
    mem.profile.qp += tq.elapsed().as_secs_f64();
    let (x, z, qp_iterations, elastic) = solved.expect("set above");
    let nu_ = sqp.lay.upper.len();
    // multipliers of rows where the step box, not the bound, was the limit are not bound multipliers
    let z_up = (0..nu_).map(|i| if sqp.hi[i] - it.wh[i] <= sqp.delta { z[m + i] } else { 0.0 }).collect();
    let z_lo = (0..n).map(|i| if it.wh[i] - sqp.lo[i] <= sqp.delta { z[m + nu_ + i] } else { 0.0 }).collect();
    let linear_violation = if elastic { x[n..].iter().map(|v| v.max(0.0)).sum::<f64>() } else { 0.0 };
    Ok(Some(Direction { d: x[..n].to_vec(), y: z[..m].to_vec(), z_up, z_lo, qp_iterations, elastic, linear_violation }))
}

/// The backtracking line search along the direction, each trial judged by
/// [`accepts`], with a second-order correction of a rejected full step; a
/// filter search that finds no step from an infeasible point restores.
fn try_step<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    qps: &mut Subproblems,
    it: &Iterate,
    mem: &mut Memory,
    cvx: &Convexified,
    dir: Direction,
) -> Result<Next, Error> {
    let (set, n, m, nnz) = (sqp.set, sqp.lay.n, it.y.len(), sqp.jac.len());
    let (viol0, v1) = sqp.violation(&it.sc.c);
    if !dir.elastic && viol0 <= set.tol_primal {
        // the QP's multipliers may prove the current point a KKT point: then its step is
        // at the level of rounding, where a line search cannot judge it; stop here
        let (stat_qp, comp_qp) = sqp.kkt_residuals(&it.ev, &it.sc, &it.wh, &dir.y, &dir.z_up, &dir.z_lo);
        if stat_qp <= set.tol_stationarity && comp_qp <= set.tol_complementarity {
            return Ok(Next::KeepPoint(dir));
        }
    }
    let ymax = dir.y.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if !dir.elastic {
        mem.nu = mem.nu.max(1.1 * ymax + 1e-6);
    }
    let d = &dir.d;
    let gd: f64 = it.sc.g.iter().zip(d).map(|(g, d)| g * d).sum();
    if dir.elastic && (v1 - dir.linear_violation) <= 1e-6 * v1.max(1e-12) {
        // the elastic step does not reduce the linearised violation: is any step able to?
        if feasibility_stalled(sqp, qps.elastic(sqp), &it.sc.c, &it.wh, v1, set)? {
            return Ok(Next::End(SqpStatus::Infeasible));
        }
        return Ok(Next::RaisePenalty(dir.qp_iterations));
    }
    let dd = gd - mem.nu * (v1 - dir.linear_violation);
    let qp = &mut qps.regular;
    // J d (scaled) for the second-order correction
    let jd = {
        let mut full = vec![0.0; qp.a.nrows];
        qp.a.mul_add(d, &mut full);
        full.truncate(m);
        full
    };
    let phi0 = sqp.merit(&it.sc, mem.nu);
    let mut alpha = 1.0;
    let mut ev_t = Evaluation::new(n, m, nnz);
    loop {
        let wt: Vec<f64> = (0..n).map(|i| (it.wh[i] + alpha * d[i]).clamp(sqp.lo[i], sqp.hi[i])).collect();
        let te = Instant::now();
        let ok = sqp.evaluate(&wt, &mut ev_t);
        mem.profile.evaluation += te.elapsed().as_secs_f64();
        if ok {
            let st = sqp.scaled(&ev_t);
            if accepts(sqp, mem, &dir, (v1, it.sc.f, phi0), &st, (gd, dd), alpha) {
                let trial = Trial { wh: wt, ev: ev_t, sc: st, alpha, second_order_correction: false };
                return Ok(Next::Take(trial, dir));
            }
            if alpha == 1.0 && set.second_order_correction && !dir.elastic {
                // second-order correction: J d_soc = -c(w + d) + J d, same Hessian
                fill_b(sqp, &st.c, &it.wh, &mut qp.b, Some(&jd));
                // with the augmentation, q must see the shifted right-hand sides too
                set_q(sqp, qp, it, cvx, mem.model.rho());
                let tq = Instant::now();
                let soc = qp.solve(set)?;
                mem.profile.count_qp(soc.backend);
                mem.profile.qp += tq.elapsed().as_secs_f64();
                if soc.solved() {
                    let ws: Vec<f64> = (0..n).map(|i| (it.wh[i] + soc.x[i]).clamp(sqp.lo[i], sqp.hi[i])).collect();
                    let mut ev_s = Evaluation::new(n, m, nnz);
                    let te = Instant::now();
                    let ok = sqp.evaluate(&ws, &mut ev_s);
                    mem.profile.evaluation += te.elapsed().as_secs_f64();
                    if ok {
                        let ss = sqp.scaled(&ev_s);
                        if accepts(sqp, mem, &dir, (v1, it.sc.f, phi0), &ss, (gd, dd), 1.0) {
                            let trial = Trial { wh: ws, ev: ev_s, sc: ss, alpha, second_order_correction: true };
                            return Ok(Next::Take(trial, dir));
                        }
                    }
                }
            }
        }
        alpha *= set.backtrack;
        if alpha < set.min_step {
            break;
        }
    }
    if dir.elastic {
        if feasibility_stalled(sqp, qps.elastic(sqp), &it.sc.c, &it.wh, v1, set)? {
            return Ok(Next::End(SqpStatus::Infeasible));
        }
        if mem.nu < set.max_penalty {
            return Ok(Next::RaisePenalty(dir.qp_iterations));
        }
    }
    if set.line_search == LineSearch::Filter && viol0 > set.tol_primal {
        return Ok(Next::Restore);
    }
    Ok(Next::End(SqpStatus::LineSearchFailed))
}

/// Whether the line search takes the trial point `st` at step length
/// `alpha`: by the filter (augmented after a violation step), or by the
/// Armijo test on the l1 merit function (always for an elastic direction,
/// whose penalty the elastic QP itself weighs). `current` holds the l1
/// violation, the scaled objective and the merit at the current point,
/// `slopes` the objective's slope `g'd` and the merit's model slope.
fn accepts<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    mem: &mut Memory,
    dir: &Direction,
    current: (f64, f64, f64),
    st: &Scaled,
    slopes: (f64, f64),
    alpha: f64,
) -> bool {
    let (set, (theta, phi, merit0), (gd, dd)) = (sqp.set, current, slopes);
    if set.line_search == LineSearch::L1Merit || dir.elastic {
        return sqp.merit(st, mem.nu) <= merit0 + set.armijo * alpha * dd;
    }
    match mem.filter.judge((theta, phi), (sqp.violation(&st.c).1, st.f), gd, alpha, set.armijo) {
        Verdict::Rejected => false,
        Verdict::ObjectiveStep => true,
        Verdict::ViolationStep => {
            mem.filter.augment(theta, phi);
            true
        }
    }
}

/// Moves to the accepted point: the multipliers move by the step length
/// (whole after a second-order correction), and the step box follows the
/// line search (reset under the augmented model, shrunk to a backtracked
/// step, doubled after a full step that used more than half of it).
fn accept_step<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    it: &mut Iterate,
    mem: &mut Memory,
    trial: Trial,
    dir: &Direction,
    stat: f64,
) {
    let set = sqp.set;
    let Trial { wh, ev, sc, alpha, second_order_correction: soc } = trial;
    let step = (0..sqp.lay.n).fold(0.0f64, |a, i| a.max((wh[i] - it.wh[i]).abs()));
    let a_mult = if soc { 1.0 } else { alpha };
    for (y, y_qp) in it.y.iter_mut().zip(&dir.y) {
        *y += a_mult * (y_qp - *y);
    }
    for (z, z_qp) in it.z_up.iter_mut().zip(&dir.z_up) {
        *z += a_mult * (z_qp - *z);
    }
    for (z, z_qp) in it.z_lo.iter_mut().zip(&dir.z_lo) {
        *z += a_mult * (z_qp - *z);
    }
    let was_augmented = matches!(mem.model, HessianModel::Augmented { .. });
    mem.try_augmented = match set.convexification {
        Convexification::Exact => true,
        _ if was_augmented => alpha == 1.0,
        _ => alpha == 1.0 && sqp.violation(&sc.c).0 < 1e-6 && stat < 1e-4,
    };
    let dmax = dir.d.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if was_augmented && set.convexification == Convexification::Augmented {
        sqp.delta = set.step_box;
    } else if alpha < 1.0 && !soc {
        if set.convexification != Convexification::Exact {
            sqp.delta = (alpha * dmax).max(1e-8);
        }
    } else if dmax > 0.5 * sqp.delta {
        sqp.delta = (2.0 * sqp.delta).min(MAX_STEP_BOX);
    }
    (it.wh, it.ev, it.sc) = (wh, ev, sc);
    mem.last =
        LastStep { step, alpha, qp_iterations: dir.qp_iterations, elastic: dir.elastic, second_order_correction: soc };
}

/// The feasibility test of a stalled elastic step: minimise the linearised
/// l1 violation alone (objective dropped, a unit proximal term keeps the step
/// local). If even that cannot reduce the violation, the iterate is a
/// stationary point of the violation: the problem is locally infeasible.
fn feasibility_stalled<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    eqp: &mut Qp,
    c: &[f64],
    wh: &[f64],
    v1: f64,
    settings: &SqpSettings,
) -> Result<bool, Error> {
    Ok(match feasibility_step(sqp, eqp, c, wh, 1.0, settings)? {
        Some((_, lin)) => v1 > settings.tol_primal && lin >= v1 * (1.0 - 1e-6) - 1e-12,
        None => false,
    })
}

/// The feasibility QP: minimise the linearised l1 violation plus a unit
/// proximal term; returns the step and the linearised violation after it.
fn feasibility_step<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    eqp: &mut Qp,
    c: &[f64],
    wh: &[f64],
    proximal: f64,
    settings: &SqpSettings,
) -> Result<Option<(Vec<f64>, f64)>, Error> {
    let n = sqp.lay.n;
    eqp.p.clear();
    for i in 0..n {
        eqp.p.add(i, proximal);
    }
    eqp.q.iter_mut().for_each(|v| *v = 1.0);
    eqp.q[..n].iter_mut().for_each(|v| *v = 0.0);
    fill_b(sqp, c, wh, &mut eqp.b, None);
    let m = c.len();
    let nb = sqp.lay.upper.len() + sqp.lay.lower.len();
    for k in 0..(2 * sqp.lay.m_e + sqp.lay.m_i) {
        eqp.b[m + nb + k] = 0.0;
    }
    let QpSolution { status: st, x, .. } = eqp.solve(settings)?;
    if !matches!(st, QpStatus::Solved | QpStatus::AlmostSolved) {
        return Ok(None);
    }
    let lin: f64 = x[n..].iter().map(|v| v.max(0.0)).sum();
    Ok(Some((x[..n].to_vec(), lin)))
}

/// Right-hand sides: `-c` for the constraint rows (plus `J d` for a
/// second-order correction, whose constraints are `c(w + d) + J (d_soc - d)`),
/// distances to the bounds for the bound rows.
fn fill_b<P: NlpProblem + ?Sized>(sqp: &Sqp<'_, P>, c: &[f64], wh: &[f64], b: &mut [f64], jd: Option<&[f64]>) {
    let m = c.len();
    for i in 0..m {
        b[i] = -c[i] + jd.map_or(0.0, |jd| jd[i]);
    }
    let delta = sqp.delta;
    let mut row = m;
    for &i in &sqp.lay.upper {
        b[row] = (sqp.hi[i] - wh[i]).min(delta);
        row += 1;
    }
    for &i in &sqp.lay.lower {
        b[row] = (wh[i] - sqp.lo[i]).min(delta);
        row += 1;
    }
}
