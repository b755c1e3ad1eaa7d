//! The DDP iteration.

use std::time::Instant;

use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

use hybrid_core::{HessianBlocks, OptimalControlProblem, Rk4, StageWeights, StepData, StepHessian, events};

use crate::{
    DdpIteration, DdpProfile, DdpSettings, DdpSolution, DdpStatus, Error, ImpactJacobian, InitialState, LocalModel,
    Penalties, PeriodicProblem,
};

/// Penalty of one node: value, gradient and (Gauss-Newton plus, in the full
/// second-order mode, curvature) Hessian over `(x, u)`.
#[derive(Clone)]
struct NodePenalty<const NX: usize, const NU: usize> {
    value: f64,
    gx: SVector<f64, NX>,
    gu: SVector<f64, NU>,
    h: HessianBlocks<NX, NU>,
    violation: f64,
}

impl<const NX: usize, const NU: usize> Default for NodePenalty<NX, NU> {
    fn default() -> Self {
        Self { value: 0.0, gx: SVector::zeros(), gu: SVector::zeros(), h: HessianBlocks::zeros(), violation: 0.0 }
    }
}

struct Node<const NX: usize, const NU: usize> {
    step: StepData<NX, NU>,
    pen: NodePenalty<NX, NU>,
    /// l_zz for the Gauss-Newton mode (the Gauss-Newton Hessian of the
    /// one-step cost, [`Rk4::linearize_gauss_newton`]), or the last
    /// contracted second-order term in the full mode.
    lzz: StepHessian<NX, NU>,
    k: SMatrix<f64, NU, NX>,
    du: SVector<f64, NU>,
    vx: SVector<f64, NX>,
    vxx: SMatrix<f64, NX, NX>,
}

/// The quadratic model of the value at the start of the period (the wrap).
#[derive(Clone, Copy)]
struct Wrap<const NX: usize> {
    v: f64,
    vx: SVector<f64, NX>,
    vxx: SMatrix<f64, NX, NX>,
    dv1: f64,
    dv2: f64,
}

/// Terminal (pre-impact) data at `x_N` that does not depend on the value.
struct Terminal<const NX: usize> {
    value: f64,
    gx: SVector<f64, NX>,
    hxx: SMatrix<f64, NX, NX>,
    h: SVector<f64, NX>,
    hx: SMatrix<f64, NX, NX>,
    /// The Jacobian through which the value after the impact is pulled back:
    /// `H_x` (eqs. 25-26) or the saltation matrix.
    jump: SMatrix<f64, NX, NX>,
    violation: f64,
}

/// What every iteration of a phase reads: the system, the problem, the
/// settings, the phase and the discount per grid step.
struct Ctx<'a, Sys, const NX: usize, const NU: usize> {
    sys: &'a Sys,
    prob: &'a PeriodicProblem<NX, NU>,
    set: &'a DdpSettings,
    phase: Phase,
    rk4: Rk4,
    lambda: f64,
    x_start: &'a [SVector<f64, NX>],
    u_start: &'a [SVector<f64, NU>],
}

