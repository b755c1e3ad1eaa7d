//! The QP subproblem of an SQP iteration and the backends that solve it.
//!
//! A QP is held in clarabel's standard form
//!
//! ```text
//! min 1/2 d'P d + q'd   s.t.   A d + s = b,   s in K
//! ```
//!
//! with `K` the zero cone of the equality rows followed by the non-negative
//! cone of the inequality and bound rows, and `P` its upper triangle.
//!
//! A [`QpBackend`] solves such a QP or declines it. A [`BackendChain`] tries
//! its backends in order: the first answer is the chain's, and every other
//! backend observes it (the active-set shortcut learns its working set from
//! clarabel's solutions). The SQP's chain is the [`ActiveSetShortcut`]
//! (declines unless its working set, the last solution's or at a first QP
//! the rows active at the iterate, gives the QP's KKT point, so it
//! changes what a step costs, never which step is taken) followed by
//! [`Clarabel`] (answers every QP, with its status). Elastic mode is not a
//! third backend of the same QP: it is a relaxed QP, with slack columns and
//! an l1 penalty on them, built and solved by a chain of its own when the
//! regular QP has no solution (`sqp::subproblem::compute_direction`).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus as QpStatus, SupportedConeT};
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::active_set::ActiveSet;
use crate::sparse::PatternMatrix;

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

/// What the backends take from the SQP's settings (`qp_tolerance`,
/// `qp_max_iterations`, `qp_direct_solver` of [`crate::SqpSettings`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct QpSettings {
    /// clarabel's feasibility and gap tolerance; the shortcut's KKT test is
    /// 10 times it.
    pub tolerance: f64,
    /// clarabel's iteration limit.
    pub max_iterations: u32,
    /// clarabel's direct solver.
    pub direct_solver: QpDirectSolver,
}

/// The data of one QP, borrowed from the SQP's pattern matrices.
#[derive(Clone, Copy)]
pub(crate) struct QpData<'a> {
    pub p: &'a PatternMatrix,
    pub a: &'a PatternMatrix,
    pub q: &'a Vec<f64>,
    pub b: &'a Vec<f64>,
    pub cones: &'a [SupportedConeT<f64>],
}

impl QpData<'_> {
    /// The number of equality rows (the zero cone, which comes first).
    fn equality_rows(&self) -> usize {
        match self.cones.first() {
            Some(SupportedConeT::ZeroConeT(k)) => *k,
            _ => 0,
        }
    }
}

/// Which backend answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Backend {
    ActiveSetShortcut,
    Clarabel,
}

/// A backend's answer: its status, the primal `x`, the multipliers `z`, the
/// slacks `s = b - A x`, and clarabel's iterations (0 for the shortcut).
pub(crate) struct QpSolution {
    pub status: QpStatus,
    pub x: Vec<f64>,
    pub z: Vec<f64>,
    pub s: Vec<f64>,
    pub iterations: u32,
    pub backend: Backend,
}

impl QpSolution {
    pub(crate) fn solved(&self) -> bool {
        matches!(self.status, QpStatus::Solved | QpStatus::AlmostSolved)
    }
}

/// A solver of the QPs of one pattern (the pattern is fixed across calls;
/// the values change).
pub(crate) trait QpBackend {
    /// Solves the QP, or declines it (`None`): the next backend is asked.
    fn solve(&mut self, qp: QpData<'_>, settings: &QpSettings) -> Result<Option<QpSolution>, Error>;

    /// A solution another backend of the chain found for the same QP.
    fn observe(&mut self, _solution: &QpSolution) {}
}

/// The active-set shortcut ([`crate::active_set`]) as a backend: it answers
/// only when the working set of the last solution on this pattern (for the
/// first QP, the rows active at the iterate), after at most a few
/// corrections, gives the QP's KKT point to `10 qp_tolerance`.
#[derive(Default)]
pub(crate) struct ActiveSetShortcut {
    /// Made on first use (it needs the pattern).
    active: Option<ActiveSet>,
}

impl QpBackend for ActiveSetShortcut {
    fn solve(&mut self, qp: QpData<'_>, settings: &QpSettings) -> Result<Option<QpSolution>, Error> {
        let act = self.active.get_or_insert_with(|| ActiveSet::new(qp.p, qp.a, qp.equality_rows()));
        Ok(act.solve(qp.p, qp.a, qp.q, qp.b, 10.0 * settings.tolerance).map(|(x, z, s)| QpSolution {
            status: QpStatus::Solved,
            x,
            z,
            s,
            iterations: 0,
            backend: Backend::ActiveSetShortcut,
        }))
    }

