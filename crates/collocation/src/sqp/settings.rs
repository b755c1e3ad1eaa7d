//! The SQP's settings, each with its default, and their `validate()`.

use hybrid_core::{InvalidSetting, settings};
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::qp::{QpDirectSolver, QpSettings};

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
    /// [`SqpStatus::Infeasible`](crate::SqpStatus::Infeasible); one that runs out first ends it
    /// [`SqpStatus::RestorationFailed`](crate::SqpStatus::RestorationFailed). Default 500.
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
    /// [`SqpStatus::Acceptable`](crate::SqpStatus::Acceptable). Default 100 (1e-6, 1e-4, 1e-4 with the
    /// default tolerances); 1 reports only `Converged` points as good.
    pub acceptable_factor: f64,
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
    /// The settings of the QP backends.
    pub(crate) fn qp(&self) -> QpSettings {
        QpSettings {
            tolerance: self.qp_tolerance,
            max_iterations: self.qp_max_iterations,
            direct_solver: self.qp_direct_solver,
        }
    }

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