impl<'a, Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> Ctx<'a, Sys, NX, NU> {
    /// The context of `phase` from the start `problem`, after checking its sizes.
    fn new(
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
    fn node_penalty(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        derivatives: bool,
    ) -> NodePenalty<NX, NU> {
        let w = &self.phase.penalties;
        let p = self.prob;
        let mut out = NodePenalty::default();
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
        // path constraints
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
        // node constraints on the interior nodes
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
        out
    }

    /// Terminal data at `x_N` with the periodicity measured against `x0`;
    /// `u_last`, `u_first` are the controls before and after the impact (for
    /// the saltation matrix).
    fn terminal(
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
        // impact constraints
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
                    value += 0.5 * w.impact * e[j] * e[j];
                    violation = violation.max(e[j]);
                    let ge: SVector<f64, NX> = SVector::from_fn(|i, _| ex[j * NX + i]);
                    gx += ge * (w.impact * e[j]);
                    hxx += ge * ge.transpose() * w.impact;
                    weights[j] = w.impact * e[j];
                }
            }
            if derivatives && any && self.phase.second_order {
                hxx += events::impact_constraints_hessian(self.sys, xn, &weights[..ni]);
            }
        }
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

    /// The merit of a trajectory: the penalised discounted cost of one period
    /// (the periodicity measured against the trajectory's own start) plus the
    /// quadratic value model `tail` of the next period, centred at `x0_ref`,
    /// evaluated after the impact, `V_tail(H(x_N))` (what the backward pass
    /// minimises). Also the periodic cost `(one period) / (1 - lambda^N)`, the
    /// largest violation and the periodicity defect.
    fn merit(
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
    fn nominal_merit(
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
    fn forward(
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

/// Runs discounted periodic DDP on `problem` (see the crate docs).
/// `observer` sees each iteration's record and may return `false` to stop.
///
/// The phases, in order:
/// 1. with [`DdpSettings::gauss_newton_warmup`] (and `second_order`), the
///    Gauss-Newton phase, then, once it has converged, the full second-order
///    phase (at most [`DdpSettings::full_phase_max_iterations`]); if the full
///    phase does not converge, the Gauss-Newton solution is returned with the
///    full phase's status noted in [`DdpSolution::phase_note`]. Without the
///    warm-up, one phase in the configured mode;
/// 2. with [`DdpSettings::feedback_penalties`] (or a models' impact Jacobian
///    other than the reset's), the feedback-model pass: the local models
///    recomputed at the solution with those penalty weights (one backward
///    pass, no step).
pub fn solve_periodic<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    problem: &PeriodicProblem<NX, NU>,
    settings: &DdpSettings,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
) -> Result<DdpSolution<NX, NU>, Error> {
    settings.validate()?;
    let t0 = Instant::now();
    // the iterations minimise the merit, whose derivative through the impact
    // is H_x; the configured Jacobian is that of the local models (phase 2)
    let configured = Phase {
        second_order: settings.second_order,
        max_iterations: settings.max_iterations,
        penalties: settings.penalties,
        impact_jacobian: ImpactJacobian::Reset,
        first_iteration: 0,
    };
    let (mut sol, wrap) = if settings.second_order && settings.gauss_newton_warmup {
        let (gn, gn_wrap) =
            run_phase(sys, problem, settings, Phase { second_order: false, ..configured }, None, observer)?;
        if gn.status == DdpStatus::Converged {
            let start = PeriodicProblem { states: gn.states.clone(), controls: gn.controls.clone(), ..problem.clone() };
            let first_iteration = gn.history.last().map_or(0, |h| h.iteration + 1);
            let full_phase =
                Phase { max_iterations: settings.full_phase_max_iterations, first_iteration, ..configured };
            let (full, full_wrap) = run_phase(sys, &start, settings, full_phase, Some(gn_wrap), observer)?;
            let wrap = if full.status == DdpStatus::Converged { full_wrap } else { gn_wrap };
            (join_phases(gn, full, first_iteration), wrap)
        } else {
            (gn, gn_wrap)
        }
    } else {
        run_phase(sys, problem, settings, configured, None, observer)?
    };
    if settings.feedback_penalties.is_some() || settings.impact_jacobian != ImpactJacobian::Reset {
        let feedback = Phase {
            penalties: settings.feedback_penalties.unwrap_or(settings.penalties),
            max_iterations: 0,
            impact_jacobian: settings.impact_jacobian,
            ..configured
        };
        let at = PeriodicProblem { states: sol.states.clone(), controls: sol.controls.clone(), ..problem.clone() };
        let (m, _) = run_phase(sys, &at, settings, feedback, Some(wrap), &mut |_| true)?;
        sol.models = m.models;
        sol.terminal = m.terminal;
    }
    sol.iterations = sol.history.last().map_or(0, |h| h.iteration);
    sol.seconds = t0.elapsed().as_secs_f64();
    Ok(sol)
}

/// The solution of the Gauss-Newton phase `gn` followed by the full phase
/// `full` (which started at iteration `offset`): the full one if it
/// converged, else the Gauss-Newton one with a note; the joint history.
fn join_phases<const NX: usize, const NU: usize>(
    mut gn: DdpSolution<NX, NU>,
    full: DdpSolution<NX, NU>,
    offset: usize,
) -> DdpSolution<NX, NU> {
    let mut history = std::mem::take(&mut gn.history);
    history.extend(full.history.iter().copied());
    let profile = gn.profile.add(&full.profile);
    let full_status = full.status;
    let mut chosen = if full_status == DdpStatus::Converged { full } else { gn };
    if full_status != DdpStatus::Converged {
        chosen.phase_note = Some(format!(
            "the full second-order phase ended with status {full_status:?} after {} iterations; the solution \
             returned is the converged Gauss-Newton one of iteration {}",
            history.len().saturating_sub(offset),
            offset.saturating_sub(1)
        ));
    }
    chosen.history = history;
    chosen.profile = profile;
    chosen
}

/// What distinguishes the phases of [`solve_periodic`].
#[derive(Debug, Clone, Copy)]
struct Phase {
    /// The second-order dynamics terms `V_x F_zz` in the backward pass
    /// (false: Gauss-Newton).
    second_order: bool,
    /// Iterations of the phase (0: one backward pass along the start).
    max_iterations: usize,
    /// Penalty weights of the constraints.
    penalties: Penalties,
    /// The Jacobian the backward pass pulls the value back through at the impact.
    impact_jacobian: ImpactJacobian,
    /// The number of the phase's first iteration.
    first_iteration: usize,
}

/// The nominal trajectory `(x_bar, u_bar)` and its one-step costs.
struct Nominal<const NX: usize, const NU: usize> {
    xs: Vec<SVector<f64, NX>>,
    us: Vec<SVector<f64, NU>>,
    costs: Vec<f64>,
}

/// A closed-loop rollout: states, controls, one-step costs.
type Rollout<const NX: usize, const NU: usize> = (Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>, Vec<f64>);

/// The per-node data and what a phase carries from one iteration to the next.
struct PhaseData<const NX: usize, const NU: usize> {
    nodes: Vec<Node<NX, NU>>,
    term: Terminal<NX>,
    /// The value model at the start of the period the merit uses.
    wrap: Wrap<NX>,
    /// The wrap the next sweep starts from while it is not at its fixed point.
    pending: Option<Wrap<NX>>,
    /// Levenberg-Marquardt regularisation of `Q_uu` and its factor.
    mu: f64,
    mu_delta: f64,
    history: Vec<DdpIteration>,
    profile: DdpProfile,
    iteration: usize,
    /// Sweeps of this iteration's backward pass.
    last_sweeps: usize,
    need_derivatives: bool,
    just_closed: bool,
    rolled_out: bool,
    /// The next backward pass sweeps to the wrap's fixed point: the last
    /// step changed the merit by less than the tolerance, and only the wrap
    /// was still moving.
    settle_wrap: bool,
}

impl<const NX: usize, const NU: usize> PhaseData<NX, NU> {
    /// Stamps `rec` with the time since `t0`, appends it to the history and
    /// returns it (for the observer).
    fn record(&mut self, mut rec: DdpIteration, t0: Instant) -> DdpIteration {
        rec.seconds = t0.elapsed().as_secs_f64();
        self.history.push(rec);
        rec
    }

    /// The rollout becomes the nominal trajectory of the next iteration.
    fn adopt(&mut self, nominal: &mut Nominal<NX, NU>, (xs, us, costs): Rollout<NX, NU>) {
        *nominal = Nominal { xs, us, costs };
        self.need_derivatives = true;
        self.iteration += 1;
    }
}

/// Whether the regularisation grows (a failed factorisation or line search)
/// or shrinks (an accepted step).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Regularization {
    Increase,
    Decrease,
}

/// The Levenberg-Marquardt update of `mu` (the factor itself grows or
/// shrinks geometrically); `false` when it exceeds `regularization_max`.
fn update_regularization<const NX: usize, const NU: usize>(
    data: &mut PhaseData<NX, NU>,
    set: &DdpSettings,
    how: Regularization,
) -> bool {
    let f = set.regularization_factor;
    match how {
        Regularization::Increase => {
            data.mu_delta = (data.mu_delta * f).max(f);
            data.mu = (data.mu * data.mu_delta).max(set.regularization_min);
        }
        Regularization::Decrease => {
            data.mu_delta = (data.mu_delta / f).min(1.0 / f);
            data.mu = if data.mu * data.mu_delta > set.regularization_min { data.mu * data.mu_delta } else { 0.0 };
        }
    }
    data.mu <= set.regularization_max
}

/// One phase: iterations of backward sweep, initial-state update, line
/// search and stopping test from the start `problem`. The first sweeps
/// start from `wrap` (the value model at the period's start that the
/// previous phase ended with; zero without one) and go on to the wrap's
/// fixed point, so a warm start changes their number, not where they end.
/// Returns the solution and the wrap it ended with.
fn run_phase<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    problem: &PeriodicProblem<NX, NU>,
    settings: &DdpSettings,
    phase: Phase,
    wrap: Option<Wrap<NX>>,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
) -> Result<(DdpSolution<NX, NU>, Wrap<NX>), Error> {
    let zero_wrap = Wrap { v: 0.0, vx: SVector::zeros(), vxx: SMatrix::zeros(), dv1: 0.0, dv2: 0.0 };
    let ctx = Ctx::new(sys, problem, settings, phase)?;
    let n = problem.controls.len();
    let t0 = Instant::now();
    let nodes: Vec<Node<NX, NU>> = (0..n)
        .map(|_| Node {
            step: ctx.rk4.create_data(),
            pen: NodePenalty::default(),
            lzz: StepHessian::default(),
            k: SMatrix::zeros(),
            du: SVector::zeros(),
            vx: SVector::zeros(),
            vxx: SMatrix::zeros(),
        })
        .collect();
    // nominal trajectory: the start, made consistent with the discrete dynamics
    // by the first forward pass (zero gains: open loop, so only if finite)
    let (xs, us) = (problem.states.clone(), problem.controls.clone());
    let costs: Vec<f64> = (0..n).map(|k| ctx.rk4.step(sys, &xs[k], &us[k], problem.dt).1).collect();
    if costs.iter().any(|c| !c.is_finite()) {
        return Ok((
            finish(DdpStatus::NonFinite, xs, us, problem.dt, &nodes, None, Vec::new(), t0, DdpProfile::default()),
            wrap.unwrap_or(zero_wrap),
        ));
    }
    let term = ctx.terminal(&xs[n], &xs[0], &us[n - 1], &us[0], true);
    let mut nominal = Nominal { xs, us, costs };
    let mut data = PhaseData {
        nodes,
        term,
        wrap: wrap.unwrap_or(zero_wrap),
        pending: None,
        mu: settings.regularization_initial,
        mu_delta: 1.0,
        history: Vec::new(),
        profile: DdpProfile::default(),
        iteration: phase.first_iteration,
        last_sweeps: 0,
        need_derivatives: true,
        just_closed: false,
        rolled_out: false,
        settle_wrap: false,
    };
    let status = iterate(&ctx, &mut data, &mut nominal, observer, t0);
    let iterations = data.history.last().map_or(0, |h| h.iteration);
    let Nominal { xs, us, .. } = nominal;
    let mut sol = finish(status, xs, us, problem.dt, &data.nodes, Some(&data.wrap), data.history, t0, data.profile);
    sol.iterations = iterations;
    Ok((sol, data.wrap))
}

