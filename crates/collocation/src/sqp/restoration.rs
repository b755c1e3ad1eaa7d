//! Feasibility restoration and the certificate of local infeasibility (the
//! feasibility QP of a stalled elastic step).

use clarabel::solver::SolverStatus as QpStatus;

use super::settings::SqpSettings;
use super::state::{Iterate, Memory, Sqp};
use super::subproblem::{Qp, Subproblems, fill_b};
use crate::Error;
use crate::nlp::{Evaluation, NlpProblem};
use crate::qp::QpSolution;

/// Whether the violation has stopped falling (not by 1% for
/// `restoration_after` iterations) far from feasibility.
pub(super) fn restoration_due<P: NlpProblem + ?Sized>(sqp: &Sqp<'_, P>, it: &Iterate, mem: &mut Memory) -> bool {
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
pub(super) fn restore<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    qps: &mut Subproblems,
    it: &mut Iterate,
) -> Result<Restoration, Error> {
    let set = sqp.set;
    let (n, m, nnz) = (sqp.lay.n, sqp.lay.m_e + sqp.lay.m_i, sqp.jac.len());
    qps.elastic(sqp);
    let eqp = qps.elastic.as_mut().expect("made above");
    eqp.fill_a(sqp, &it.ev);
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
                    eqp.fill_a(sqp, &it.ev);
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
pub(super) enum Restoration {
    /// The violation within 100 `tol_primal`: back to the main phase.
    Feasible,
    /// At a stationary point of the violation with the violation positive:
    /// the certificate of [`SqpStatus::Infeasible`](crate::SqpStatus::Infeasible).
    Stationary,
    /// Out of iterations, or no step reduced the violation, without a certificate.
    Unfinished,
}

/// The feasibility test of a stalled elastic step: minimise the linearised
/// l1 violation alone (objective dropped, a unit proximal term keeps the step
/// local). If even that cannot reduce the violation, the iterate is a
/// stationary point of the violation: the problem is locally infeasible.
pub(super) fn feasibility_stalled<P: NlpProblem + ?Sized>(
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
