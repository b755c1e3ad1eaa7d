//! The nonlinear program the SQP solves:
//!
//! ```text
//! min f(w)  s.t.  c_E(w) = 0,  c_I(w) <= 0,  lo <= w <= hi
//! ```
//!
//! with a sparse constraint Jacobian of fixed pattern and a Hessian of the
//! Lagrangian given as a sum of small dense *elements* (each over a fixed
//! set of variables). Element-wise Hessians are what transcriptions produce
//! naturally (one per interval, one per event) and let the solver convexify
//! without destroying sparsity.

/// Values of one evaluation.
#[derive(Debug, Clone, Default)]
pub struct Evaluation {
    /// f(w)
    pub objective: f64,
    /// grad f(w) (dense, length n)
    pub gradient: Vec<f64>,
    /// c(w): the equalities first, then the inequalities (length m)
    pub constraints: Vec<f64>,
    /// Jacobian values in the order of [`NlpProblem::jacobian_structure`]
    pub jacobian: Vec<f64>,
}

impl Evaluation {
    /// Work space for a problem of the given sizes.
    pub fn new(n: usize, m: usize, nnz: usize) -> Self {
        Self { objective: 0.0, gradient: vec![0.0; n], constraints: vec![0.0; m], jacobian: vec![0.0; nnz] }
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.objective.is_finite()
            && self.gradient.iter().all(|v| v.is_finite())
            && self.constraints.iter().all(|v| v.is_finite())
            && self.jacobian.iter().all(|v| v.is_finite())
    }
}

/// A dense symmetric block of the Lagrangian Hessian over `vars`.
#[derive(Debug, Clone)]
pub struct HessianElement {
    /// Variables of the element (distinct indices).
    pub vars: Vec<usize>,
    /// Dense symmetric block, `vars.len()` square, row-major.
    pub values: Vec<f64>,
}

/// A nonlinear program with sparse derivatives.
pub trait NlpProblem {
    /// Number of variables n.
    fn num_variables(&self) -> usize;
    /// Number of equality constraints.
    fn num_equalities(&self) -> usize;
    /// Number of inequality constraints `c_I <= 0`.
    fn num_inequalities(&self) -> usize;
    /// Variable bounds (use infinities for none).
    fn bounds(&self) -> (Vec<f64>, Vec<f64>);
    /// Typical magnitude of each variable (the solver works with `w / scale`).
    /// Default `None`: the solver takes `max(1, |w0_i|)` from the start, so
    /// that a problem and its copy in variables multiplied by a constant take
    /// the same steps (see [`crate::SqpSettings::step_box`]).
    fn variable_scales(&self) -> Option<Vec<f64>> {
        None
    }
    /// `(row, column)` of every Jacobian entry (duplicates are summed).
    fn jacobian_structure(&self) -> Vec<(usize, usize)>;
    /// The variable sets of the Hessian elements (fixed).
    fn hessian_structure(&self) -> Vec<Vec<usize>>;
    /// Evaluates objective, gradient, constraints and Jacobian at `w`.
    fn evaluate(&mut self, w: &[f64], out: &mut Evaluation);
    /// Writes the element blocks of `hess(sigma f + sum_i y_i c_i)` at `w`
    /// (elements in the order of [`Self::hessian_structure`]).
    fn hessian(&mut self, w: &[f64], sigma: f64, y: &[f64], elements: &mut [HessianElement]);
}