/// The iterations of a phase until a stopping criterion; returns the status.
fn iterate<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    nominal: &mut Nominal<NX, NU>,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
    t0: Instant,
) -> DdpStatus {
    let set = ctx.set;
    let last_iteration = ctx.phase.first_iteration + ctx.phase.max_iterations;
    loop {
        if let Some(next) = data.pending.take() {
            data.wrap = next;
        }
        if data.need_derivatives {
            derivatives(ctx, data, nominal);
        }
        let backward_ok = backward_sweep(ctx, data, nominal);
        let (merit0, periodic, violation, periodicity) =
            ctx.nominal_merit(&data.nodes, &nominal.costs, &data.term, &nominal.xs[0], &data.wrap);
        let mut rec = DdpIteration {
            iteration: data.iteration,
            cost: periodic,
            value: data.pending.map_or(data.wrap.v, |w| w.v),
            merit: merit0,
            merit_after: merit0,
            expected: 0.0,
            epsilon: 0.0,
            regularization: data.mu,
            sweeps: data.last_sweeps,
            periodicity,
            violation,
            seconds: 0.0,
        };
        if !backward_ok {
            data.record(rec, t0);
            return DdpStatus::LineSearchFailed;
        }
        if data.iteration == last_iteration {
            observer(&data.record(rec, t0));
            return DdpStatus::MaxIterations;
        }
        let (policy_converged, start_step) = initial_state_step(ctx, data, nominal, merit0);
        if set.initial_state == InitialState::Close
            && policy_converged
            && !data.just_closed
            && periodicity > set.periodicity_tolerance
        {
            // close the orbit: restart the period at H(x_N) under the feedback law
            if let Some(r) = ctx.forward(&data.nodes, &nominal.xs, &nominal.us, data.term.h, 0.0) {
                if !observer(&data.record(rec, t0)) {
                    return DdpStatus::Stopped;
                }
                data.adopt(nominal, r);
                data.just_closed = true;
                continue;
            }
        }
        data.just_closed = false;
        let scale = 1.0 + merit0.abs();
        if converged_before_step(ctx, data, &start_step, scale, periodicity) {
            observer(&data.record(rec, t0));
            return DdpStatus::Converged;
        }
        let (accepted, first_expected) = try_step(ctx, data, nominal, &start_step, merit0);
        match accepted {
            Some(step) => {
                rec.merit_after = step.merit;
                rec.expected = step.expected;
                rec.epsilon = step.epsilon;
                let stop = !observer(&data.record(rec, t0));
                let small = stopping_criteria(ctx, data, merit0, &step, periodicity);
                data.settle_wrap = data.pending.is_some()
                    && (merit0 - step.merit) / scale < set.tolerance
                    && step.expected.abs() / scale < set.tolerance;
                data.adopt(nominal, step.rollout);
                update_regularization(data, set, Regularization::Decrease);
                if stop {
                    return DdpStatus::Stopped;
                }
                if small {
                    final_models(ctx, data, nominal, observer, t0);
                    return DdpStatus::Converged;
                }
            }
            None if !data.rolled_out => {
                // the start need not be a trajectory of the discrete dynamics
                // (e.g. a collocation gait integrated with finer substeps), and
                // then no step can improve on its merit: replace it once by its
                // closed-loop rollout under the current feedback (epsilon = 0)
                data.rolled_out = true;
                if let Some(r) = ctx.forward(&data.nodes, &nominal.xs, &nominal.us, nominal.xs[0], 0.0) {
                    if !observer(&data.record(rec, t0)) {
                        return DdpStatus::Stopped;
                    }
                    data.adopt(nominal, r);
                }
            }
            None => {
                // nothing acceptable: converged if the model expects nothing
                // (once the wrap is at its fixed point), else regularise more
                let nothing_expected = first_expected.abs() / scale < set.tolerance;
                if nothing_expected && data.pending.is_some() {
                    if !observer(&data.record(rec, t0)) {
                        return DdpStatus::Stopped;
                    }
                    data.settle_wrap = true;
                    data.need_derivatives = false;
                    data.iteration += 1;
                    continue;
                }
                if nothing_expected {
                    observer(&data.record(rec, t0));
                    return if data.mu <= set.converged_regularization_max {
                        DdpStatus::Converged
                    } else {
                        DdpStatus::Stalled
                    };
                }
                data.need_derivatives = false;
                if !update_regularization(data, set, Regularization::Increase) {
                    data.record(rec, t0);
                    return DdpStatus::LineSearchFailed;
                }
            }
        }
    }
}

