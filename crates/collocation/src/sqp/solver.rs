//! [`solve`]: the iteration loop and its phases (stopping criteria, the
//! line search, the update of the iterate; step 4 of the module docs).

use std::time::Instant;

use super::restoration::{Restoration, feasibility_stalled, restoration_due, restore};
use super::settings::{Convexification, LineSearch, SqpSettings};
use super::solution::{IterationRecord, Profile, SqpSolution, SqpStatus};
use super::state::{HessianModel, Iterate, LastStep, Memory, Scaled, Sqp};
use super::subproblem::{
    Convexified, Direction, MAX_STEP_BOX, Subproblems, build_qp, compute_direction, convexify, fill_b, set_q,
};
use crate::Error;
use crate::filter::{Filter, Verdict};
use crate::nlp::{Evaluation, NlpProblem};

/// A point the line search accepted.
struct Trial {
    pub(super) wh: Vec<f64>,
    pub(super) ev: Evaluation,
    pub(super) sc: Scaled,
    pub(super) alpha: f64,
    pub(super) second_order_correction: bool,
}

/// What an iteration does after its QP.
enum Next {
    /// Move to the trial point.
    Take(Trial, Direction),
    /// The QP's multipliers prove the current point a KKT point: keep it,
    /// take the multipliers.
    KeepPoint(Direction),
    /// The elastic step could not reduce the violation, but a larger
    /// penalty may: raise it and solve again.
    RaisePenalty(u32),
    /// The solve ends.
    End(SqpStatus),
    /// The filter's line search found no step from an infeasible point:
    /// restore feasibility first.
    Restore,
}

/// Solves the problem from `w0`. `observer` sees every iteration and may
/// return `false` to stop. `Err` only for misuse (wrong sizes, bad settings).
///
/// Each iteration runs the phases in order: the stopping criteria
/// ([`SqpStatus`]), the restoration phase when the violation has stalled,
/// the convexification of the QP's Hessian, the direction from the QP chain
/// (regular QP, then the elastic QP), the line search (the filter or the l1
/// merit function, [`LineSearch`]) with a second-order correction, and the
/// update of the multipliers and the step box.
pub fn solve<P: NlpProblem + ?Sized>(
    problem: &mut P,
    w0: &[f64],
    settings: &SqpSettings,
    observer: &mut dyn FnMut(&IterationRecord) -> bool,
) -> Result<SqpSolution, Error> {
    settings.validate()?;
    let t0 = Instant::now();
    let mut sqp = Sqp::new(problem, w0, settings)?;
    let (n, m) = (sqp.lay.n, sqp.lay.m_e + sqp.lay.m_i);
    let wh: Vec<f64> = (0..n).map(|i| (w0[i] / sqp.scale[i]).clamp(sqp.lo[i], sqp.hi[i])).collect();
    let mut ev = Evaluation::new(n, m, sqp.jac.len());
    let mut mem = Memory {
        nu: 1.0,
        model: HessianModel::Augmented { rho: 0.0 },
        shift: 0.0,
        last_shift: 0.0,
        try_augmented: settings.convexification == Convexification::Exact,
        best_violation: f64::INFINITY,
        stalled: 0,
        last: LastStep::default(),
        history: Vec::new(),
        profile: Profile::default(),
        filter: Filter::new(0.0),
        restore_now: false,
    };
    if !sqp.evaluate(&wh, &mut ev) {
        let sc = Scaled { f: f64::NAN, g: Vec::new(), c: Vec::new() };
        let it = Iterate { wh, ev, sc, y: vec![0.0; m], z_up: Vec::new(), z_lo: Vec::new() };
        return Ok(sqp.finish(SqpStatus::NonFiniteEvaluation, &it, f64::INFINITY, mem, t0));
    }
    sqp.scale_by_gradients(&ev);
    let sc = sqp.scaled(&ev);
    mem.filter = Filter::new(sqp.violation(&sc.c).1);
    let (nu_, nl_) = (sqp.lay.upper.len(), sqp.lay.lower.len());
    let mut it = Iterate { wh, ev, sc, y: vec![0.0; m], z_up: vec![0.0; nu_], z_lo: vec![0.0; nl_] };
    let mut qps = Subproblems {
        regular: build_qp(&sqp.lay, &sqp.jac, &sqp.element_vars, false, sqp.set.active_set_shortcut),
        elastic: None,
    };
    for iter in 0..=settings.max_iterations {
        let (stat, status) = stopping_criteria(&sqp, &it, &mut mem, iter, t0, observer);
        if let Some(status) = status {
            return Ok(sqp.finish(status, &it, stat, mem, t0));
        }
        if std::mem::take(&mut mem.restore_now) || restoration_due(&sqp, &it, &mut mem) {
            match restore(&mut sqp, &mut qps, &mut it)? {
                Restoration::Feasible => {}
                Restoration::Stationary => return Ok(sqp.finish(SqpStatus::Infeasible, &it, stat, mem, t0)),
                Restoration::Unfinished => return Ok(sqp.finish(SqpStatus::RestorationFailed, &it, stat, mem, t0)),
            }
            mem.best_violation = sqp.violation(&it.sc.c).0;
            mem.filter.clear();
            it.y.iter_mut().for_each(|v| *v = 0.0);
            continue;
        }
        let mut cvx = convexify(&mut sqp, &mut qps.regular, &it, &mut mem);
        let Some(dir) = compute_direction(&mut sqp, &mut qps, &it, &mut mem, &mut cvx)? else {
            return Ok(sqp.finish(SqpStatus::QpFailed, &it, stat, mem, t0));
        };
        match try_step(&mut sqp, &mut qps, &it, &mut mem, &cvx, dir)? {
            Next::Take(trial, dir) => accept_step(&mut sqp, &mut it, &mut mem, trial, &dir, stat),
            Next::KeepPoint(dir) => {
                (it.y, it.z_up, it.z_lo) = (dir.y, dir.z_up, dir.z_lo);
                mem.last = LastStep { qp_iterations: dir.qp_iterations, ..LastStep::default() };
            }
            Next::RaisePenalty(qp_iterations) => {
                mem.nu = (mem.nu * 10.0).min(settings.max_penalty);
                mem.last = LastStep { qp_iterations, elastic: true, ..LastStep::default() };
            }
            Next::End(status) => return Ok(sqp.finish(status, &it, stat, mem, t0)),
            Next::Restore => mem.restore_now = true,
        }
    }
    unreachable!("the loop returns at max_iterations")
}