    fn observe(&mut self, solution: &QpSolution) {
        if let (QpStatus::Solved, Some(act)) = (solution.status, self.active.as_mut()) {
            act.set_working(&solution.z, &solution.s);
        }
    }
}

/// clarabel's interior-point method, set up anew for every QP it answers
/// (with its status). Its `update_data` keeps the equilibration of the QP it
/// was set up on, and the SQP's QP Hessians change by orders of magnitude
/// between iterations (the augmentation `rho` runs from 0 to 1e4): measured
/// on the biped's gait from the inverse-dynamics guess with clarabel
/// alone, updated in place the SQP stalls at `acceptable` after 45
/// iterations (0.98 s), set up anew it converges in 17 (0.39 s).
#[derive(Default)]
pub(crate) struct Clarabel;

impl QpBackend for Clarabel {
    fn solve(&mut self, qp: QpData<'_>, settings: &QpSettings) -> Result<Option<QpSolution>, Error> {
        let qs = DefaultSettings::<f64> {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            direct_solve_method: settings.direct_solver.clarabel_name().into(),
            max_iter: settings.max_iterations,
            tol_feas: settings.tolerance,
            tol_gap_abs: settings.tolerance,
            tol_gap_rel: settings.tolerance,
            ..Default::default()
        };
        let p: CscMatrix<f64> = qp.p.to_clarabel();
        let a: CscMatrix<f64> = qp.a.to_clarabel();
        let mut solver = DefaultSolver::new(&p, qp.q, &a, qp.b, qp.cones, qs)
            .map_err(|e| Error::Qp(format!("clarabel refused the QP: {e}")))?;
        solver.solve();
        let sol = solver.solution;
        Ok(Some(QpSolution {
            status: sol.status,
            x: sol.x,
            z: sol.z,
            s: sol.s,
            iterations: sol.iterations,
            backend: Backend::Clarabel,
        }))
    }
}

/// Backends tried in order on the QPs of one pattern.
pub(crate) struct BackendChain {
    links: Vec<Box<dyn QpBackend>>,
}

impl BackendChain {
    /// The SQP's chain: the active-set shortcut (when `shortcut`), then clarabel.
    pub(crate) fn new(shortcut: bool) -> Self {
        let mut links: Vec<Box<dyn QpBackend>> = Vec::with_capacity(2);
        if shortcut {
            links.push(Box::<ActiveSetShortcut>::default());
        }
        links.push(Box::<Clarabel>::default());
        Self { links }
    }