/// The derivatives along the nominal trajectory (parallel over the steps
/// with [`DdpSettings::parallel`]) and the terminal data at `x_N`.
fn derivatives<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    nominal: &Nominal<NX, NU>,
) {
    let td = Instant::now();
    let (xs, us, dt, n) = (&nominal.xs, &nominal.us, ctx.prob.dt, nominal.us.len());
    let work = |(k, node): (usize, &mut Node<NX, NU>)| {
        if ctx.phase.second_order {
            ctx.rk4.linearize(ctx.sys, &xs[k], &us[k], dt, &mut node.step);
        } else {
            ctx.rk4.linearize_gauss_newton(ctx.sys, &xs[k], &us[k], dt, &mut node.step, &mut node.lzz);
        }
        node.pen = ctx.node_penalty(k, &xs[k], &us[k], true);
    };
    if ctx.set.parallel {
        data.nodes.par_iter_mut().enumerate().for_each(work);
    } else {
        data.nodes.iter_mut().enumerate().for_each(work);
    }
    data.term = ctx.terminal(&xs[n], &xs[0], &us[n - 1], &us[0], true);
    data.profile.derivative_passes += 1;
    data.profile.derivatives += td.elapsed().as_secs_f64();
}

/// The backward pass (eqs. 17-26) swept around the cycle to the wrap's fixed
/// point (at most `sweeps_per_iteration` sweeps after the phase's first
/// iteration), raising the regularisation while `Q_uu` is not positive
/// definite. `false`: the regularisation exceeded its maximum.
fn backward_sweep<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    nominal: &Nominal<NX, NU>,
) -> bool {
    let set = ctx.set;
    let tb = Instant::now();
    let mut sweeps = 0;
    let sweep_cap = if data.iteration == ctx.phase.first_iteration || set.sweeps_per_iteration == 0 || data.settle_wrap
    {
        set.max_sweeps
    } else {
        set.sweeps_per_iteration.min(set.max_sweeps)
    };
    data.settle_wrap = false;
    let ok = loop {
        let PhaseData { nodes, term, wrap, mu, .. } = data;
        match sweep_to_fixed_point(ctx, nodes, term, &nominal.xs, wrap, *mu, sweep_cap, &mut sweeps) {
            Ok(next) => {
                data.pending = next;
                break true;
            }
            Err(()) => {
                if !update_regularization(data, set, Regularization::Increase) {
                    break false;
                }
            }
        }
    };
    data.profile.backward += tb.elapsed().as_secs_f64();
    data.profile.sweeps += sweeps;
    data.last_sweeps = sweeps;
    ok
}