/// Records the iteration and decides whether the solve ends here; returns the
/// relative stationarity with the status, if any. `Converged`: the scaled
/// violation, the relative stationarity and the complementarity within their
/// tolerances.
fn stopping_criteria<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    it: &Iterate,
    mem: &mut Memory,
    iteration: usize,
    t0: Instant,
    observer: &mut dyn FnMut(&IterationRecord) -> bool,
) -> (f64, Option<SqpStatus>) {
    let set = sqp.set;
    let (stat, comp) = sqp.kkt_residuals(&it.ev, &it.sc, &it.wh, &it.y, &it.z_up, &it.z_lo);
    let (viol, _) = sqp.violation(&it.sc.c);
    let rec = IterationRecord {
        iteration,
        objective: it.ev.objective,
        violation: viol,
        violation_unscaled: sqp.unscaled_violation(&it.ev),
        stationarity: stat,
        complementarity: comp,
        step: mem.last.step,
        alpha: mem.last.alpha,
        penalty: mem.nu,
        qp_iterations: mem.last.qp_iterations,
        elastic: mem.last.elastic,
        second_order_correction: mem.last.second_order_correction,
        seconds: t0.elapsed().as_secs_f64(),
        augmentation: mem.model.recorded(),
        shift: mem.shift,
    };
    mem.history.push(rec);
    let keep_going = observer(&rec);
    let status = if viol <= set.tol_primal && stat <= set.tol_stationarity && comp <= set.tol_complementarity {
        Some(SqpStatus::Converged)
    } else if !keep_going {
        Some(SqpStatus::Stopped)
    } else if iteration == set.max_iterations {
        Some(SqpStatus::MaxIterations)
    } else if t0.elapsed().as_secs_f64() > set.time_limit {
        Some(SqpStatus::TimeLimit)
    } else {
        None
    };
    (stat, status)
}

