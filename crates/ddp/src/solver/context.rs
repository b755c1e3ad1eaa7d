//! What every iteration of a phase reads ([`Ctx`]) and the per-node data:
//! the penalties of a node and of the terminal (pre-impact) state, the
//! merit, and the forward pass (eq. 28).

use hybrid_core::{HessianBlocks, OptimalControlProblem, Rk4, StageWeights, StepData, StepHessian, events};
use nalgebra::{SMatrix, SVector};

use crate::{DdpSettings, Error, ImpactJacobian, Penalties, PeriodicProblem};

/// Penalty of one node: value, gradient and (Gauss-Newton plus, in the full
/// second-order mode, curvature) Hessian over `(x, u)`.
#[derive(Clone)]
pub(super) struct NodePenalty<const NX: usize, const NU: usize> {
    pub(super) value: f64,
    pub(super) gx: SVector<f64, NX>,
    pub(super) gu: SVector<f64, NU>,
    pub(super) h: HessianBlocks<NX, NU>,
    pub(super) violation: f64,
}

impl<const NX: usize, const NU: usize> Default for NodePenalty<NX, NU> {
    fn default() -> Self {
        Self { value: 0.0, gx: SVector::zeros(), gu: SVector::zeros(), h: HessianBlocks::zeros(), violation: 0.0 }
    }
}

pub(super) struct Node<const NX: usize, const NU: usize> {
    pub(super) step: StepData<NX, NU>,
    pub(super) pen: NodePenalty<NX, NU>,
    /// l_zz for the Gauss-Newton mode (the Gauss-Newton Hessian of the
    /// one-step cost, [`Rk4::linearize_gauss_newton`]), or the last
    /// contracted second-order term in the full mode.
    pub(super) lzz: StepHessian<NX, NU>,
    pub(super) k: SMatrix<f64, NU, NX>,
    pub(super) du: SVector<f64, NU>,
    pub(super) vx: SVector<f64, NX>,
    pub(super) vxx: SMatrix<f64, NX, NX>,
}

/// The quadratic model of the value at the start of the period (the wrap).
#[derive(Clone, Copy)]
pub(super) struct Wrap<const NX: usize> {
    pub(super) v: f64,
    pub(super) vx: SVector<f64, NX>,
    pub(super) vxx: SMatrix<f64, NX, NX>,
    pub(super) dv1: f64,
    pub(super) dv2: f64,
}

/// Terminal (pre-impact) data at `x_N` that does not depend on the value.
pub(super) struct Terminal<const NX: usize> {
    pub(super) value: f64,
    pub(super) gx: SVector<f64, NX>,
    pub(super) hxx: SMatrix<f64, NX, NX>,
    pub(super) h: SVector<f64, NX>,
    pub(super) hx: SMatrix<f64, NX, NX>,
    /// The Jacobian through which the value after the impact is pulled back:
    /// `H_x` (eqs. 25-26) or the saltation matrix.
    pub(super) jump: SMatrix<f64, NX, NX>,
    pub(super) violation: f64,
}

/// What every iteration of a phase reads: the system, the problem, the
/// settings, the phase and the discount per grid step.
pub(super) struct Ctx<'a, Sys, const NX: usize, const NU: usize> {
    pub(super) sys: &'a Sys,
    pub(super) prob: &'a PeriodicProblem<NX, NU>,
    pub(super) set: &'a DdpSettings,
    pub(super) phase: Phase,
    pub(super) rk4: Rk4,
    pub(super) lambda: f64,
    pub(super) x_start: &'a [SVector<f64, NX>],
    pub(super) u_start: &'a [SVector<f64, NU>],
}