/// The step of the period's start and its model: direction `s0`, slope
/// `g0 = g . s0` and curvature `h0 = s0' H s0`.
struct StartStep<const NX: usize> {
    s0: SVector<f64, NX>,
    g0: f64,
    h0: f64,
}

/// The initial-state update (eq. 27) on the merit's model in `x_0`: `V(x_0)`
/// plus the change of the periodicity penalty when the start itself moves,
/// `lambda^N w (-(H - x_0)' d + 1/2 |d|^2 - d' H_x Phi d)`, `Phi = dx_N/dx_0`
/// of the closed loop: gradient `V_x - lambda^N w (H - x_0)`, Hessian
/// `V_xx + lambda^N w (I - A - A^T)`, `A = H_x Phi`. The start moves only
/// with [`InitialState::Newton`] once the policy has (nearly) converged for
/// the current start: alternating the two blocks converges where moving
/// both at once cycles (the periodicity couples them). Returns whether the
/// policy has converged, and the step.
fn initial_state_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &PhaseData<NX, NU>,
    nominal: &Nominal<NX, NU>,
    merit0: f64,
) -> (bool, StartStep<NX>) {
    let set = ctx.set;
    let (nodes, term, wrap) = (&data.nodes, &data.term, &data.wrap);
    let policy_expected = -(wrap.dv1 + wrap.dv2);
    let policy_converged = policy_expected.abs() / (1.0 + merit0.abs()) < set.initial_state_threshold;
    if !(set.initial_state == InitialState::Newton && policy_converged) {
        return (policy_converged, StartStep { s0: SVector::zeros(), g0: 0.0, h0: 0.0 });
    }
    let lam_n = ctx.lambda.powi(nodes.len() as i32);
    let wp = ctx.phase.penalties.periodicity;
    let mut phi = SMatrix::<f64, NX, NX>::identity();
    for nd in nodes.iter() {
        phi = (nd.step.fx - nd.step.fu * nd.k) * phi;
    }
    let hphi = term.hx * phi;
    let gx0 = nodes[0].vx - (term.h - nominal.xs[0]) * (lam_n * wp);
    let h = nodes[0].vxx + (SMatrix::<f64, NX, NX>::identity() - hphi - hphi.transpose()) * (lam_n * wp);
    let hx0 = (h + h.transpose()) * 0.5;
    let mut reg = 0.0;
    let s0 = loop {
        let m = hx0 + SMatrix::<f64, NX, NX>::identity() * reg;
        if let Some(ch) = m.cholesky() {
            break ch.solve(&(-gx0));
        }
        reg = if reg == 0.0 { 1e-8 * hx0.amax().max(1e-12) } else { reg * 10.0 };
    };
    (policy_converged, StartStep { s0, g0: gx0.dot(&s0), h0: s0.dot(&(hx0 * s0)) })
}

/// A step the line search accepted.
struct AcceptedStep<const NX: usize, const NU: usize> {
    rollout: Rollout<NX, NU>,
    merit: f64,
    expected: f64,
    epsilon: f64,
}

/// The line search on epsilon (eq. 28): forward passes with `eps = 1, 1/2,
/// ...` until the merit falls by at least `acceptance` times the model's
/// expectation, or the measured curvature says no step can
/// ([`hopeless_search`]). Returns the accepted step and the expectation of
/// the full step.
fn try_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    nominal: &Nominal<NX, NU>,
    start: &StartStep<NX>,
    merit0: f64,
) -> (Option<AcceptedStep<NX, NU>>, f64) {
    let set = ctx.set;
    let tf = Instant::now();
    let mut eps = 1.0;
    let mut accepted = None;
    let mut first_expected = 0.0;
    // the slope of the merit along the step at epsilon = 0 by the model
    let slope = data.wrap.dv1 + start.g0;
    let mut last_curvature = None;
    while eps >= set.min_step {
        let expected = model_decrease(data, start, eps);
        if eps == 1.0 {
            first_expected = expected;
        }
        let mut curvature = None;
        data.profile.rollouts += 1;
        let x0 = nominal.xs[0] + start.s0 * eps;
        if let Some(r) = ctx.forward(&data.nodes, &nominal.xs, &nominal.us, x0, eps) {
            let (m, _, _, _) = ctx.merit(&r.0, &r.1, &r.2, &nominal.xs[0], &data.wrap);
            let actual = merit0 - m;
            if m.is_finite() && actual > 0.0 && (expected <= 0.0 || actual >= set.acceptance * expected) {
                accepted = Some(AcceptedStep { rollout: r, merit: m, expected, epsilon: eps });
                break;
            }
            if m.is_finite() && slope < 0.0 {
                curvature = Some((-actual - slope * eps) / (eps * eps));
            }
        }
        if let (Some(c), Some(c_prev)) = (curvature, last_curvature)
            && hopeless_search(slope, c, c_prev, set.min_step)
        {
            break;
        }
        last_curvature = curvature;
        eps *= 0.5;
    }
    data.profile.forward += tf.elapsed().as_secs_f64();
    (accepted, first_expected)
}