    /// The first answer of the chain; every other backend observes it.
    /// `Err` if no backend answers (a chain without a backend that answers
    /// every QP) or a backend refuses the data.
    pub(crate) fn solve(&mut self, qp: QpData<'_>, settings: &QpSettings) -> Result<QpSolution, Error> {
        for k in 0..self.links.len() {
            if let Some(solution) = self.links[k].solve(qp, settings)? {
                for (j, other) in self.links.iter_mut().enumerate() {
                    if j != k {
                        other.observe(&solution);
                    }
                }
                return Ok(solution);
            }
        }
        Err(Error::Qp("every QP backend declined the QP".into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The QP of the active-set tests (optimum by hand `d = (0.5, 0.7)`,
    /// `z = (0.2, 0, 0.3)`) with its cones.
    fn small_qp() -> (PatternMatrix, PatternMatrix, Vec<f64>, Vec<f64>, Vec<SupportedConeT<f64>>) {
        let (p, a, q, b) = crate::active_set::tests::small_qp();
        (p, a, q, b, vec![SupportedConeT::NonnegativeConeT(3)])
    }

    fn assert_optimum(sol: &QpSolution) {
        assert!(sol.solved(), "{:?}", sol.status);
        for (x, e) in sol.x.iter().zip([0.5, 0.7]) {
            assert!((x - e).abs() < 1e-7, "x = {:?}", sol.x);
        }
        for (z, e) in sol.z.iter().zip([0.2, 0.0, 0.3]) {
            assert!((z - e).abs() < 1e-7, "z = {:?}", sol.z);
        }
        for (s, e) in sol.s.iter().zip([0.0, 1.3, 0.0]) {
            assert!((s - e).abs() < 1e-7, "s = {:?}", sol.s);
        }
    }

    #[test]
    fn the_shortcut_answers_a_first_qp_from_the_rows_active_at_the_iterate() {
        let (p, a, q, b, cones) = small_qp();
        let qp = QpData { p: &p, a: &a, q: &q, b: &b, cones: &cones };
        let set = crate::SqpSettings::default().qp();
        let mut chain = BackendChain::new(true);
        for _ in 0..2 {
            let sol = chain.solve(qp, &set).unwrap();
            assert_eq!(sol.backend, Backend::ActiveSetShortcut);
            assert_eq!(sol.iterations, 0);
            assert_optimum(&sol);
        }
    }

    /// `min 1/2 |d|^2 - sum (3^i + 1) d_i` under `d_i <= 1`, `i < 13`: the
    /// optimum is `d = 1` with `z_i = 3^i`. From an empty working set the
    /// most violated row enters one per round (row `i` is violated by
    /// `3^i`, a third of row `i + 1`'s), so the shortcut needs 14 rounds,
    /// more than it takes.
    fn a_staircase_qp() -> (PatternMatrix, PatternMatrix, Vec<f64>, Vec<f64>, Vec<SupportedConeT<f64>>) {
        let n = 13;
        let diag: Vec<(usize, usize)> = (0..n).map(|i| (i, i)).collect();
        let mut p = PatternMatrix::new(n, n, &diag);
        let mut a = PatternMatrix::new(n, n, &diag);
        for k in 0..n {
            p.add(k, 1.0);
            a.add(k, 1.0);
        }
        let q = (0..n).map(|i| -(3f64.powi(i as i32) + 1.0)).collect();
        (p, a, q, vec![1.0; n], vec![SupportedConeT::NonnegativeConeT(n)])
    }

    #[test]
    fn a_qp_the_shortcut_cannot_finish_goes_to_clarabel_whose_working_set_it_then_uses() {
        let (p, a, q, b, cones) = a_staircase_qp();
        let qp = QpData { p: &p, a: &a, q: &q, b: &b, cones: &cones };
        let set = crate::SqpSettings::default().qp();
        let mut chain = BackendChain::new(true);
        // clarabel's gap tolerance is relative to an objective of about 3^13
        let check = |sol: &QpSolution, tol: f64| {
            assert!(sol.solved(), "{:?}", sol.status);
            for (i, (x, z)) in sol.x.iter().zip(&sol.z).enumerate() {
                let zi = 3f64.powi(i as i32);
                assert!((x - 1.0).abs() < tol, "x = {:?}", sol.x);
                assert!((z - zi).abs() < tol * zi, "z = {:?}", sol.z);
            }
        };
        let first = chain.solve(qp, &set).unwrap();
        assert_eq!(first.backend, Backend::Clarabel, "14 rounds needed: the shortcut declines");
        assert!(first.iterations > 0);
        check(&first, 1e-5);
        let second = chain.solve(qp, &set).unwrap();
        assert_eq!(second.backend, Backend::ActiveSetShortcut, "clarabel's active set solves the same QP");
        check(&second, 1e-12);
    }

    #[test]
    fn without_the_shortcut_clarabel_answers_every_qp() {
        let (p, a, q, b, cones) = small_qp();
        let qp = QpData { p: &p, a: &a, q: &q, b: &b, cones: &cones };
        let mut chain = BackendChain::new(false);
        for _ in 0..2 {
            let sol = chain.solve(qp, &crate::SqpSettings::default().qp()).unwrap();
            assert_eq!(sol.backend, Backend::Clarabel);
            assert_optimum(&sol);
        }
    }

    #[test]
    fn an_infeasible_qp_is_answered_with_its_status() {
        // d0 <= 0.5 and -d0 <= -0.6: no feasible point
        let (p, a) = crate::active_set::tests::one_variable(&[1.0, -1.0]);
        let (q, b, cones) = (vec![0.0], vec![0.5, -0.6], vec![SupportedConeT::NonnegativeConeT(2)]);
        let qp = QpData { p: &p, a: &a, q: &q, b: &b, cones: &cones };
        let sol = BackendChain::new(true).solve(qp, &crate::SqpSettings::default().qp()).unwrap();
        assert_eq!(sol.backend, Backend::Clarabel);
        assert!(
            matches!(sol.status, QpStatus::PrimalInfeasible | QpStatus::AlmostPrimalInfeasible),
            "{:?}",
            sol.status
        );
    }
}