impl<'a, Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> Ctx<'a, Sys, NX, NU> {
    /// The context of `phase` from the start `problem`, after checking its sizes.
    pub(super) fn new(
        sys: &'a Sys,
        problem: &'a PeriodicProblem<NX, NU>,
        set: &'a DdpSettings,
        phase: Phase,
    ) -> Result<Self, Error> {
        let n = problem.controls.len();
        if n == 0 || problem.states.len() != n + 1 {
            return Err(Error::Problem(format!(
                "need N >= 1 controls and N + 1 states, got {} and {}",
                n,
                problem.states.len()
            )));
        }
        if !(problem.dt.is_finite() && problem.dt > 0.0) {
            return Err(Error::Problem(format!("dt must be positive, got {}", problem.dt)));
        }
        let lambda = (-sys.discount_rate() * problem.dt).exp();
        if set.periodic_wrap && !(lambda < 1.0) {
            return Err(Error::Problem("the periodic infinite-horizon value needs a discount rate beta > 0".into()));
        }
        Ok(Self {
            sys,
            prob: problem,
            set,
            phase,
            rk4: Rk4::new(1),
            lambda,
            x_start: &problem.states,
            u_start: &problem.controls,
        })
    }

    /// Penalty of node `k` at `(x, u)`; with `derivatives` also its gradient and Hessian.
    pub(super) fn node_penalty(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        derivatives: bool,
    ) -> NodePenalty<NX, NU> {
        let mut out = NodePenalty::default();
        self.add_bounds_and_deviation(k, x, u, &mut out);
        self.add_path_constraints(x, u, derivatives, &mut out);
        self.add_node_constraints(k, x, derivatives, &mut out);
        out
    }

    /// The state and control bounds at `(x, u)` and the deviation from the
    /// start of node `k`, added to `out`.
    fn add_bounds_and_deviation(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        out: &mut NodePenalty<NX, NU>,
    ) {
        let w = &self.phase.penalties;
        let p = self.prob;
        // state and control bounds
        for i in 0..NX {
            for (viol, sign) in [(x[i] - p.state_upper[i], 1.0), (p.state_lower[i] - x[i], -1.0)] {
                if viol > 0.0 {
                    out.value += 0.5 * w.state_bounds * viol * viol;
                    out.violation = out.violation.max(viol);
                    out.gx[i] += w.state_bounds * viol * sign;
                    out.h.xx[(i, i)] += w.state_bounds;
                }
            }
        }
        for i in 0..NU {
            for (viol, sign) in [(u[i] - p.control_upper[i], 1.0), (p.control_lower[i] - u[i], -1.0)] {
                if viol > 0.0 {
                    out.value += 0.5 * w.control_bounds * viol * viol;
                    out.violation = out.violation.max(viol);
                    out.gu[i] += w.control_bounds * viol * sign;
                    out.h.uu[(i, i)] += w.control_bounds;
                }
            }
        }
        // deviation from the start
        let dx = x - self.x_start[k];
        let du = u - self.u_start[k];
        out.value += 0.5 * w.deviation_state * dx.norm_squared() + 0.5 * w.deviation_control * du.norm_squared();
        out.gx += dx * w.deviation_state;
        out.gu += du * w.deviation_control;
        for i in 0..NX {
            out.h.xx[(i, i)] += w.deviation_state;
        }
        for i in 0..NU {
            out.h.uu[(i, i)] += w.deviation_control;
        }
    }

    /// The path constraints at `(x, u)`, added to `out` (with `derivatives`,
    /// their gradient and Hessian where a penalty is active).
    fn add_path_constraints(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        derivatives: bool,
        out: &mut NodePenalty<NX, NU>,
    ) {
        let w = &self.phase.penalties;
        let np = self.sys.num_path_constraints();
        if np > 0 && w.path > 0.0 {
            let mut b = [0.0; 64];
            self.sys.path_constraints(x, u, &mut b[..np]);
            // the Jacobians only where a penalty is active (zeroing them is part of every call)
            let mut jac = if derivatives && b[..np].iter().any(|v| *v > 0.0) {
                Some(([[0.0; NX]; 64], [[0.0; NU]; 64]))
            } else {
                None
            };
            if let Some((bx, bu)) = jac.as_mut() {
                // the values stay those of `path_constraints`, as in the merit
                let mut bj = [0.0; 64];
                self.sys.path_jacobian(
                    x,
                    u,
                    &mut bj[..np],
                    &mut bx.as_flattened_mut()[..np * NX],
                    &mut bu.as_flattened_mut()[..np * NU],
                );
            }
            let mut weights = [0.0; 64];
            let mut any = false;
            for j in 0..np {
                if b[j] > 0.0 {
                    any = true;
                    out.value += 0.5 * w.path * b[j] * b[j];
                    out.violation = out.violation.max(b[j]);
                    if let Some((bx, bu)) = jac.as_ref() {
                        let gx: SVector<f64, NX> = SVector::from_fn(|i, _| bx[j][i]);
                        let gu: SVector<f64, NU> = SVector::from_fn(|i, _| bu[j][i]);
                        out.gx += gx * (w.path * b[j]);
                        out.gu += gu * (w.path * b[j]);
                        out.h.xx += gx * gx.transpose() * w.path;
                        out.h.xu += gx * gu.transpose() * w.path;
                        out.h.uu += gu * gu.transpose() * w.path;
                        weights[j] = w.path * b[j];
                    }
                }
            }
            if derivatives && any && self.phase.second_order {
                let mut hb = HessianBlocks::zeros();
                self.sys.stage_hessian(x, u, &StageWeights::path_only(&weights[..np]), &mut hb);
                out.h.add_scaled(1.0, &hb);
            }
        }
    }