/// The decrease of the merit the quadratic model expects from the step
/// `epsilon` (eq. 28's `Delta V`, with the start's step of eq. 27).
fn model_decrease<const NX: usize, const NU: usize>(data: &PhaseData<NX, NU>, start: &StartStep<NX>, eps: f64) -> f64 {
    -(eps * (data.wrap.dv1 + start.g0) + eps * eps * (data.wrap.dv2 + 0.5 * start.h0))
}

/// Converged before a step, after at least one step of the phase: the wrap
/// at its fixed point, the model expecting less than `tolerance` (relative
/// to the merit `scale`) of the full step, the regularisation at most `converged_regularization_max`
/// and, with [`InitialState::Close`], the orbit closed. A line search would
/// measure only round-off; the local models are those of this iteration.
fn converged_before_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &PhaseData<NX, NU>,
    start: &StartStep<NX>,
    scale: f64,
    periodicity: f64,
) -> bool {
    let set = ctx.set;
    data.iteration > ctx.phase.first_iteration
        && data.pending.is_none()
        && model_decrease(data, start, 1.0).abs() / scale < set.tolerance
        && data.mu <= set.converged_regularization_max
        && (set.initial_state != InitialState::Close || periodicity <= set.periodicity_tolerance)
}

/// Converged after an accepted step: the actual and the expected decrease
/// below `tolerance` (relative to the merit), the regularisation at most
/// `converged_regularization_max`, the wrap at its fixed point and, with
/// [`InitialState::Close`], the orbit closed to `periodicity_tolerance`.
fn stopping_criteria<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &PhaseData<NX, NU>,
    merit0: f64,
    step: &AcceptedStep<NX, NU>,
    periodicity: f64,
) -> bool {
    let set = ctx.set;
    let scale = 1.0 + merit0.abs();
    (merit0 - step.merit) / scale < set.tolerance
        && step.expected.abs() / scale < set.tolerance
        && data.mu <= set.converged_regularization_max
        && data.pending.is_none()
        && (set.initial_state != InitialState::Close || periodicity <= set.periodicity_tolerance)
}

/// The local models of the final trajectory: its derivatives and the
/// backward pass to the wrap's fixed point (raising `mu` tenfold while
/// `Q_uu` is not positive definite), recorded as the last iteration.
fn final_models<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    nominal: &Nominal<NX, NU>,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
    t0: Instant,
) {
    let set = ctx.set;
    derivatives(ctx, data, nominal);
    let tb = Instant::now();
    let mut sw = 0;
    loop {
        let PhaseData { nodes, term, wrap, mu, .. } = &mut *data;
        if sweep_to_fixed_point(ctx, nodes, term, &nominal.xs, wrap, *mu, set.max_sweeps, &mut sw).is_ok() {
            break;
        }
        data.mu = (data.mu * 10.0).max(set.regularization_min);
    }
    data.profile.backward += tb.elapsed().as_secs_f64();
    data.profile.sweeps += sw;
    let (m2, periodic, violation, periodicity) =
        ctx.nominal_merit(&data.nodes, &nominal.costs, &data.term, &nominal.xs[0], &data.wrap);
    let fin = DdpIteration {
        iteration: data.iteration,
        cost: periodic,
        value: data.wrap.v,
        merit: m2,
        merit_after: m2,
        expected: 0.0,
        epsilon: 0.0,
        regularization: data.mu,
        sweeps: sw,
        periodicity,
        violation,
        seconds: t0.elapsed().as_secs_f64(),
    };
    data.history.push(fin);
    observer(&fin);
}

#[allow(clippy::too_many_arguments)]
fn finish<const NX: usize, const NU: usize>(
    status: DdpStatus,
    xbar: Vec<SVector<f64, NX>>,
    ubar: Vec<SVector<f64, NU>>,
    dt: f64,
    nodes: &[Node<NX, NU>],
    wrap: Option<&Wrap<NX>>,
    history: Vec<DdpIteration>,
    t0: Instant,
    profile: DdpProfile,
) -> DdpSolution<NX, NU> {
    let models = nodes
        .iter()
        .enumerate()
        .map(|(k, nd)| LocalModel {
            x: xbar[k],
            u: ubar[k],
            gain: nd.k,
            v_x: nd.vx,
            v_xx: nd.vxx,
            phase: k as f64 * dt,
        })
        .collect();
    let terminal = wrap.map_or((SVector::zeros(), SMatrix::zeros()), |w| (w.vx, w.vxx));
    DdpSolution {
        phase_note: None,
        final_record: history.last().copied(),
        status,
        states: xbar,
        controls: ubar,
        models,
        dt,
        terminal,
        iterations: history.len().saturating_sub(1),
        history,
        seconds: t0.elapsed().as_secs_f64(),
        profile,
    }
}

