//! One phase's iterations in named steps: derivatives, backward sweep,
//! initial-state update, line search, stopping criteria, and the final
//! models.

use std::time::Instant;

use hybrid_core::{OptimalControlProblem, StepHessian};
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

use super::backward::{backward_sweep, sweep_to_fixed_point};
use super::context::{Ctx, Node, NodePenalty, Phase, Wrap};
use super::line_search::{AcceptedStep, converged_before_step, initial_state_step, stopping_criteria, try_step};
use super::state::{Nominal, PhaseData, Regularization, update_regularization};
use crate::{
    DdpIteration, DdpProfile, DdpSettings, DdpSolution, DdpStatus, Error, InitialState, LocalModel, PeriodicProblem,
};

/// One phase: iterations of backward sweep, initial-state update, line
/// search and stopping test from the start `problem`. The first sweeps
/// start from `wrap` (the value model at the period's start that the
/// previous phase ended with; zero without one) and go on to the wrap's
/// fixed point, so a warm start changes their number, not where they end.
/// Returns the solution and the wrap it ended with.
pub(super) fn run_phase<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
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
        let rec = DdpIteration {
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
        if converged_before_step(ctx, data, &start_step, 1.0 + merit0.abs(), periodicity) {
            observer(&data.record(rec, t0));
            return DdpStatus::Converged;
        }
        let end = match try_step(ctx, data, nominal, &start_step, merit0) {
            (Some(step), _) => take_step(ctx, data, nominal, step, rec, observer, t0),
            (None, _) if !data.rolled_out => roll_out_start(ctx, data, nominal, rec, observer, t0),
            (None, first_expected) => reject_step(ctx, data, rec, first_expected, observer, t0),
        };
        if let Some(status) = end {
            return status;
        }
    }
}

/// An accepted step: recorded, the rollout the next nominal trajectory,
/// the regularisation lowered; the status if the phase ends here.
fn take_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    nominal: &mut Nominal<NX, NU>,
    step: AcceptedStep<NX, NU>,
    mut rec: DdpIteration,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
    t0: Instant,
) -> Option<DdpStatus> {
    let set = ctx.set;
    let (merit0, scale) = (rec.merit, 1.0 + rec.merit.abs());
    rec.merit_after = step.merit;
    rec.expected = step.expected;
    rec.epsilon = step.epsilon;
    let stop = !observer(&data.record(rec, t0));
    let small = stopping_criteria(ctx, data, merit0, &step, rec.periodicity);
    data.settle_wrap = data.pending.is_some()
        && (merit0 - step.merit) / scale < set.tolerance
        && step.expected.abs() / scale < set.tolerance;
    data.adopt(nominal, step.rollout);
    update_regularization(data, set, Regularization::Decrease);
    if stop {
        return Some(DdpStatus::Stopped);
    }
    if small {
        final_models(ctx, data, nominal, observer, t0);
        return Some(DdpStatus::Converged);
    }
    None
}

/// No step improved on the start's merit: the start need not be a
/// trajectory of the discrete dynamics (e.g. a collocation gait integrated
/// with finer substeps), and then no step can; it is replaced once by its
/// closed-loop rollout under the current feedback (epsilon = 0).
fn roll_out_start<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    nominal: &mut Nominal<NX, NU>,
    rec: DdpIteration,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
    t0: Instant,
) -> Option<DdpStatus> {
    data.rolled_out = true;
    if let Some(r) = ctx.forward(&data.nodes, &nominal.xs, &nominal.us, nominal.xs[0], 0.0) {
        if !observer(&data.record(rec, t0)) {
            return Some(DdpStatus::Stopped);
        }
        data.adopt(nominal, r);
    }
    None
}

/// Nothing acceptable: converged if the model expects nothing (once the
/// wrap is at its fixed point), else more regularisation; the status if
/// the phase ends here.
fn reject_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    rec: DdpIteration,
    first_expected: f64,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
    t0: Instant,
) -> Option<DdpStatus> {
    let set = ctx.set;
    let nothing_expected = first_expected.abs() / (1.0 + rec.merit.abs()) < set.tolerance;
    if nothing_expected && data.pending.is_some() {
        if !observer(&data.record(rec, t0)) {
            return Some(DdpStatus::Stopped);
        }
        data.settle_wrap = true;
        data.need_derivatives = false;
        data.iteration += 1;
        return None;
    }
    if nothing_expected {
        observer(&data.record(rec, t0));
        return Some(if data.mu <= set.converged_regularization_max {
            DdpStatus::Converged
        } else {
            DdpStatus::Stalled
        });
    }
    data.need_derivatives = false;
    if !update_regularization(data, set, Regularization::Increase) {
        data.record(rec, t0);
        return Some(DdpStatus::LineSearchFailed);
    }
    None
}

/// The derivatives along the nominal trajectory (parallel over the steps
/// with [`DdpSettings::parallel`]) and the terminal data at `x_N`.
pub(super) fn derivatives<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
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