    /// The node constraints of interior node `k` at `x`, added to `out`
    /// (with `derivatives`, their gradient and Hessian where a penalty is
    /// active).
    fn add_node_constraints(&self, k: usize, x: &SVector<f64, NX>, derivatives: bool, out: &mut NodePenalty<NX, NU>) {
        let w = &self.phase.penalties;
        let nn = self.sys.num_node_constraints();
        if k >= 1 && nn > 0 && w.node > 0.0 {
            let mut s = [0.0; 64];
            self.sys.node_constraints(x, &mut s[..nn]);
            let mut jac = if derivatives && s[..nn].iter().any(|v| *v > 0.0) { Some([[0.0; NX]; 64]) } else { None };
            if let Some(sx) = jac.as_mut() {
                let mut sj = [0.0; 64];
                events::node_constraints_jacobian(self.sys, x, &mut sj[..nn], &mut sx.as_flattened_mut()[..nn * NX]);
            }
            let mut weights = [0.0; 64];
            let mut any = false;
            for j in 0..nn {
                if s[j] > 0.0 {
                    any = true;
                    out.value += 0.5 * w.node * s[j] * s[j];
                    out.violation = out.violation.max(s[j]);
                    let Some(sx) = jac.as_ref() else { continue };
                    let g: SVector<f64, NX> = SVector::from_fn(|i, _| sx[j][i]);
                    out.gx += g * (w.node * s[j]);
                    out.h.xx += g * g.transpose() * w.node;
                    weights[j] = w.node * s[j];
                }
            }
            if derivatives && any && self.phase.second_order {
                out.h.xx += events::node_constraints_hessian(self.sys, x, &weights[..nn]);
            }
        }
    }