/// The backtracking line search along the direction, each trial judged by
/// [`accepts`], with a second-order correction of a rejected full step; a
/// filter search that finds no step from an infeasible point restores.
fn try_step<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    qps: &mut Subproblems,
    it: &Iterate,
    mem: &mut Memory,
    cvx: &Convexified,
    dir: Direction,
) -> Result<Next, Error> {
    let (set, n, m, nnz) = (sqp.set, sqp.lay.n, it.y.len(), sqp.jac.len());
    let (viol0, v1) = sqp.violation(&it.sc.c);
    if !dir.elastic && viol0 <= set.tol_primal {
        // the QP's multipliers may prove the current point a KKT point: then its step is
        // at the level of rounding, where a line search cannot judge it; stop here
        let (stat_qp, comp_qp) = sqp.kkt_residuals(&it.ev, &it.sc, &it.wh, &dir.y, &dir.z_up, &dir.z_lo);
        if stat_qp <= set.tol_stationarity && comp_qp <= set.tol_complementarity {
            return Ok(Next::KeepPoint(dir));
        }
    }
    let ymax = dir.y.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if !dir.elastic {
        mem.nu = mem.nu.max(1.1 * ymax + 1e-6);
    }
    let d = &dir.d;
    let gd: f64 = it.sc.g.iter().zip(d).map(|(g, d)| g * d).sum();
    if dir.elastic && (v1 - dir.linear_violation) <= 1e-6 * v1.max(1e-12) {
        // the elastic step does not reduce the linearised violation: is any step able to?
        if feasibility_stalled(sqp, qps.elastic(sqp), &it.sc.c, &it.wh, v1, set)? {
            return Ok(Next::End(SqpStatus::Infeasible));
        }
        return Ok(Next::RaisePenalty(dir.qp_iterations));
    }
    let dd = gd - mem.nu * (v1 - dir.linear_violation);
    let qp = &mut qps.regular;
    // J d (scaled) for the second-order correction
    let jd = {
        let mut full = vec![0.0; qp.a.nrows];
        qp.a.mul_add(d, &mut full);
        full.truncate(m);
        full
    };
    let phi0 = sqp.merit(&it.sc, mem.nu);
    let mut alpha = 1.0;
    let mut ev_t = Evaluation::new(n, m, nnz);
    loop {
        let wt: Vec<f64> = (0..n).map(|i| (it.wh[i] + alpha * d[i]).clamp(sqp.lo[i], sqp.hi[i])).collect();
        let te = Instant::now();
        let ok = sqp.evaluate(&wt, &mut ev_t);
        mem.profile.evaluation += te.elapsed().as_secs_f64();
        if ok {
            let st = sqp.scaled(&ev_t);
            if accepts(sqp, mem, &dir, (v1, it.sc.f, phi0), &st, (gd, dd), alpha) {
                let trial = Trial { wh: wt, ev: ev_t, sc: st, alpha, second_order_correction: false };
                return Ok(Next::Take(trial, dir));
            }
            if alpha == 1.0 && set.second_order_correction && !dir.elastic {
                // second-order correction: J d_soc = -c(w + d) + J d, same Hessian
                fill_b(sqp, &st.c, &it.wh, &mut qp.b, Some(&jd));
                // with the augmentation, q must see the shifted right-hand sides too
                set_q(sqp, qp, it, cvx, mem.model.rho());
                let tq = Instant::now();
                let soc = qp.solve(set)?;
                mem.profile.count_qp(soc.backend);
                mem.profile.qp += tq.elapsed().as_secs_f64();
                if soc.solved() {
                    let ws: Vec<f64> = (0..n).map(|i| (it.wh[i] + soc.x[i]).clamp(sqp.lo[i], sqp.hi[i])).collect();
                    let mut ev_s = Evaluation::new(n, m, nnz);
                    let te = Instant::now();
                    let ok = sqp.evaluate(&ws, &mut ev_s);
                    mem.profile.evaluation += te.elapsed().as_secs_f64();
                    if ok {
                        let ss = sqp.scaled(&ev_s);
                        if accepts(sqp, mem, &dir, (v1, it.sc.f, phi0), &ss, (gd, dd), 1.0) {
                            let trial = Trial { wh: ws, ev: ev_s, sc: ss, alpha, second_order_correction: true };
                            return Ok(Next::Take(trial, dir));
                        }
                    }
                }
            }
        }
        alpha *= set.backtrack;
        if alpha < set.min_step {
            break;
        }
    }
    if dir.elastic {
        if feasibility_stalled(sqp, qps.elastic(sqp), &it.sc.c, &it.wh, v1, set)? {
            return Ok(Next::End(SqpStatus::Infeasible));
        }
        if mem.nu < set.max_penalty {
            return Ok(Next::RaisePenalty(dir.qp_iterations));
        }
    }
    if set.line_search == LineSearch::Filter && viol0 > set.tol_primal {
        return Ok(Next::Restore);
    }
    Ok(Next::End(SqpStatus::LineSearchFailed))
}