/// Sweeps the backward pass around the cycle until the value model at the
/// start of the period is a fixed point. `Err` when `Q_uu + mu I` is not
/// positive definite somewhere (the caller raises `mu`).
fn sweep_to_fixed_point<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    nodes: &mut [Node<NX, NU>],
    term: &Terminal<NX>,
    xbar: &[SVector<f64, NX>],
    wrap: &mut Wrap<NX>,
    mu: f64,
    max_sweeps: usize,
    sweeps: &mut usize,
) -> Result<Option<Wrap<NX>>, ()> {
    let set = ctx.set;
    let lambda = ctx.lambda;
    let n = nodes.len();
    let mut reuse = false;
    // the acceleration stays on while the sweeps it starts contract (with a
    // large regularisation its linear model of the sweep is poor)
    let mut accelerate = set.periodic_wrap && set.wrap_acceleration;
    let mut last_change = f64::INFINITY;
    for sweep in 0..max_sweeps {
        *sweeps += 1;
        // terminal value through the impact map (eqs. 24-26)
        let tail = if set.periodic_wrap {
            *wrap
        } else {
            Wrap { v: 0.0, vx: SVector::zeros(), vxx: SMatrix::zeros(), dv1: 0.0, dv2: 0.0 }
        };
        let dh = term.h - xbar[0];
        let vx0 = tail.vx + tail.vxx * dh;
        let mut vn = term.value + tail.v + tail.vx.dot(&dh) + 0.5 * dh.dot(&(tail.vxx * dh));
        let mut vx = term.gx + term.jump.tr_mul(&vx0);
        // eq. (26): the impact map enters linearly (no V_x H_xx term)
        let vxx = term.hxx + term.jump.tr_mul(&(tail.vxx * term.jump));
        let mut vxx = (vxx + vxx.transpose()) * 0.5;
        // the expected change is that of one period (the tail model is fixed in the merit)
        let mut dv1 = 0.0;
        let mut dv2 = 0.0;
        // the closed-loop map over the period under this sweep's gains,
        // prod_k (F_x - F_u K)_k, for the wrap's acceleration
        let mut closed_loop = SMatrix::<f64, NX, NX>::identity();
        for k in (0..n).rev() {
            let node = &mut nodes[k];
            let lvx = vx * lambda;
            let lvxx = vxx * lambda;
            if ctx.phase.second_order && !reuse {
                ctx.rk4.hessian(ctx.sys, &node.step, &lvx, 1.0, &mut node.lzz);
            }
            let d = &node.step;
            let hs = &node.lzz;
            let p = &node.pen;
            let qx = d.lx + p.gx + d.fx.tr_mul(&lvx);
            let qu = d.lu + p.gu + d.fu.tr_mul(&lvx);
            let vfx = lvxx * d.fx;
            let vfu = lvxx * d.fu;
            let qxx = hs.blocks.xx + p.h.xx + d.fx.tr_mul(&vfx);
            let qux = hs.blocks.xu.transpose() + p.h.xu.transpose() + d.fu.tr_mul(&vfx);
            let quu = hs.blocks.uu + p.h.uu + d.fu.tr_mul(&vfu);
            let quu = (quu + quu.transpose()) * 0.5;
            let qreg = quu + SMatrix::<f64, NU, NU>::identity() * mu;
            let Some(ch) = qreg.cholesky() else {
                return Err(());
            };
            let kk = ch.solve(&qux);
            let du = ch.solve(&qu);
            vx = qx - kk.tr_mul(&qu) - qux.tr_mul(&du) + kk.tr_mul(&(quu * du));
            let v2 = qxx - qux.tr_mul(&kk) - kk.tr_mul(&qux) + kk.tr_mul(&(quu * kk));
            vxx = (v2 + v2.transpose()) * 0.5;
            dv1 = -qu.dot(&du) + lambda * dv1;
            dv2 = 0.5 * du.dot(&(quu * du)) + lambda * dv2;
            vn = lambda * vn + d.cost + p.value;
            if accelerate {
                // with the regularisation the sweep's V_x responds to the
                // tail's through F_x - F_u (K + mu Q_reg^-1 K), not F_x - F_u K
                let k_eff = if mu > 0.0 { kk + ch.solve(&kk) * mu } else { kk };
                closed_loop *= d.fx - d.fu * k_eff;
            }
            node.k = kk;
            node.du = du;
            node.vx = vx;
            node.vxx = vxx;
        }
        if !(vx.iter().all(|v| v.is_finite()) && vxx.iter().all(|v| v.is_finite())) {
            return Err(());
        }
        let gchange = (vx - wrap.vx).amax() / (1.0 + vx.amax());
        let change = gchange + (vxx - wrap.vxx).amax() / (1.0 + vxx.amax());
        reuse = ctx.phase.second_order && gchange < set.reuse_hessian_below;
        let swept = Wrap { v: vn, vx, vxx, dv1, dv2 };
        if !set.periodic_wrap {
            // finite horizon: the tail is zero, one sweep is exact
            *wrap = swept;
            return Ok(None);
        }
        if change < set.sweep_tolerance {
            *wrap = swept;
            return Ok(None);
        }
        if change > 0.5 * last_change {
            accelerate = false;
        }
        last_change = change;
        let discount = lambda.powi(n as i32);
        let next = if accelerate {
            accelerated_wrap(&tail, &swept, &(term.jump * closed_loop), discount).unwrap_or(swept)
        } else {
            swept
        };
        if sweep + 1 == max_sweeps {
            // not converged: the gains are those of `tail`, so is the merit's
            // model of the next period; the next sweep starts from `next`
            *wrap = Wrap { dv1, dv2, ..tail };
            return Ok(Some(next));
        }
        *wrap = next;
    }
    Ok(Some(*wrap))
}