    /// Terminal data at `x_N` with the periodicity measured against `x0`;
    /// `u_last`, `u_first` are the controls before and after the impact (for
    /// the saltation matrix).
    pub(super) fn terminal(
        &self,
        xn: &SVector<f64, NX>,
        x0: &SVector<f64, NX>,
        u_last: &SVector<f64, NU>,
        u_first: &SVector<f64, NU>,
        derivatives: bool,
    ) -> Terminal<NX> {
        let w = &self.phase.penalties;
        let p = self.prob;
        let n = self.prob.controls.len();
        let mut value;
        let mut gx = SVector::<f64, NX>::zeros();
        let mut hxx = SMatrix::<f64, NX, NX>::zeros();
        let mut violation = 0.0f64;
        // impact cost
        let (phi, phix, phixx) = if derivatives {
            events::impact_cost_derivatives(self.sys, xn)
        } else {
            (self.sys.impact_cost(xn), SVector::zeros(), SMatrix::zeros())
        };
        value = phi;
        gx += phix;
        hxx += phixx;
        // guard
        let (g, ggx, ggxx) = if derivatives {
            events::guard_derivatives(self.sys, xn)
        } else {
            (self.sys.guard(xn), SVector::zeros(), SMatrix::zeros())
        };
        value += 0.5 * w.guard * g * g;
        violation = violation.max(g.abs());
        gx += ggx * (w.guard * g);
        hxx += ggx * ggx.transpose() * w.guard;
        if self.phase.second_order {
            hxx += ggxx * (w.guard * g);
        }
        self.add_impact_constraints(xn, derivatives, (&mut value, &mut violation), &mut gx, &mut hxx);
        // state bounds and deviation at x_N
        for i in 0..NX {
            for (viol, sign) in [(xn[i] - p.state_upper[i], 1.0), (p.state_lower[i] - xn[i], -1.0)] {
                if viol > 0.0 {
                    value += 0.5 * w.state_bounds * viol * viol;
                    violation = violation.max(viol);
                    gx[i] += w.state_bounds * viol * sign;
                    hxx[(i, i)] += w.state_bounds;
                }
            }
        }
        let dx = xn - self.x_start[n];
        value += 0.5 * w.deviation_state * dx.norm_squared();
        gx += dx * w.deviation_state;
        for i in 0..NX {
            hxx[(i, i)] += w.deviation_state;
        }
        // periodicity H(x_N) = x_0
        let (h, hx) =
            if derivatives { events::reset_jacobian(self.sys, xn) } else { (self.sys.reset(xn), SMatrix::zeros()) };
        let r = h - x0;
        value += 0.5 * w.periodicity * r.norm_squared();
        gx += hx.tr_mul(&r) * w.periodicity;
        hxx += hx.tr_mul(&hx) * w.periodicity;
        if derivatives && self.phase.second_order && w.periodicity > 0.0 {
            hxx += events::reset_hessian(self.sys, xn, &(r * w.periodicity));
        }
        let jump = if derivatives && self.phase.impact_jacobian == ImpactJacobian::Saltation {
            let f_minus = self.sys.flow(xn, u_last);
            let f_plus = self.sys.flow(&h, u_first);
            let gf = ggx.dot(&f_minus);
            if gf.abs() > 1e-12 { hx + (f_plus - hx * f_minus) * ggx.transpose() / gf } else { hx }
        } else {
            hx
        };
        Terminal { value, gx, hxx, h, hx, jump, violation }
    }

    /// The impact constraints at the pre-impact state `xn`, added to the
    /// terminal's value and largest violation, gradient and Hessian (with
    /// `derivatives` and in the full second-order mode, their curvature).
    fn add_impact_constraints(
        &self,
        xn: &SVector<f64, NX>,
        derivatives: bool,
        (value, violation): (&mut f64, &mut f64),
        gx: &mut SVector<f64, NX>,
        hxx: &mut SMatrix<f64, NX, NX>,
    ) {
        let w = &self.phase.penalties;
        let ni = self.sys.num_impact_constraints();
        if ni > 0 {
            let mut e = [0.0; 64];
            let mut ex = [0.0; 64 * 16];
            events::impact_constraints_jacobian(self.sys, xn, &mut e[..ni], &mut ex[..ni * NX]);
            let mut weights = [0.0; 64];
            let mut any = false;
            for j in 0..ni {
                if e[j] > 0.0 {
                    any = true;
                    *value += 0.5 * w.impact * e[j] * e[j];
                    *violation = violation.max(e[j]);
                    let ge: SVector<f64, NX> = SVector::from_fn(|i, _| ex[j * NX + i]);
                    *gx += ge * (w.impact * e[j]);
                    *hxx += ge * ge.transpose() * w.impact;
                    weights[j] = w.impact * e[j];
                }
            }
            if derivatives && any && self.phase.second_order {
                *hxx += events::impact_constraints_hessian(self.sys, xn, &weights[..ni]);
            }
        }
    }

    /// The merit of a trajectory: the penalised discounted cost of one period
    /// (the periodicity measured against the trajectory's own start) plus the
    /// quadratic value model `tail` of the next period, centred at `x0_ref`,
    /// evaluated after the impact, `V_tail(H(x_N))` (what the backward pass
    /// minimises). Also the periodic cost `(one period) / (1 - lambda^N)`, the
    /// largest violation and the periodicity defect.
    pub(super) fn merit(
        &self,
        xs: &[SVector<f64, NX>],
        us: &[SVector<f64, NU>],
        costs: &[f64],
        x0_ref: &SVector<f64, NX>,
        tail: &Wrap<NX>,
    ) -> (f64, f64, f64, f64) {
        let n = us.len();
        let penalties = (0..n).map(|k| {
            let p = self.node_penalty(k, &xs[k], &us[k], false);
            (costs[k] + p.value, p.violation)
        });
        let t_own = self.terminal(&xs[n], &xs[0], &us[n - 1], &us[0], false);
        self.assemble_merit(penalties, &t_own, &xs[0], x0_ref, tail)
    }