/// Whether the line search takes the trial point `st` at step length
/// `alpha`: by the filter (augmented after a violation step), or by the
/// Armijo test on the l1 merit function (always for an elastic direction,
/// whose penalty the elastic QP itself weighs). `current` holds the l1
/// violation, the scaled objective and the merit at the current point,
/// `slopes` the objective's slope `g'd` and the merit's model slope.
fn accepts<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    mem: &mut Memory,
    dir: &Direction,
    current: (f64, f64, f64),
    st: &Scaled,
    slopes: (f64, f64),
    alpha: f64,
) -> bool {
    let (set, (theta, phi, merit0), (gd, dd)) = (sqp.set, current, slopes);
    if set.line_search == LineSearch::L1Merit || dir.elastic {
        return sqp.merit(st, mem.nu) <= merit0 + set.armijo * alpha * dd;
    }
    match mem.filter.judge((theta, phi), (sqp.violation(&st.c).1, st.f), gd, alpha, set.armijo) {
        Verdict::Rejected => false,
        Verdict::ObjectiveStep => true,
        Verdict::ViolationStep => {
            mem.filter.augment(theta, phi);
            true
        }
    }
}

/// Moves to the accepted point: the multipliers move by the step length
/// (whole after a second-order correction), and the step box follows the
/// line search (reset under the augmented model, shrunk to a backtracked
/// step, doubled after a full step that used more than half of it).
fn accept_step<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    it: &mut Iterate,
    mem: &mut Memory,
    trial: Trial,
    dir: &Direction,
    stat: f64,
) {
    let set = sqp.set;
    let Trial { wh, ev, sc, alpha, second_order_correction: soc } = trial;
    let step = (0..sqp.lay.n).fold(0.0f64, |a, i| a.max((wh[i] - it.wh[i]).abs()));
    let a_mult = if soc { 1.0 } else { alpha };
    for (y, y_qp) in it.y.iter_mut().zip(&dir.y) {
        *y += a_mult * (y_qp - *y);
    }
    for (z, z_qp) in it.z_up.iter_mut().zip(&dir.z_up) {
        *z += a_mult * (z_qp - *z);
    }
    for (z, z_qp) in it.z_lo.iter_mut().zip(&dir.z_lo) {
        *z += a_mult * (z_qp - *z);
    }
    let was_augmented = matches!(mem.model, HessianModel::Augmented { .. });
    mem.try_augmented = match set.convexification {
        Convexification::Exact => true,
        _ if was_augmented => alpha == 1.0,
        _ => alpha == 1.0 && sqp.violation(&sc.c).0 < 1e-6 && stat < 1e-4,
    };
    let dmax = dir.d.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if was_augmented && set.convexification == Convexification::Augmented {
        sqp.delta = set.step_box;
    } else if alpha < 1.0 && !soc {
        if set.convexification != Convexification::Exact {
            sqp.delta = (alpha * dmax).max(1e-8);
        }
    } else if dmax > 0.5 * sqp.delta {
        sqp.delta = (2.0 * sqp.delta).min(MAX_STEP_BOX);
    }
    (it.wh, it.ev, it.sc) = (wh, ev, sc);
    mem.last =
        LastStep { step, alpha, qp_iterations: dir.qp_iterations, elastic: dir.elastic, second_order_correction: soc };
}
