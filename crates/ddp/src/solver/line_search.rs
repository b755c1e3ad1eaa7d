//! The initial-state update (eq. 27), the line search along the forward
//! pass (eq. 28), and the stopping criteria.

use std::time::Instant;

use hybrid_core::OptimalControlProblem;
use nalgebra::{SMatrix, SVector};

use super::context::Ctx;
use super::state::{Nominal, PhaseData, Rollout};
use crate::InitialState;

/// The step of the period's start and its model: direction `s0`, slope
/// `g0 = g . s0` and curvature `h0 = s0' H s0`.
pub(super) struct StartStep<const NX: usize> {
    pub(super) s0: SVector<f64, NX>,
    pub(super) g0: f64,
    pub(super) h0: f64,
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
pub(super) fn initial_state_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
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
pub(super) struct AcceptedStep<const NX: usize, const NU: usize> {
    pub(super) rollout: Rollout<NX, NU>,
    pub(super) merit: f64,
    pub(super) expected: f64,
    pub(super) epsilon: f64,
}

/// The line search on epsilon (eq. 28): forward passes with `eps = 1, 1/2,
/// ...` until the merit falls by at least `acceptance` times the model's
/// expectation, or the measured curvature says no step can
/// ([`hopeless_search`]). Returns the accepted step and the expectation of
/// the full step.
pub(super) fn try_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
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
pub(super) fn converged_before_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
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
pub(super) fn stopping_criteria<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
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
