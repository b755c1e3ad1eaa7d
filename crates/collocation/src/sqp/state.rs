//! The solver's state: the scaled problem ([`Sqp`]), the iterate, and what
//! one iteration passes to the next ([`Memory`]).

use std::time::Instant;

use nalgebra::{DMatrix, SymmetricEigen};

use super::settings::SqpSettings;
use super::solution::{IterationRecord, Profile, SqpSolution, SqpStatus};
use crate::Error;
use crate::filter::Filter;
use crate::nlp::{Evaluation, HessianElement, NlpProblem};

pub(super) struct Scaled {
    pub(super) f: f64,
    pub(super) g: Vec<f64>,
    pub(super) c: Vec<f64>,
}

/// The sizes of the problem and the variables with an upper and a lower
/// bound row in the QP (every variable: its bound, or the step box).
pub(super) struct Layout {
    pub(super) n: usize,
    pub(super) m_e: usize,
    pub(super) m_i: usize,
    pub(super) upper: Vec<usize>,
    pub(super) lower: Vec<usize>,
}

/// The SQP solver state for one problem.
pub(super) struct Sqp<'a, P: NlpProblem + ?Sized> {
    pub(super) prob: &'a mut P,
    pub(super) set: &'a SqpSettings,
    pub(super) lay: Layout,
    pub(super) jac: Vec<(usize, usize)>,
    pub(super) scale: Vec<f64>,
    pub(super) lo: Vec<f64>,
    pub(super) hi: Vec<f64>,
    pub(super) sigma_f: f64,
    /// The floor of the stationarity test's reference (see the module docs).
    pub(super) stationarity_floor: f64,
    pub(super) sigma_c: Vec<f64>,
    pub(super) elements: Vec<HessianElement>,
    /// The variables of each Hessian element.
    pub(super) element_vars: Vec<Vec<usize>>,
    /// Step box (max norm, scaled variables) of the QP.
    pub(super) delta: f64,
}

impl<'a, P: NlpProblem + ?Sized> Sqp<'a, P> {
    /// The solver state of `problem` after checking its sizes and structure
    /// against a start of `n0` variables.
    pub(super) fn new(problem: &'a mut P, w0: &[f64], settings: &'a SqpSettings) -> Result<Self, Error> {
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
    pub(super) fn scale_by_gradients(&mut self, ev: &Evaluation) {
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
    pub(super) fn finish(
        &self,
        status: SqpStatus,
        it: &Iterate,
        stationarity: f64,
        mem: Memory,
        t0: Instant,
    ) -> SqpSolution {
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
    pub(super) fn unscaled_violation(&self, ev: &Evaluation) -> f64 {
        let mut vmax = 0.0f64;
        for (i, &ci) in ev.constraints.iter().enumerate() {
            vmax = vmax.max(if i < self.lay.m_e { ci.abs() } else { ci.max(0.0) });
        }
        vmax
    }

    pub(super) fn unscale(&self, wh: &[f64]) -> Vec<f64> {
        wh.iter().zip(&self.scale).map(|(w, s)| w * s).collect()
    }

    pub(super) fn evaluate(&mut self, wh: &[f64], ev: &mut Evaluation) -> bool {
        let w = self.unscale(wh);
        self.prob.evaluate(&w, ev);
        ev.is_finite()
    }

    pub(super) fn scaled(&self, ev: &Evaluation) -> Scaled {
        Scaled {
            f: self.sigma_f * ev.objective,
            g: ev.gradient.iter().zip(&self.scale).map(|(g, s)| self.sigma_f * g * s).collect(),
            c: ev.constraints.iter().zip(&self.sigma_c).map(|(c, s)| c * s).collect(),
        }
    }

    /// Relative stationarity and complementarity of the scaled problem at
    /// `wh` with multipliers `y` (constraints) and `z_up`, `z_lo` (bounds).
    pub(super) fn kkt_residuals(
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

    pub(super) fn violation(&self, c: &[f64]) -> (f64, f64) {
        let (mut vmax, mut v1) = (0.0f64, 0.0);
        for (i, &ci) in c.iter().enumerate() {
            let v = if i < self.lay.m_e { ci.abs() } else { ci.max(0.0) };
            vmax = vmax.max(v);
            v1 += v;
        }
        (vmax, v1)
    }

    pub(super) fn merit(&self, s: &Scaled, nu: f64) -> f64 {
        s.f + nu * self.violation(&s.c).1
    }

    /// Hessian elements of the scaled Lagrangian (exact, symmetrised) into `self.elements`.
    pub(super) fn exact_hessian(&mut self, wh: &[f64], y: &[f64]) {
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
    pub(super) fn projected_elements(&self) -> Vec<Vec<f64>> {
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
pub(super) struct Iterate {
    /// Scaled variables.
    pub(super) wh: Vec<f64>,
    pub(super) ev: Evaluation,
    pub(super) sc: Scaled,
    /// Multipliers of the scaled constraints.
    pub(super) y: Vec<f64>,
    /// Multipliers of the upper and the lower bound rows.
    pub(super) z_up: Vec<f64>,
    pub(super) z_lo: Vec<f64>,
}

/// What the step into the current iterate did (its iteration record).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct LastStep {
    pub(super) step: f64,
    pub(super) alpha: f64,
    pub(super) qp_iterations: u32,
    pub(super) elastic: bool,
    pub(super) second_order_correction: bool,
}

/// The Hessian of an iteration's QP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum HessianModel {
    /// The exact Hessian plus `rho A_S^T A_S` over the active rows `S`
    /// (shifted by `Memory::shift` where that alone was not convex).
    Augmented { rho: f64 },
    /// Each element projected onto the PSD cone.
    Projected,
}

impl HessianModel {
    /// The augmentation weight (0 for the projection).
    pub(super) fn rho(self) -> f64 {
        match self {
            Self::Augmented { rho } => rho,
            Self::Projected => 0.0,
        }
    }

    /// The iteration record's `augmentation` (negative: the projection).
    pub(super) fn recorded(self) -> f64 {
        match self {
            Self::Augmented { rho } => rho,
            Self::Projected => -1.0,
        }
    }
}

/// What the solver carries from one iteration to the next, besides the iterate.
pub(super) struct Memory {
    /// Penalty of the l1 merit function.
    pub(super) nu: f64,
    pub(super) model: HessianModel,
    /// Diagonal shift of this iteration's augmented Hessian (0: none).
    pub(super) shift: f64,
    /// The last nonzero shift: the next ladder starts at a third of it.
    pub(super) last_shift: f64,
    /// Whether the next iteration tries the augmented exact Hessian: after
    /// the element-wise model took a full step near feasibility, and as long
    /// as the augmented model's steps are taken whole.
    pub(super) try_augmented: bool,
    /// The lowest violation so far and the iterations since it last fell by 1%.
    pub(super) best_violation: f64,
    pub(super) stalled: usize,
    pub(super) last: LastStep,
    pub(super) history: Vec<IterationRecord>,
    pub(super) profile: Profile,
    /// The filter of [`LineSearch::Filter`].
    pub(super) filter: Filter,
    /// The filter's line search found no step away from feasibility: the
    /// next iteration restores.
    pub(super) restore_now: bool,
}

impl Memory {
    /// Whether the last recorded point meets the tolerances relaxed by
    /// `acceptable_factor`.
    pub(super) fn acceptable(&self, set: &SqpSettings) -> bool {
        let f = set.acceptable_factor;
        self.history.last().is_some_and(|r| {
            r.violation <= f * set.tol_primal
                && r.stationarity <= f * set.tol_stationarity
                && r.complementarity <= f * set.tol_complementarity
        })
    }
}