/// The fixed point of the wrap for the gains of the last sweep (the
/// acceleration of [`DdpSettings::wrap_acceleration`]).
///
/// With the gains `K_k` fixed, a sweep maps the value model it starts from
/// (`tail`, at `x_0` after the impact) affinely to the one it ends with
/// (`swept`): `V_x <- c + a B^T V_x`, `V_xx <- W + a B^T V_xx B` with
/// `B = J prod_k (F_x - F_u K)_k` (the closed loop over one period and the
/// impact Jacobian `J`) and `a = lambda^N`. (In the Gauss-Newton mode
/// without regularisation this is the exact derivative of the Riccati sweep,
/// since `dK` does not change the value to first order; the second-order
/// terms make it approximate.) Its fixed point solves the linear equation
/// `(I - a B^T) V_x = V_x^swept - a B^T V_x^tail` and the discrete Lyapunov
/// (Stein) equation `E = D + a B^T E B` for `E = V_xx - V_xx^tail`, `D =
/// V_xx^swept - V_xx^tail`, solved by doubling (Smith's method); the value
/// itself by `v = (v^swept - a v^tail) / (1 - a)`. (The linear solve is the
/// product form of the Neumann series; it converges when `a rho(B) < 1`, the
/// Lyapunov series when `a rho(B)^2 < 1`.) The sweeps then continue
/// from this point until a sweep changes the model by less than
/// [`DdpSettings::sweep_tolerance`], so the accepted wrap is the same fixed
/// point as plain value iteration's; only fewer sweeps reach it. `None` when
/// the closed loop is not contractive enough for the series (the plain sweep
/// is used then).
fn accelerated_wrap<const NX: usize>(
    tail: &Wrap<NX>,
    swept: &Wrap<NX>,
    monodromy: &SMatrix<f64, NX, NX>,
    discount: f64,
) -> Option<Wrap<NX>> {
    // Smith's doubling, 2^i terms of both series after i steps:
    // V_x - V_x^tail = sum_j G^j r with G = a B^T, r = V_x^swept - V_x^tail
    // (the product form (I + G)(I + G^2)(I + G^4)...), and
    // E = sum_j C^T^j D C^j with C = sqrt(a) B; the powers share one matrix,
    // G^m = sqrt(a)^m (C^m)^T, so only C^(2^i) and the scalar sqrt(a)^(2^i) are kept
    let mut c = monodromy * discount.sqrt();
    let mut scale = discount.sqrt();
    let mut y = swept.vx - tail.vx;
    let mut e = swept.vxx - tail.vxx;
    let mut converged = false;
    for _ in 0..MAX_DOUBLINGS {
        let gy = c.tr_mul(&y) * scale;
        let term = c.transpose() * e * c;
        y += gy;
        e += term;
        c = c * c;
        scale *= scale;
        if gy.amax() <= 1e-15 * (1.0 + y.amax()) && term.amax() <= 1e-15 * (1.0 + e.amax()) {
            converged = true;
            break;
        }
    }
    let vx = tail.vx + y;
    let vxx = tail.vxx + (e + e.transpose()) * 0.5;
    let v = (swept.v - discount * tail.v) / (1.0 - discount);
    let finite = vx.iter().chain(vxx.iter()).all(|z| z.is_finite()) && v.is_finite();
    (converged && finite).then_some(Wrap { v, vx, vxx, dv1: swept.dv1, dv2: swept.dv2 })
}

/// Whether the line search can stop early: two consecutive rejected trials
/// (`eps` and `2 eps`) measured the same curvature of the merit along the step
/// (`c` and `c_prev`, within a factor 2, from `m(t) = m(0) + slope t + c t^2`
/// through each trial and the model's slope < 0 at zero), so the merit is
/// quadratic there, and on that quadratic every step the search would still
/// try is rejected: its accepted steps (improvement a positive fraction of
/// the expected) lie below `-slope / c`, and that is below `min_step`. Each
/// trial it saves is a rollout; after a gait's rollout under new feedback the
/// Gauss-Newton model can miss curvature by a factor 1e5 (a constraint
/// penalty that the step activates), and the search would halve 14 times.
fn hopeless_search(slope: f64, c: f64, c_prev: f64, min_step: f64) -> bool {
    c > 0.0 && c_prev > 0.0 && c <= 2.0 * c_prev && c_prev <= 2.0 * c && -slope / c < min_step
}

/// Doubling steps of the Stein equation (2^20 terms of its series).
const MAX_DOUBLINGS: usize = 20;

#[cfg(test)]
mod tests {
    use super::hopeless_search;

    /// On `m(t) = m0 + slope t + c t^2` a step is accepted (improvement a
    /// small fraction of the expected) for `t` below about `-slope / c`.
    #[test]
    fn the_line_search_stops_only_when_a_consistent_quadratic_rejects_every_step_left() {
        let (slope, min_step) = (-1e-3, 1e-4);
        // accepted only below 1e-5: hopeless
        assert!(hopeless_search(slope, 100.0, 100.0, min_step));
        assert!(hopeless_search(slope, 150.0, 100.0, min_step));
        // accepted below 1e-3: keep halving
        assert!(!hopeless_search(slope, 1.0, 1.0, min_step));
        // the two trials disagree on the curvature: not a quadratic, keep halving
        assert!(!hopeless_search(slope, 100.0, 1000.0, min_step));
        assert!(!hopeless_search(slope, 1000.0, 100.0, min_step));
        // no curvature (the merit fell short of the model for another reason)
        assert!(!hopeless_search(slope, -5.0, -5.0, min_step));
    }
}
