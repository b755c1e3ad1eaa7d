//! What a solve returns: its status, the iteration history, the profile.

use serde::{Deserialize, Serialize};

use crate::qp::Backend;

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
    pub(super) fn count_qp(&mut self, backend: Backend) {
        self.qp_solves += 1;
        self.qp_shortcuts += usize::from(backend == Backend::ActiveSetShortcut);
    }
}