    /// [`Self::merit`] of the nominal trajectory from what its derivative
    /// pass computed (the nodes' penalties and the terminal data at `x_bar`).
    pub(super) fn nominal_merit(
        &self,
        nodes: &[Node<NX, NU>],
        costs: &[f64],
        term: &Terminal<NX>,
        x0: &SVector<f64, NX>,
        tail: &Wrap<NX>,
    ) -> (f64, f64, f64, f64) {
        let penalties = nodes.iter().zip(costs).map(|(nd, c)| (c + nd.pen.value, nd.pen.violation));
        self.assemble_merit(penalties, term, x0, x0, tail)
    }

    /// The merit from each node's cost plus penalty and violation, and the
    /// terminal data `t_own` of the trajectory starting at `x0`.
    fn assemble_merit(
        &self,
        penalties: impl Iterator<Item = (f64, f64)>,
        t_own: &Terminal<NX>,
        x0: &SVector<f64, NX>,
        x0_ref: &SVector<f64, NX>,
        tail: &Wrap<NX>,
    ) -> (f64, f64, f64, f64) {
        let mut total = 0.0;
        let mut disc = 1.0;
        let mut viol = 0.0f64;
        for (value, violation) in penalties {
            total += disc * value;
            viol = viol.max(violation);
            disc *= self.lambda;
        }
        let dh = t_own.h - x0_ref;
        let tail_value =
            if self.set.periodic_wrap { tail.v + tail.vx.dot(&dh) + 0.5 * dh.dot(&(tail.vxx * dh)) } else { 0.0 };
        let merit = total + disc * (t_own.value + tail_value);
        let periodic =
            if disc < 1.0 { (total + disc * t_own.value) / (1.0 - disc) } else { total + disc * t_own.value };
        let per = (t_own.h - x0).amax();
        (merit, periodic, viol.max(t_own.violation), per)
    }

    /// Forward pass (eq. 28) from `x0` with step `eps`; `None` if non-finite.
    #[allow(clippy::type_complexity)]
    pub(super) fn forward(
        &self,
        nodes: &[Node<NX, NU>],
        xbar: &[SVector<f64, NX>],
        ubar: &[SVector<f64, NU>],
        x0: SVector<f64, NX>,
        eps: f64,
    ) -> Option<(Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>, Vec<f64>)> {
        let n = ubar.len();
        let mut xs = Vec::with_capacity(n + 1);
        let mut us = Vec::with_capacity(n);
        let mut cs = Vec::with_capacity(n);
        let mut x = x0;
        xs.push(x);
        for k in 0..n {
            let u = ubar[k] - nodes[k].k * (x - xbar[k]) - nodes[k].du * eps;
            let (xn, l) = self.rk4.step(self.sys, &x, &u, self.prob.dt);
            if !(l.is_finite() && xn.iter().all(|v| v.is_finite()) && u.iter().all(|v| v.is_finite())) {
                return None;
            }
            us.push(u);
            cs.push(l);
            x = xn;
            xs.push(x);
        }
        Some((xs, us, cs))
    }
}

/// What distinguishes the phases of [`solve_periodic`](crate::solve_periodic).
#[derive(Debug, Clone, Copy)]
pub(super) struct Phase {
    /// The second-order dynamics terms `V_x F_zz` in the backward pass
    /// (false: Gauss-Newton).
    pub(super) second_order: bool,
    /// Iterations of the phase (0: one backward pass along the start).
    pub(super) max_iterations: usize,
    /// Penalty weights of the constraints.
    pub(super) penalties: Penalties,
    /// The Jacobian the backward pass pulls the value back through at the impact.
    pub(super) impact_jacobian: ImpactJacobian,
    /// The number of the phase's first iteration.
    pub(super) first_iteration: usize,
}
